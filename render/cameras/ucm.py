"""Unified camera model in basalt's alpha form (``ucm``; Usenko, Demmel, Cremers 2018).

Parameters ``fx, fy, cx, cy`` (pixels) and ``alpha`` in [0, 1). With d = |X|::

    u = fx x / (alpha d + (1 - alpha) z) + cx,   v = fy y / (alpha d + (1 - alpha) z) + cy

It is the Mei model without distortion or skew: xi = alpha / (1 - alpha),
f_mei = f_ucm / (1 - alpha) (:meth:`UnifiedCamera.to_ucm` converts exactly).

Valid region:

* project: z > -w d with w = alpha / (1 - alpha) if alpha <= 0.5, else (1 - alpha) / alpha;
* unproject: with m = ((u - cx) / fx, (v - cy) / fy) and r2 = |m|^2, r2 <= 1 / (2 alpha - 1)
  when alpha > 0.5 (inside the image circle); the ray is the Mei lift of m (1 - alpha).

The lift is one array-generic function, :func:`lift` (numpy float64 for :func:`unproject`,
Dr.Jit float32 for the Mitsuba sensor, ``model = "ucm"``): one rule, so the sensor's
zero-weight pixels are the pixels :func:`unproject` marks invalid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from omnisynth.render.cameras.base import (
    Array,
    ArrayOps,
    CameraModelBase,
    CameraParameterError,
    unproject_by_lift,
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


def lift_constants(values: Mapping[str, float]) -> dict[str, float | bool]:
    """Nothing of the ucm lift depends on the parameters alone: {}."""
    return {}


def lift(u: Array, v: Array, p: Mapping[str, Array], c: Mapping[str, float | bool],
         ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """The one lift and validity rule: pixel (u, v) -> unit ray (X, Y, Z) and valid.

    m = ((u - cx) / fx, (v - cy) / fy), then the unified model's lift of (1 - alpha) m with
    xi = alpha / (1 - alpha) (valid where 1 + (1 - xi^2) r2 >= 0: the image circle);
    invalid rays are (0, 0, 1). ``p`` maps every name of :data:`PARAMETER_NAMES`.
    """
    mx, my = (u - p["cx"]) / p["fx"], (v - p["cy"]) / p["fy"]
    valid = ops.isfinite(mx) & ops.isfinite(my)
    scale = 1.0 - p["alpha"]
    rx, ry, rz, inside = normalised_to_sphere(ops.where(valid, mx * scale, 0.0),
                                              ops.where(valid, my * scale, 0.0),
                                              p["alpha"] / scale, ops.sqrt, ops.where)
    return rx, ry, rz, valid & inside


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...) by :func:`lift`."""
    return unproject_by_lift(lift, lift_constants, PARAMETER_NAMES, params, pixels)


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
    LIFT = staticmethod(lift)
    LIFT_CONSTANTS = staticmethod(lift_constants)
    POSITIVE = ("fx", "fy")

    def _check(self) -> None:
        if not 0.0 <= self.alpha < 1.0:
            raise CameraParameterError(f"camera.alpha: must be in [0, 1), got {self.alpha}")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians): arccos(-w)."""
        return float(np.arccos(-_w(self.alpha)))
