"""omnisynth.validate.calibrators."""
