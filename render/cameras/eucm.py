"""Enhanced unified camera model (``eucm``; Khomenko, Mesquita, Borges, Meinhardt 2016), as
basalt-headers' ``ExtendedUnifiedCamera`` (include/basalt/camera/extended_camera.hpp) and
Kalibr's ``eucm`` write it.

Parameters ``fx, fy, cx, cy`` (pixels), ``alpha`` in [0, 1] and ``beta`` > 0::

    d = sqrt(beta (x^2 + y^2) + z^2),   m = alpha d + (1 - alpha) z
    u = fx x / m + cx,   v = fy y / m + cy

Unprojection (closed form): with mx = (u - cx) / fx, my = (v - cy) / fy, r2 = mx^2 + my^2::

    mz = (1 - beta alpha^2 r2) / (alpha sqrt(1 - (2 alpha - 1) beta r2) + 1 - alpha)
    ray = (mx, my, mz) / |(mx, my, mz)|

Valid region (basalt's):

* project: z > -w d (d as above, not |X|), w = alpha / (1 - alpha) if alpha <= 0.5, else
  (1 - alpha) / alpha; on the unit sphere that is theta < arccos(-w sqrt(beta) /
  sqrt(1 - w^2 + w^2 beta));
* unproject: r2 < 1 / (beta (2 alpha - 1)) when alpha > 0.5 (the image circle, where the
  boundary ray images), and the ray lies in project's region (rounding at the circle).

It is ``ucm`` applied to (sqrt(beta) x, sqrt(beta) y, z) with focal lengths f / sqrt(beta), so
with beta = 1 it is ``ucm`` with the same fx, fy, cx, cy and alpha.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omnisynth.render.cameras.base import CameraModelBase, CameraParameterError, with_nan

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "alpha", "beta")


def _w(alpha: float) -> float:
    return alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> pixels (..., 2) and validity (...), as in the module docstring."""
    fx, fy, cx, cy, alpha, beta = (float(v) for v in params)
    pts = np.asarray(points, dtype=np.float64)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    d = np.sqrt(beta * (x * x + y * y) + z * z)
    m = alpha * d + (1.0 - alpha) * z
    valid = (d > 0) & (z > -_w(alpha) * d) & (m > 0)
    safe = np.where(valid, m, 1.0)
    uv = np.stack([fx * x / safe + cx, fy * y / safe + cy], axis=-1)
    return with_nan(uv, valid), valid


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...), as in the module docstring."""
    fx, fy, cx, cy, alpha, beta = (float(v) for v in params)
    px = np.asarray(pixels, dtype=np.float64)
    mx, my = (px[..., 0] - cx) / fx, (px[..., 1] - cy) / fy
    r2 = mx * mx + my * my
    valid = np.isfinite(r2)
    if alpha > 0.5:
        valid &= r2 < 1.0 / (beta * (2.0 * alpha - 1.0))
    inner = np.where(valid, 1.0 - (2.0 * alpha - 1.0) * beta * r2, 1.0)
    mz = (1.0 - beta * alpha * alpha * r2) / (alpha * np.sqrt(np.maximum(inner, 0.0))
                                              + 1.0 - alpha)
    rays = np.stack([mx, my, np.where(valid, mz, 1.0)], axis=-1)
    norm = np.linalg.norm(rays, axis=-1, keepdims=True)
    rays = rays / np.where(norm > 0, norm, 1.0)
    x, y, z = rays[..., 0], rays[..., 1], rays[..., 2]
    valid &= z > -_w(alpha) * np.sqrt(beta * (x * x + y * y) + z * z)
    return with_nan(rays, valid), valid


@dataclass(frozen=True)
class EucmCamera(CameraModelBase):
    """basalt's and Kalibr's ``eucm``: fx, fy, cx, cy in pixels (fx, fy > 0), alpha in [0, 1],
    beta > 0."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    alpha: float
    beta: float = 1.0

    MODEL = "eucm"
    PARAMETER_NAMES = PARAMETER_NAMES
    PROJECT = staticmethod(project)
    UNPROJECT = staticmethod(unproject)
    POSITIVE = ("fx", "fy")

    def _check(self) -> None:
        if not 0.0 <= self.alpha <= 1.0:
            raise CameraParameterError(f"camera.alpha: must be in [0, 1], got {self.alpha}")
        if not self.beta > 0.0:
            raise CameraParameterError(f"camera.beta: must be > 0, got {self.beta}")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians), see the module docstring."""
        w, beta = _w(self.alpha), self.beta
        return float(np.arccos(-w * np.sqrt(beta) / np.sqrt(1.0 - w * w + w * w * beta)))
