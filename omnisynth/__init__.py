"""omnisynth: synthetic fisheye datasets for the unified sphere camera model, and validators.

Sub-packages: :mod:`omnisynth.render` (how images are formed and written),
:mod:`omnisynth.validate` (what can be recovered from a dataset folder),
:mod:`omnisynth.loader` (a rendered dataset as numpy arrays: ``omnisynth.load(path)``),
:mod:`omnisynth.navigation` (teach and repeat along a visual route) and
:mod:`omnisynth.commands` (the ``omnisynth`` command line).

The package's own names are re-exported lazily (PEP 562), so ``import omnisynth`` stays cheap;
it stands on top of every layer (docs/DESIGN.md, "Layers"), which is why modules import the
version from :mod:`omnisynth.core.version`, not from here.
"""

from __future__ import annotations

import importlib
from typing import Any

from omnisynth.core.version import __version__

_PUBLIC: dict[str, str] = {
    "load": "omnisynth.loader",
    "Dataset": "omnisynth.loader",
    "Frame": "omnisynth.loader",
}
"""Public name -> the module it lives in, imported on first use."""

__all__ = ["__version__", *sorted(_PUBLIC)]


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (PEP 562)."""
    if name not in _PUBLIC:
        raise AttributeError(f"module 'omnisynth' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})
