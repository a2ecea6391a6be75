"""omnisynth.validate.models."""
