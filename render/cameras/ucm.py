"""Unified camera model in basalt's alpha form (``ucm``; Usenko, Demmel, Cremers 2018).

Parameters ``fx, fy, cx, cy`` (pixels) and ``alpha`` in [0, 1). With d = |X|::

    u = fx x / (alpha d + (1 - alpha) z) + cx,   v = fy y / (alpha d + (1 - alpha) z) + cy

It is the Mei model without distortion or skew: xi = alpha / (1 - alpha),
f_mei = f_ucm / (1 - alpha) (:meth:`UnifiedCamera.to_ucm` converts exactly).

Valid region:

* project: z > -w d with w = alpha / (1 - alpha) if alpha <= 0.5, else (1 - alpha) / alpha;
* unproject: with m = ((u - cx) / fx, (v - cy) / fy) and r2 = |m|^2, r2 <= 1 / (2 alpha - 1)
  when alpha > 0.5 (inside the image circle); the ray is the Mei lift of m (1 - alpha).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omnisynth.render.cameras.base import (
    CameraModelBase,
    CameraParameterError,
    with_nan,
)
from omnisynth.render.cameras.unified import normalised_to_sphere

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "alpha")


def _w(alpha: float) -> float:
    return alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> pixels (..., 2) and validity (...), as in the module docstring."""
    fx, fy, cx, cy, alpha = params
    pts = np.asarray(points, dtype=np.float64)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    d = np.linalg.norm(pts, axis=-1)
    denom = alpha * d + (1.0 - alpha) * z
    valid = (d > 0) & (z > -_w(alpha) * d) & (denom > 0)
    safe = np.where(valid, denom, 1.0)
    uv = np.stack([fx * x / safe + cx, fy * y / safe + cy], axis=-1)
    return with_nan(uv, valid), valid


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...), as in the module docstring."""
    fx, fy, cx, cy, alpha = params
    px = np.asarray(pixels, dtype=np.float64)
    mx, my = (px[..., 0] - cx) / fx, (px[..., 1] - cy) / fy
    xi = alpha / (1.0 - alpha)
    rx, ry, rz, valid = normalised_to_sphere(mx * (1.0 - alpha), my * (1.0 - alpha), xi,
                                             np.sqrt, np.where)
    valid &= np.isfinite(mx) & np.isfinite(my)
    return with_nan(np.stack([rx, ry, rz], axis=-1), valid), valid


@dataclass(frozen=True)
class UcmCamera(CameraModelBase):
    """basalt's ``ucm``: fx, fy, cx, cy in pixels (fx, fy > 0), alpha in [0, 1)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    alpha: float

    MODEL = "ucm"
    PARAMETER_NAMES = PARAMETER_NAMES
    PROJECT = staticmethod(project)
    UNPROJECT = staticmethod(unproject)
    POSITIVE = ("fx", "fy")

    def _check(self) -> None:
        if not 0.0 <= self.alpha < 1.0:
            raise CameraParameterError(f"camera.alpha: must be in [0, 1), got {self.alpha}")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians): arccos(-w)."""
        return float(np.arccos(-_w(self.alpha)))
