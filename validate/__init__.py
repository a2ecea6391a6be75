"""omnisynth.validate: what can be recovered from a dataset folder, compared with its truth.

Reads only the dataset folder (dataset.json, images): it needs neither the spec nor Mitsuba.
Its rooms, each answering one question (docs/DESIGN.md, "Layers"): ``records`` (the values
every stage passes), ``dataset`` (loading, verification), ``detection`` (detectors by name,
observations), ``solver`` (our bundle adjustment and its uncertainty), ``models`` (camera files,
conversions, other mappings), ``calibrators`` (the registry and one module per back end),
``metrics`` (comparison with the truth), ``report`` (markdown and figures), ``motion``
(motion from two views, Table III) and ``validation`` (all of it, end to end).

The names users need are importable from here (``from omnisynth.validate import
load_dataset, observe, CalibrationInput``); each is imported on first use, so importing one
room does not load the others.
"""

from __future__ import annotations

import importlib
from typing import Any

if __name__ != "omnisynth.validate":  # the folder is installed as omnisynth.validate only
    raise ImportError(f"import omnisynth.validate, not {__name__!r} (pip install -e . first)")

_PUBLIC: dict[str, str] = {
    "ValidationError": "omnisynth.validate.errors",
    "View": "omnisynth.validate.records",
    "CalibrationResult": "omnisynth.validate.records",
    "UncertaintyMap": "omnisynth.validate.records",
    "Dataset": "omnisynth.validate.dataset.load",
    "TargetView": "omnisynth.validate.dataset.load",
    "load_dataset": "omnisynth.validate.dataset.load",
    "verify_dataset": "omnisynth.validate.dataset.verify",
    "DETECTORS": "omnisynth.validate.detection.registry",
    "find_corners": "omnisynth.validate.detection.registry",
    "detect_aprilgrid": "omnisynth.validate.detection.fiducial",
    "detect_charuco": "omnisynth.validate.detection.fiducial",
    "observe": "omnisynth.validate.detection.observe",
    "CalibrationInput": "omnisynth.validate.calibrators.base",
    "Calibrator": "omnisynth.validate.calibrators.base",
    "calibrator_names": "omnisynth.validate.calibrators.registry",
    "get_calibrator": "omnisynth.validate.calibrators.registry",
    "run_calibrator": "omnisynth.validate.calibrators.registry",
    "run_calibrators": "omnisynth.validate.calibrators.registry",
    "projection_difference": "omnisynth.validate.metrics.compare",
    "pose_errors": "omnisynth.validate.metrics.compare",
    "calibration_entry": "omnisynth.validate.metrics.entry",
    "read_camera_file": "omnisynth.validate.models.camera_files",
    "write_camera_file": "omnisynth.validate.models.camera_files",
    "convert": "omnisynth.validate.models.conversion",
    "read_result": "omnisynth.validate.models.results",
    "estimate_motion": "omnisynth.validate.motion.homography",
    "ValidationSettings": "omnisynth.validate.validation",
    "validate_dataset": "omnisynth.validate.validation",
}
"""Public name -> the module it lives in."""
_RENAMED = {"calibrator_names": "names", "get_calibrator": "get", "run_calibrator": "run",
            "run_calibrators": "run_all"}
"""Public names that differ from their name in their module (a package's attribute named like
one of its sub-packages, ``calibrators``, would be shadowed by it)."""

__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    """A public name, imported from its module on first use (PEP 562)."""
    if name not in _PUBLIC:
        raise AttributeError(f"module 'omnisynth.validate' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), _RENAMED.get(name, name))
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_PUBLIC})
