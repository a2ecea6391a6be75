"""omnisynth.core."""
