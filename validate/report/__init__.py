"""omnisynth.validate.report: the reports a person reads (validation, uncertainty, fit), as
markdown and figures."""
