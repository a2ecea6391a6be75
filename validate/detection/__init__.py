"""omnisynth.validate.detection."""
