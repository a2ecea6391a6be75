"""What a calibration of photographs can say without a truth.

* **Residuals** r = project(T_cam_board X) - x of every corner, per view (RMS) and against
  the corner's off-axis angle (the angle of T_cam_board X to the optical axis, degrees, in
  15-degree bins).
* **Outlier corners**: |r| > OUTLIER_SIGMAS s, with s = median|r| / sqrt(2 ln 2) the robust
  per-axis sigma of an isotropic Gaussian (whose |r| has median s sqrt(2 ln 2) = 1.1774 s);
  a Gaussian corner passes 4 s with probability exp(-8) = 3.4e-4.
* **Coverage**: the grid pixels inside the image circle that lie inside the convex hull of
  some view's corners (:func:`omnisynth.validate.metrics.uncertainty.seen_mask`): there the
  calibration was measured; elsewhere it extrapolates.
* **Agreement** between two calibrations A and B over the covered pixels: A's ray at p is
  carried through the boards into B's camera frame (both calibrations' poses of the same
  views, rotations averaged: :func:`omnisynth.validate.metrics.uncertainty.board_aligned_errors`)
  and projected with B; |e(p)| = |project_B(R v_A(p)) - p|, mean, 95th percentile and max.
* **Reference** (``--reference``, a published calibration without poses): the plain
  projection difference |project_ref(lift_A(p)) - p| over the covered pixels.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from omnisynth.validate.metrics.uncertainty import board_aligned_errors, seen_mask
from omnisynth.validate.photos.records import Session
from omnisynth.validate.records import CalibrationResult, View
from omnisynth.validate.report.validation import residuals

OUTLIER_SIGMAS = 4.0
GRID_STEP_PX = 8
"""Spacing of the pixel grid over which coverage, agreement and uncertainty are summarised."""
ANGLE_BIN_DEG = 15.0


def ok_results(session: Session) -> dict[str, CalibrationResult]:
    return {n: r for n, r in session.results.items()
            if r.status == "ok" and r.camera is not None}


def grid_pixels(session: Session) -> np.ndarray:
    """Grid pixels (N, 2) inside the image circle, every GRID_STEP_PX."""
    ys, xs = np.mgrid[0:session.height:GRID_STEP_PX, 0:session.width:GRID_STEP_PX]
    pixels = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    return pixels[session.circle.contains(pixels)]


def covered(session: Session, pixels: np.ndarray) -> np.ndarray:
    return seen_mask(pixels, [v.image_points for v in session.views])


def corner_residuals(result: CalibrationResult, views: list[View]
                     ) -> tuple[list[str], list[np.ndarray], list[np.ndarray]]:
    """(view ids, residual vectors (N, 2), off-axis angles (N,) deg) per view with a pose."""
    data = residuals(result, views)
    posed = [v.id for v in views if v.id in result.poses]
    angles = [np.degrees(np.arccos(np.clip(p[:, 2] / np.linalg.norm(p, axis=1), -1, 1)))
              for _, _, p in data]
    return posed, [d[1] for d in data], angles


def residual_section(result: CalibrationResult, views: list[View]) -> dict[str, Any]:
    """Per-view RMS, RMS per angle bin and the outlier corners of one calibration."""
    ids, res, angles = corner_residuals(result, views)
    if not ids:
        return {}
    mags = [np.linalg.norm(r, axis=1) for r in res]
    allm, alla = np.concatenate(mags), np.concatenate(angles)
    finite = np.isfinite(allm)
    sigma = float(np.median(allm[finite]) / math.sqrt(2 * math.log(2))) if finite.any() else 0
    outliers = []
    for vid, m in zip(ids, mags, strict=True):
        for k in np.flatnonzero(m > OUTLIER_SIGMAS * sigma):
            outliers.append({"image": vid, "corner": int(k), "residual_px": float(m[k])})
    bins = []
    for k in range(int(np.nanmax(alla) // ANGLE_BIN_DEG) + 1 if finite.any() else 0):
        inside = finite & (alla >= k * ANGLE_BIN_DEG) & (alla < (k + 1) * ANGLE_BIN_DEG)
        if inside.any():
            bins.append({"angle_deg": [k * ANGLE_BIN_DEG, (k + 1) * ANGLE_BIN_DEG],
                         "corners": int(inside.sum()),
                         "rms_px": float(np.sqrt(np.mean(allm[inside] ** 2)))})
    return {"rms_px": float(np.sqrt(np.nanmean(allm ** 2))),
            "per_view_rms_px": {vid: float(np.sqrt(np.nanmean(m ** 2)))
                                for vid, m in zip(ids, mags, strict=True)},
            "by_angle": bins, "robust_sigma_px": sigma,
            "outlier_threshold_px": OUTLIER_SIGMAS * sigma, "outliers": outliers}


def _summary(d: np.ndarray) -> dict[str, float | None]:
    d = d[np.isfinite(d)]
    if not d.size:
        return {"mean_px": None, "p95_px": None, "max_px": None, "pixels": 0}
    return {"mean_px": float(d.mean()), "p95_px": float(np.percentile(d, 95)),
            "max_px": float(d.max()), "pixels": int(d.size)}


def pair_difference(a: CalibrationResult, b: CalibrationResult, pixels: np.ndarray
                    ) -> np.ndarray:
    """|e(p)| (N,) of A against B, boards aligned (NaN where either cannot)."""
    errors, ok = board_aligned_errors(a.camera, a.poses, b.camera, b.poses, pixels)
    return np.where(ok, np.linalg.norm(np.nan_to_num(errors), axis=1), np.nan)


def reference_difference(camera: Any, reference: Any, pixels: np.ndarray) -> np.ndarray:
    """|project_ref(lift(p)) - p| (N,), NaN where either cannot."""
    rays, lifted = camera.unproject(pixels)
    back, projected = reference.project(np.where(lifted[:, None], rays, 0.0))
    ok = lifted & projected
    return np.where(ok, np.linalg.norm(np.nan_to_num(back - pixels), axis=1), np.nan)


def uncertainty_section(result: CalibrationResult, session: Session) -> dict[str, Any] | None:
    """The predicted sigma (worst direction, px) inside the circle: covered and not."""
    um = result.uncertainty
    if um is None or not len(um.pixels):
        return None
    inside = session.circle.contains(um.pixels)
    seen = covered(session, um.pixels) & inside
    sigma = um.sigma_px()

    def mean(mask: np.ndarray) -> float | None:
        ok = mask & np.isfinite(sigma)
        return float(sigma[ok].mean()) if ok.any() else None

    return {"method": um.method, "grid_step_px": um.grid_step_px,
            "sigma_mean_px": {"covered": mean(seen), "uncovered": mean(inside & ~seen)},
            "sigma_max_covered_px": float(np.nanmax(np.where(seen, sigma, np.nan)))
            if seen.any() else None}


def no_truth_sections(session: Session) -> dict[str, Any]:
    """report.json's residuals, coverage, uncertainty, agreement and reference sections."""
    ok = ok_results(session)
    pixels = grid_pixels(session)
    seen = covered(session, pixels)
    out: dict[str, Any] = {
        "coverage": {"grid_step_px": GRID_STEP_PX, "pixels_in_circle": int(len(pixels)),
                     "covered_fraction": float(seen.mean()) if len(seen) else 0.0},
        "residuals": {n: residual_section(r, session.views) for n, r in ok.items()},
        "uncertainty": {n: u for n, r in ok.items()
                        if (u := uncertainty_section(r, session)) is not None},
        "agreement": [],
    }
    posed = {n: r for n, r in ok.items() if r.poses}
    for (na, a), (nb, b) in itertools.combinations(posed.items(), 2):
        out["agreement"].append({"a": na, "b": nb,
                                 **_summary(pair_difference(a, b, pixels[seen]))})
    if session.reference is not None:
        out["reference"] = {"file": session.reference_file,
                            "differences": {n: _summary(reference_difference(
                                r.camera, session.reference, pixels[seen]))
                                for n, r in ok.items()}}
    return out
