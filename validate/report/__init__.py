"""omnisynth.validate.report.validation."""
