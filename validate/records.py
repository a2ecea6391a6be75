"""The values every stage of validation passes on: observed corners (:class:`View`), a
calibration's outcome (:class:`CalibrationResult`) and a predicted projection uncertainty
(:class:`UncertaintyMap`).

Detection makes views, calibrators turn them into results, metrics and reports read both. The
module imports nothing of omnisynth but the camera interface, so any stage may use it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from omnisynth.render.cameras import CameraModelBase


@dataclass
class View:
    """Observed corners of one view: object points (N, 3) in metres, image points (N, 2);
    ``corner_ids`` (N,), the target's id of each corner, where the view holds a subset of
    the target's corners (fiducial targets; None: the whole grid in order)."""

    id: str
    object_points: np.ndarray
    image_points: np.ndarray
    corner_ids: np.ndarray | None = None


@dataclass
class UncertaintyMap:
    """Predicted projection covariance at pixels.

    ``pixels`` (N, 2) in OpenCV pixels; ``covariance`` (N, 2, 2) in pixels^2; ``method``
    says how it was computed (shown in the report); ``grid_step_px`` the grid spacing;
    ``theta_deg`` (N,) the true off-axis angle of each pixel's ray, where known.
    """

    pixels: np.ndarray
    covariance: np.ndarray
    method: str
    grid_step_px: int
    theta_deg: np.ndarray | None = None

    def sigma_px(self) -> np.ndarray:
        """Worst-direction standard deviation sqrt(lambda_max) per pixel (pixels)."""
        a = self.covariance[:, 0, 0]
        b = self.covariance[:, 0, 1]
        d = self.covariance[:, 1, 1]
        half_trace = 0.5 * (a + d)
        lam = half_trace + np.sqrt(np.maximum(0.25 * (a - d) ** 2 + b * b, 0.0))
        return np.sqrt(np.maximum(lam, 0.0))

    def at(self, pixel: tuple[float, float]) -> float:
        """sigma_px at the grid pixel nearest to ``pixel``."""
        k = int(np.argmin(np.sum((self.pixels - np.asarray(pixel)) ** 2, axis=1)))
        return float(self.sigma_px()[k])

    def summary(self, centre: tuple[float, float]) -> dict[str, float | None]:
        """mean, max, at the image centre and at 90 degrees off-axis (the grid pixels within
        2 degrees of 90, averaged; None where the grid has none), pixels; pixels without a
        finite prediction are left out."""
        sigma = self.sigma_px()
        finite = np.isfinite(sigma)
        out: dict[str, float | None] = {
            "mean": float(np.mean(sigma[finite])) if finite.any() else None,
            "max": float(np.max(sigma[finite])) if finite.any() else None,
            "centre": self.at(centre) if finite.any() else None,
            "at_90_deg": None,
        }
        if self.theta_deg is not None:
            ring = finite & (np.abs(self.theta_deg - 90.0) <= 2.0)
            if ring.any():
                out["at_90_deg"] = float(np.mean(sigma[ring]))
        return out


@dataclass
class CalibrationResult:
    """What a calibrator returns: ``status`` "ok" with a camera of any registry model (or
    an mrcal model), the board poses it found and its fit, or "failed" with the reason (a
    calibrator never raises)."""

    name: str
    status: str  # "ok" or "failed"
    reason: str | None = None
    camera: CameraModelBase | None = None  # UnifiedCamera for ours and OpenCV's omnidir
    poses: dict[str, np.ndarray] = field(default_factory=dict)  # view id -> T_cam_target
    rms_px: float | None = None
    std: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    dropped_views: list[str] = field(default_factory=list)
    reinitialised_views: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    profiles: dict[str, Any] = field(default_factory=dict)  # set -> solver.calibration.Profile
    xi_interval: tuple[float, float] | None = None
    xi_trusted: bool | None = None
    uncertainty: UncertaintyMap | None = None  # predicted projection covariance over the image
    details: dict[str, Any] = field(default_factory=dict)  # extra report.json fields, by key
