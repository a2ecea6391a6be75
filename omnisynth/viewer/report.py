"""What the viewer draws from a validate report folder (``omnisynth validate --out DIR``).

A report folder holds ``report.json`` and one calibration file per calibrator that succeeded
(``calibration_<name>.json``, or ``.cameramodel`` for mrcal's; named by the calibrator's
``file`` entry). report.json keeps, per detector and view, whether the board was found and the
mean and largest distance of its detected corners from the truth (``detection.<detector>
.per_view``), but neither the detected corners themselves nor the board poses a calibrator
recovered (only their errors, ``pose_errors``). So the viewer shows the detection statistics
per view and draws, for each calibration, its *reprojected corners*: the target's corners at
their true pose (``T_cam_target``) projected by the calibrated camera. Where those sit on the
truth, the calibration maps those rays as the true camera does; an offset is the
calibration's own error at those rays.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.render.cameras import CameraModelBase
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import read_camera_file

FLAG = "--report"


@dataclass(frozen=True)
class Calibration:
    """One calibrator's result in the report: its camera (None where it cannot be drawn, with
    ``note`` saying why) and report.json's summary numbers."""

    name: str
    camera: CameraModelBase | None
    summary: dict[str, Any]
    note: str = ""


@dataclass(frozen=True)
class Report:
    """A validate report folder, read for the viewer."""

    root: Path
    source: str  # where the calibrated corners came from (report.json observations.source)
    detection: dict[str, dict[str, dict]]  # detector -> view id -> per-view statistics
    calibrations: list[Calibration] = field(default_factory=list)
    results: list[str] = field(default_factory=list)  # --result files (not drawn)


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) and math.isfinite(value) else None


def read_report(root: Path, dataset: Dataset) -> Report:
    """The report folder ``root`` for ``dataset``; a one-line ValidationError naming --report
    when it is not a validate report of this dataset."""
    root = Path(root)
    if not root.is_dir():
        why = "not a folder" if root.exists() else "no such folder"
        raise ValidationError(f"{FLAG} {root}: {why}")
    path = root / "report.json"
    if not path.is_file():
        raise ValidationError(f"{FLAG} {root}: holds no report.json (the folder omnisynth "
                              "validate --out wrote)")
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValidationError(f"{FLAG} {path}: not readable JSON ({type(err).__name__})"
                              ) from None
    try:
        name, views = raw["dataset"]["name"], raw["dataset"]["views"]
        detection = {str(d): {str(v): dict(s) for v, s in entry["per_view"].items()}
                     for d, entry in raw["detection"].items()}
        entries = dict(raw["calibrations"])
        results = [str(r) for r in raw.get("results", {})]
        source = str(raw["observations"]["source"])
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ValidationError(f"{FLAG} {path}: not an omnisynth validation report "
                              f"({type(err).__name__}: {err})") from None
    ids = {tv.view_id for tv in dataset.views}
    seen = set().union(*detection.values()) if detection else set()
    if name != dataset.name or views != len(dataset.views) or not seen <= ids:
        raise ValidationError(f"{FLAG} {root}: the report of dataset {name!r} ({views} "
                              f"views), not of {dataset.name!r} ({len(dataset.views)} views)")
    calibrations = []
    for cal_name, entry in entries.items():
        summary = {k: entry.get(k) for k in ("status", "model", "xi", "fu", "fv", "u0", "v0")
                   if k in entry}
        summary["rms_px"] = _number(entry.get("rms_px"))
        diff = entry.get("projection_diff_px") or {}
        summary["projection_diff_mean_px"] = _number(diff.get("mean"))
        file = entry.get("file")
        if entry.get("status") != "ok" or not file:
            calibrations.append(Calibration(str(cal_name), None, summary,
                                            f"not drawn: {entry.get('reason') or 'no camera'}"))
            continue
        camera, note = _camera(root / str(file), dataset)
        calibrations.append(Calibration(str(cal_name), camera, summary, note))
    return Report(root=root, source=source, detection=detection, calibrations=calibrations,
                  results=results)


def _camera(path: Path, dataset: Dataset) -> tuple[CameraModelBase | None, str]:
    """The calibrated camera of ``path``, or None and why it is not drawn."""
    size = (dataset.camera.width, dataset.camera.height)
    try:
        camera = read_camera_file(path, size=size, flag=FLAG).camera(None).camera
    except ValidationError as err:
        return None, f"not drawn: {err}"
    if camera.size != size:
        return None, f"not drawn: {path.name} is for {camera.width}x{camera.height} images"
    return camera, ""


def reprojected(camera: CameraModelBase, T_cam_target: np.ndarray, object_points: np.ndarray
                ) -> np.ndarray:
    """The target's corners at pose ``T_cam_target`` projected by ``camera`` (N, 2); NaN where
    the camera cannot project a corner."""
    pose = np.asarray(T_cam_target, float)
    p = np.asarray(object_points, float) @ pose[:3, :3].T + pose[:3, 3]
    uv, ok = camera.project(p)
    uv = np.asarray(uv, float).copy()
    uv[~np.asarray(ok, bool)] = np.nan
    return uv
