"""omnisynth: synthetic fisheye datasets for the unified sphere camera model, and validators.

Sub-packages: :mod:`omnisynth.render` (how images are formed and written),
:mod:`omnisynth.validate` (what can be recovered from a dataset folder),
:mod:`omnisynth.navigation` (teach and repeat along a visual route) and
:mod:`omnisynth.commands` (the ``omnisynth`` command line).
"""

__version__ = "0.3.0"
