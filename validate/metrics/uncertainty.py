"""Projection uncertainty over the image, and whether it is honest.

A calibrator that reports an uncertainty gives, for pixels p of a grid, the 2x2 covariance
Sigma(p) (pixels^2) of where the ray it assigns to p lands in the image when its parameters
vary within their uncertainty (ours: :mod:`omnisynth.validate.solver.uncertainty`, linearised
covariance of the intrinsics marginalised over the poses; mrcal: ``mrcal.projection_uncertainty``).

The scalar map is the worst-direction standard deviation sigma(p) = sqrt(lambda_max(Sigma(p)))
in pixels (mrcal's ``worstdirection-stdev``).

Honesty: the true error at p is e(p) = project_true(lift_recovered(p)) - p (the vector whose
length :func:`omnisynth.validate.metrics.compare.projection_difference` reports). If the predicted
covariance is right and the error Gaussian, the squared Mahalanobis distance
m2 = e^T Sigma^-1 e follows a chi-square law with 2 degrees of freedom, so

    P(m2 <= 1) = 1 - exp(-1/2) = 0.393,     P(m2 <= 4) = 1 - exp(-2) = 0.865

("within 1 and 2 predicted sigmas"). :func:`honesty` gives the observed fractions beside these
rates; a calibration whose error is mostly bias (a detector's, a model's) shows far lower ones.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.records import CalibrationResult, View

GAUSSIAN_WITHIN_1_SIGMA = 1.0 - math.exp(-0.5)
"""P(chi2_2 <= 1): the share of a 2-D Gaussian's draws within Mahalanobis distance 1."""
GAUSSIAN_WITHIN_2_SIGMA = 1.0 - math.exp(-2.0)
"""P(chi2_2 <= 4): the share within Mahalanobis distance 2."""


def mahalanobis_squared(covariance: np.ndarray, errors: np.ndarray) -> np.ndarray:
    """e^T Sigma^-1 e per row: covariance (N, 2, 2), errors (N, 2); inf where Sigma is
    singular and e is not zero."""
    a = covariance[:, 0, 0]
    b = covariance[:, 0, 1]
    d = covariance[:, 1, 1]
    det = a * d - b * b
    ex, ey = errors[:, 0], errors[:, 1]
    num = d * ex * ex - 2.0 * b * ex * ey + a * ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(det > 0, num / det, np.where(num > 0, np.inf, 0.0))
    return out


def honesty(covariance: np.ndarray, errors: np.ndarray,
            mask: np.ndarray | None = None) -> dict[str, float | int]:
    """Observed fractions of pixels whose true error lies within 1 and 2 predicted sigmas
    (Mahalanobis distance), beside the Gaussian rates; ``mask`` selects the pixels counted
    (for example those inside the region where corners were seen)."""
    m2 = mahalanobis_squared(covariance, errors)
    if mask is not None:
        m2 = m2[mask]
    n = int(m2.size)
    return {
        "pixels": n,
        "within_1_sigma": float(np.mean(m2 <= 1.0)) if n else math.nan,
        "within_2_sigma": float(np.mean(m2 <= 4.0)) if n else math.nan,
        "gaussian_within_1_sigma": GAUSSIAN_WITHIN_1_SIGMA,
        "gaussian_within_2_sigma": GAUSSIAN_WITHIN_2_SIGMA,
    }


def board_aligned_errors(camera: object, poses: dict[str, np.ndarray], truth: object,
                         truth_poses: dict[str, np.ndarray], pixels: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """True errors e(p) (N, 2) in the frame the uncertainty describes, and a mask of the
    pixels where both models are defined.

    The recovered camera's ray v at p is carried to each board's frame with the recovered
    pose and back with the true one, and the frames are averaged (at infinity: rotations
    only): v_true = normalise(mean_v R_true,v R_est,v^T v), e(p) = project_true(v_true) - p.
    Without poses in common this is the plain e(p) = project_true(lift_est(p)) - p.
    ``camera`` and ``truth``: anything with ``unproject`` / ``project`` returning
    (values, valid).
    """
    rays, lifted = camera.unproject(pixels)
    common = [k for k in poses if k in truth_poses]
    if common:
        align = np.mean([truth_poses[k][:3, :3] @ poses[k][:3, :3].T for k in common], axis=0)
        rays = rays @ align.T
        rays = rays / np.maximum(np.linalg.norm(rays, axis=1, keepdims=True), 1e-300)
    back, projected = truth.project(np.where(lifted[:, None], rays, 0.0))
    ok = lifted & projected
    return np.where(ok[:, None], back - pixels, np.nan), ok


def seen_mask(pixels: np.ndarray, observed: list[np.ndarray]) -> np.ndarray:
    """Pixels inside the convex hull of the observed corners of at least one view: where
    the calibration was constrained by data; elsewhere it extrapolates."""
    from matplotlib.path import Path as PolygonPath
    from scipy.spatial import ConvexHull, QhullError

    inside = np.zeros(len(pixels), dtype=bool)
    for points in observed:
        if len(points) < 3:
            continue
        try:
            hull = ConvexHull(points)
        except QhullError:
            continue
        inside |= PolygonPath(points[hull.vertices]).contains_points(pixels)
    return inside


TRUSTED_SIGMA_PX = 0.5
"""A pixel whose predicted sigma is at most this (and which corners covered) is called
trustworthy in the report's sentence; half a pixel is about a corner detector's own error."""


UncertaintyFields = tuple[np.ndarray, np.ndarray, np.ndarray]
"""(sigma (N,), true error vectors (N, 2) px, seen (N,)) on an uncertainty map's pixels."""


def uncertainty_fields(result: CalibrationResult, dataset: Dataset, views: list[View]
                       ) -> UncertaintyFields | None:
    """The fields the entry and the figure are made of, or None without a map (the true
    error is :func:`board_aligned_errors`, computed once per calibrator)."""
    um = result.uncertainty
    if um is None or result.camera is None or not len(um.pixels):
        return None
    truth_poses = {v.view_id: v.T_cam_target for v in dataset.views}
    errors, _ = board_aligned_errors(result.camera, result.poses, dataset.camera, truth_poses,
                                     um.pixels)
    seen = seen_mask(um.pixels, [v.image_points for v in views if v.id in result.poses])
    return um.sigma_px(), errors, seen


def uncertainty_entry(result: CalibrationResult, dataset: Dataset, fields: UncertaintyFields
                      ) -> dict[str, Any]:
    """``calibrations.<name>.uncertainty`` of report.json (pixels), from
    :func:`uncertainty_fields`."""
    um = result.uncertainty
    sigma, errors, seen = fields
    known = np.all(np.isfinite(errors), axis=1)
    err = np.linalg.norm(np.where(known[:, None], errors, 0.0), axis=1)
    cov = um.covariance

    def mean(values: np.ndarray, mask: np.ndarray) -> float | None:
        return float(np.mean(values[mask])) if mask.any() else None

    if um.theta_deg is None:  # a calibrator that did not say: the recovered model's angles
        rays, lifted = result.camera.unproject(um.pixels)
        um.theta_deg = np.where(lifted, np.degrees(np.arccos(np.clip(rays[:, 2], -1, 1))),
                                np.nan)
    summary = um.summary(((dataset.camera.width - 1) / 2, (dataset.camera.height - 1) / 2))
    return {
        "method": um.method,
        "grid_step_px": um.grid_step_px,
        "sigma_px": summary,
        "seen_fraction": float(seen.mean()),
        "sigma_mean_px": {"seen": mean(sigma, seen), "extrapolated": mean(sigma, ~seen)},
        "true_error_mean_px": {"seen": mean(err, seen & known),
                               "extrapolated": mean(err, ~seen & known)},
        "honesty": {"seen": honesty(cov[known], errors[known], seen[known]),
                    "all": honesty(cov[known], errors[known])},
        "trusted_fraction": float(np.mean(seen & (sigma <= TRUSTED_SIGMA_PX))),
    }
