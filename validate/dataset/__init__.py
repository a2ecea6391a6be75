"""omnisynth.validate.dataset."""
