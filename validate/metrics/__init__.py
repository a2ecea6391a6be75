"""omnisynth.validate.metrics."""
