"""omnisynth's version: one place, in the ground floor, so that every layer may read it.

pyproject.toml reads it (``[tool.setuptools.dynamic]``) and the package re-exports it
(``omnisynth.__version__``); modules import it from here, never from the package's
``__init__``, which stands on top of every layer (docs/DESIGN.md, "Layers").
"""

__version__ = "0.3.0"
