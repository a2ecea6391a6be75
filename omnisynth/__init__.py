"""omnisynth: synthetic fisheye datasets for the unified sphere camera model, and validators."""

__version__ = "0.1.0"
