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

The lift is one array-generic function, :func:`lift` (numpy float64 for :func:`unproject`,
Dr.Jit float32 for the Mitsuba sensor, ``model = "eucm"``): one rule, so the sensor's
zero-weight pixels are the pixels :func:`unproject` marks invalid.
"""

from __future__ import annotations

import math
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


def lift_constants(values: Mapping[str, float]) -> dict[str, float | bool]:
    """``w`` (the module docstring's, for the last test) and ``r2_max``, the image circle's
    squared normalised radius 1 / (beta (2 alpha - 1)) (inf for alpha <= 0.5), float64."""
    alpha, beta = float(values["alpha"]), float(values["beta"])
    return {"w": _w(alpha),
            "r2_max": 1.0 / (beta * (2.0 * alpha - 1.0)) if alpha > 0.5 else math.inf}


def lift(u: Array, v: Array, p: Mapping[str, Array], c: Mapping[str, float | bool],
         ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """The one lift and validity rule: pixel (u, v) -> unit ray (X, Y, Z) and valid.

    The module docstring's closed form, valid where r2 < ``r2_max`` and the ray satisfies
    z > -w sqrt(beta (x^2 + y^2) + z^2) (``c`` from :func:`lift_constants`); invalid rays
    are (0, 0, 1). ``p`` maps every name of :data:`PARAMETER_NAMES`.
    """
    alpha, beta = p["alpha"], p["beta"]
    mx, my = (u - p["cx"]) / p["fx"], (v - p["cy"]) / p["fy"]
    r2 = mx * mx + my * my
    valid = ops.isfinite(r2) & (r2 < c["r2_max"])
    inner = ops.where(valid, 1.0 - (2.0 * alpha - 1.0) * beta * r2, 1.0)
    mz = (1.0 - beta * alpha * alpha * r2) / (alpha * ops.sqrt(ops.maximum(inner, 0.0))
                                              + 1.0 - alpha)
    mx, my, mz = ops.where(valid, mx, 0.0), ops.where(valid, my, 0.0), ops.where(valid, mz, 1.0)
    norm = ops.sqrt(mx * mx + my * my + mz * mz)
    norm = ops.where(norm > 0.0, norm, 1.0)
    x, y, z = mx / norm, my / norm, mz / norm
    valid = valid & (z > -c["w"] * ops.sqrt(beta * (x * x + y * y) + z * z))
    return (ops.where(valid, x, 0.0), ops.where(valid, y, 0.0), ops.where(valid, z, 1.0),
            valid)


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...) by :func:`lift`."""
    return unproject_by_lift(lift, lift_constants, PARAMETER_NAMES, params, pixels)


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
    LIFT = staticmethod(lift)
    LIFT_CONSTANTS = staticmethod(lift_constants)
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
