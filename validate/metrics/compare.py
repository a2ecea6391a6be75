"""Compare a recovered calibration with the ground truth.

* parameter errors: recovered - true, for xi, fu, fv, u0, v0, s and D = (k1, k2, p1, p2);
  relative errors for the focal lengths;
* pose errors per view: rotation error = angle of R_true R_est^T (degrees), translation
  error = |t_est - t_true| (metres), both of T_cam_target;
* projection difference over the whole image: for a grid of pixels p (every ``step`` pixels)
  inside the true model's valid region, d(p) = |project_true(lift_recovered(p)) - p| in
  pixels. xi, the focal lengths and k1 trade off, so a calibration with a wrong xi can still
  map pixels to the right rays: this figure says whether it does. Pixels the recovered model
  cannot lift are counted, not hidden (``uncovered_fraction``). Either camera may be of any
  model with ``width``, ``height``, ``project`` and ``unproject`` (:class:`Camera`): a registry
  model or an mrcal one (:class:`~omnisynth.validate.models.mrcal_bridge.MrcalCamera`, whose
  maps run mrcal: one ``unproject`` of the grid and one ``project`` per camera).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from omnisynth.core.geometry import rotation_error_deg
from omnisynth.render.cameras import UnifiedCamera

PARAMETERS = ("xi", "fu", "fv", "u0", "v0", "s", "k1", "k2", "p1", "p2")


class Camera(Protocol):
    """A camera of any model: image size (pixels), ``project(points (N, 3)) -> (pixels (N, 2),
    valid (N,))`` and ``unproject(pixels (N, 2)) -> (unit rays (N, 3), valid (N,))``."""

    width: int
    height: int

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def unproject(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def pixel_grid(camera: Camera, step: int) -> np.ndarray:
    """Pixel centres (N, 2) every ``step`` pixels of the camera's image, row by row: u = 0,
    step, ... < width and v likewise (OpenCV's convention, (0, 0) the top-left pixel's
    centre), from the image size alone, so that a camera of any model has one."""
    us = np.arange(0, camera.width, step, dtype=np.float64)
    vs = np.arange(0, camera.height, step, dtype=np.float64)
    uu, vv = np.meshgrid(us, vs)
    return np.stack([uu.ravel(), vv.ravel()], axis=-1)


def parameter_errors(est: UnifiedCamera, truth: UnifiedCamera) -> dict[str, float]:
    out = {name: float(getattr(est, name) - getattr(truth, name)) for name in PARAMETERS}
    out["fu_relative"] = out["fu"] / truth.fu
    out["fv_relative"] = out["fv"] / truth.fv
    return out


def pose_errors(est: dict[str, np.ndarray], truth: dict[str, np.ndarray]
                ) -> dict[str, dict[str, float]]:
    return {vid: {"rotation_deg": rotation_error_deg(truth[vid][:3, :3], pose[:3, :3]),
                  "translation_m": float(np.linalg.norm(pose[:3, 3] - truth[vid][:3, 3]))}
            for vid, pose in est.items() if vid in truth}


def projection_difference(est: Camera, truth: Camera, step: int = 4) -> dict[str, object]:
    """Pixel displacement field d(p) = |project_truth(lift_est(p)) - p| (pixels) over the
    truth's valid region on a grid every ``step`` pixels (see the module docstring)."""
    grid = pixel_grid(truth, step)
    true_rays, inside = truth.unproject(grid)
    pixels = grid[inside]
    rays, lifted = est.unproject(pixels)
    back, projected = truth.project(np.where(lifted[:, None], rays, 0.0))
    ok = lifted & projected
    d = np.linalg.norm(back[ok] - pixels[ok], axis=1)
    theta = np.degrees(np.arccos(np.clip(true_rays[inside][ok, 2], -1.0, 1.0)))
    return {
        "mean": float(d.mean()) if d.size else math.nan,
        "max": float(d.max()) if d.size else math.nan,
        "uncovered_fraction": float(1.0 - ok.mean()) if ok.size else 1.0,
        "grid_step_px": step,
        "_pixels": pixels[ok], "_displacement": d, "_theta_deg": theta,
    }
