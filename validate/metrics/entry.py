"""A calibration's entry in report.json, the one record the validation report and the benchmark
both make of a :class:`~omnisynth.validate.records.CalibrationResult`: the camera's fields, its
parameter and pose errors against the truth, the projection difference over the whole image,
over the pixels the corners covered (seen) and after the boards' rotation (board-aligned), and
the uncertainty map's summary and honesty.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.metrics import model_fields
from omnisynth.validate.metrics.compare import pose_errors, projection_difference
from omnisynth.validate.metrics.uncertainty import (
    board_aligned_errors,
    seen_mask,
    uncertainty_entry,
    uncertainty_fields,
)
from omnisynth.validate.records import CalibrationResult, View


def calibration_entry(result: CalibrationResult, dataset: Dataset,
                      views: list[View]) -> tuple[dict[str, Any], dict | None]:
    """The ``calibrations.<name>`` entry of report.json and the projection-difference field."""
    entry: dict[str, Any] = {"status": result.status, "seconds": round(result.seconds, 3)}
    if result.status != "ok" or result.camera is None:
        entry["reason"] = result.reason
        return entry, None
    truth = dataset.camera
    diff = projection_difference(result.camera, truth)
    truth_poses = {v.view_id: v.T_cam_target for v in dataset.views}
    per_view = pose_errors(result.poses, truth_poses)
    rot = [p["rotation_deg"] for p in per_view.values()]
    trans = [p["translation_m"] for p in per_view.values()]
    entry.update(model_fields.camera_fields(result.camera))
    entry.update({
        "errors": model_fields.parameter_errors(result.camera, truth),
        "std": result.std,
        "rms_px": result.rms_px,
        "projection_diff_px": {k: v for k, v in diff.items() if not k.startswith("_")},
        "projection_diff_board_aligned_px": board_aligned_difference(result, dataset, diff,
                                                                     views),
        "projection_diff_seen_px": seen_difference(result, diff, views),
        "pose_errors": per_view,
        "pose_error_summary": {
            "rotation_deg_mean": float(np.mean(rot)) if rot else None,
            "rotation_deg_max": float(np.max(rot)) if rot else None,
            "translation_m_mean": float(np.mean(trans)) if trans else None,
            "translation_m_max": float(np.max(trans)) if trans else None},
        "views_used": len(result.poses),
        "dropped_views": result.dropped_views,
        "reinitialised_views": result.reinitialised_views,
        "notes": result.notes,
    })
    entry.update(result.details)
    if (fields := uncertainty_fields(result, dataset, views)) is not None:
        entry["uncertainty"] = uncertainty_entry(result, dataset, fields)
        diff["_uncertainty"] = fields  # for the figure (plots)
    if result.xi_interval is not None:
        entry["xi_profile_interval"] = list(result.xi_interval)
        entry["xi_trusted"] = result.xi_trusted
    if result.profiles:
        entry["xi_profile"] = {k: {"xi": p.xi.tolist(),
                                   "rms_px": [None if not math.isfinite(r) else r
                                              for r in p.rms_px.tolist()]}
                               for k, p in result.profiles.items()}
    return entry, diff


def board_aligned_difference(result: CalibrationResult, dataset: Dataset, diff: dict,
                             views: list[View]) -> dict[str, float | None]:
    """Mean and max of |e(p)| over the projection difference's pixels, and its mean over the
    seen ones (:func:`seen_difference`'s), after carrying the
    recovered rays into the true camera frame through the boards' poses
    (:func:`omnisynth.validate.metrics.uncertainty.board_aligned_errors`, the frame the uncertainty
    maps describe). A model with a free orientation (mrcal's splined one: its spline can
    absorb a rotation of the camera frame, which the board poses then carry) is judged here
    as its poses use it; for a radially symmetric model the two figures agree closely."""
    truth_poses = {v.view_id: v.T_cam_target for v in dataset.views}
    pixels = diff["_pixels"]
    if not len(pixels) or not result.poses:
        return {"mean": None, "max": None, "seen_mean": None}
    errors, ok = board_aligned_errors(result.camera, result.poses, dataset.camera,
                                      truth_poses, pixels)
    d = np.linalg.norm(errors[ok], axis=1)
    seen = _seen_pixels(result, diff, views)[ok]
    return {"mean": float(d.mean()) if d.size else None,
            "max": float(d.max()) if d.size else None,
            "seen_mean": float(d[seen].mean()) if seen.any() else None}


def seen_difference(result: CalibrationResult, diff: dict, views: list[View]
                    ) -> dict[str, float | None]:
    """Mean and max of the projection difference over the pixels where the calibration saw
    corners (inside the convex hull of some view's corners it used,
    :func:`omnisynth.validate.metrics.uncertainty.seen_mask`), and the share of the difference's
    pixels that are seen: a rich model (mrcal's splined one) is only constrained there."""
    seen = _seen_pixels(result, diff, views)
    d = diff["_displacement"][seen]
    return {"mean": float(d.mean()) if d.size else None,
            "max": float(d.max()) if d.size else None,
            "seen_fraction": float(seen.mean()) if seen.size else None}


def _seen_pixels(result: CalibrationResult, diff: dict, views: list[View]) -> np.ndarray:
    """The seen mask of the difference's pixels for the views the calibration used, made once
    and kept in the difference record (``_seen``): the board-aligned and the seen differences
    both need it."""
    if "_seen" not in diff:
        diff["_seen"] = seen_mask(diff["_pixels"],
                                  [v.image_points for v in views if v.id in result.poses])
    return diff["_seen"]
