"""Conversions of a unified-model camera to the models users bring.

* ``ucm`` (basalt / Usenko et al.): closed form (UnifiedCamera.to_ucm), exact;
* ``kb`` (Kannala-Brandt as cv2.fisheye) and ``ds`` (double sphere), models of
  :mod:`omnisynth.render.cameras`: no closed form, so the other model's parameters are fitted
  over the image: every ``step``-th pixel of the unified camera's valid region is lifted to its
  ray, and the pixel error of projecting those rays with the other model is minimised (least
  squares).

Each conversion reports the maximum and mean pixel error over those pixels.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import least_squares

from omnisynth.render.cameras import UnifiedCamera, double_sphere, kannala_brandt


def _grid(camera: UnifiedCamera, step: int, max_theta_deg: float | None):
    pixels = camera.pixel_grid(step).reshape(-1, 2)
    rays, valid = camera.unproject(pixels)
    if max_theta_deg is not None:
        valid &= rays[:, 2] > np.cos(np.radians(max_theta_deg)) - 1e-15
    return pixels[valid], rays[valid]


def _fit(project: Callable, x0: np.ndarray, pixels: np.ndarray, rays: np.ndarray
         ) -> tuple[np.ndarray, dict[str, float]]:
    def residual(p: np.ndarray) -> np.ndarray:
        uv, ok = project(p, rays)
        return np.where(ok[:, None], uv - pixels, 1e3).ravel()

    result = least_squares(residual, x0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                           max_nfev=20000)
    uv, ok = project(result.x, rays)
    err = np.linalg.norm(uv - pixels, axis=1)
    return result.x, {"max_px": float(err.max()), "mean_px": float(err.mean()),
                      "invalid_fraction": float(1 - ok.mean()), "pixels": int(len(pixels))}


def to_kannala_brandt(camera: UnifiedCamera, step: int = 4, max_theta_deg: float | None = None
                      ) -> tuple[dict[str, float], dict[str, float]]:
    pixels, rays = _grid(camera, step, max_theta_deg)
    f_eq = camera.fu / (1 + camera.xi)  # the focal length at the centre
    x0 = np.array([f_eq, camera.fv / (1 + camera.xi), camera.u0, camera.v0, 0, 0, 0, 0])
    params, err = _fit(kannala_brandt.project, x0, pixels, rays)
    return dict(zip(kannala_brandt.PARAMETER_NAMES, params.tolist(), strict=True)), err


def to_double_sphere(camera: UnifiedCamera, step: int = 4) -> tuple[dict[str, float],
                                                                    dict[str, float]]:
    pixels, rays = _grid(camera, step, None)
    ucm = camera.to_ucm()["intrinsics"] if camera.s == 0 and not camera.has_distortion else None
    x0 = (np.array([ucm["fx"], ucm["fy"], ucm["cx"], ucm["cy"], 0.0, ucm["alpha"]]) if ucm
          else np.array([camera.fu / 2, camera.fv / 2, camera.u0, camera.v0, 0.0, 0.5]))
    params, err = _fit(double_sphere.project, x0, pixels, rays)
    return dict(zip(double_sphere.PARAMETER_NAMES, params.tolist(), strict=True)), err


def to_ucm(camera: UnifiedCamera, step: int = 4) -> tuple[dict[str, float], dict[str, float]]:
    """The exact ucm form, with the pixel error of its projection (rounding only)."""
    pixels, rays = _grid(camera, step, None)
    p = camera.to_ucm()["intrinsics"]
    d = np.linalg.norm(rays, axis=1)
    m = p["alpha"] * d + (1 - p["alpha"]) * rays[:, 2]
    uv = np.stack([p["fx"] * rays[:, 0] / m + p["cx"], p["fy"] * rays[:, 1] / m + p["cy"]], 1)
    err = np.linalg.norm(uv - pixels, axis=1)
    return p, {"max_px": float(err.max()), "mean_px": float(err.mean()),
               "invalid_fraction": 0.0, "pixels": int(len(pixels))}
