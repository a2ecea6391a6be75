"""Double sphere model (``ds``; Usenko, Demmel, Cremers 2018, as in basalt-headers).

Parameters ``fx, fy, cx, cy`` (pixels), ``xi`` (the second sphere's offset) and ``alpha`` in
[0, 1]::

    d1 = |X|,  d2 = sqrt(x^2 + y^2 + (xi d1 + z)^2),  m = alpha d2 + (1 - alpha) (xi d1 + z)
    u = fx x / m + cx,   v = fy y / m + cy

Unprojection (closed form): with mx = (u - cx) / fx, my = (v - cy) / fy, r2 = mx^2 + my^2::

    mz = (1 - alpha^2 r2) / (alpha sqrt(1 - (2 alpha - 1) r2) + 1 - alpha)
    ray = (mz xi + sqrt(mz^2 + (1 - xi^2) r2)) / (mz^2 + r2) (mx, my, mz) - (0, 0, xi)

Valid region:

* project: z > -w2 d1 with w2 = (w1 + xi) / sqrt(2 w1 xi + xi^2 + 1),
  w1 = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha;
* unproject: r2 <= 1 / (2 alpha - 1) when alpha > 0.5, mz^2 + (1 - xi^2) r2 >= 0, and the ray
  lies in project's region (z > -w2). basalt's w2 is stricter than the model's own fold when
  xi != 0, so its image circle r2 <= 1 / (2 alpha - 1) reaches a little beyond the rays project
  accepts (0.45 px at xi = 0.3, alpha = 0.65): the last test keeps the two consistent.

With xi = 0 it is ``ucm`` with the same alpha; with alpha = 0 its formula is the unified
model's with that xi and f_mei = fx (its valid region, basalt's bound, is then stricter).

The lift is one array-generic function, :func:`lift` (numpy float64 for :func:`unproject`,
Dr.Jit float32 for the Mitsuba sensor, ``model = "ds"``): one rule, so the sensor's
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

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "xi", "alpha")


def _w2(xi: float, alpha: float) -> float:
    w1 = alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha
    return (w1 + xi) / np.sqrt(2.0 * w1 * xi + xi * xi + 1.0)


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> pixels (..., 2) and validity (...), as in the module docstring."""
    fx, fy, cx, cy, xi, alpha = params
    pts = np.asarray(points, dtype=np.float64)
    x, y, z = pts[..., 0], pts[..., 1], pts[..., 2]
    d1 = np.linalg.norm(pts, axis=-1)
    k = xi * d1 + z
    d2 = np.sqrt(x * x + y * y + k * k)
    m = alpha * d2 + (1.0 - alpha) * k
    valid = (d1 > 0) & (z > -_w2(xi, alpha) * d1) & (m > 0)
    safe = np.where(valid, m, 1.0)
    uv = np.stack([fx * x / safe + cx, fy * y / safe + cy], axis=-1)
    return with_nan(uv, valid), valid


def lift_constants(values: Mapping[str, float]) -> dict[str, float | bool]:
    """``w2`` (the module docstring's) and ``r2_max``, the image circle's squared normalised
    radius 1 / (2 alpha - 1) (inf for alpha <= 0.5), float64."""
    xi, alpha = float(values["xi"]), float(values["alpha"])
    return {"w2": float(_w2(xi, alpha)),
            "r2_max": 1.0 / (2.0 * alpha - 1.0) if alpha > 0.5 else math.inf}


def lift(u: Array, v: Array, p: Mapping[str, Array], c: Mapping[str, float | bool],
         ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """The one lift and validity rule: pixel (u, v) -> unit ray (X, Y, Z) and valid.

    The module docstring's closed form, valid where r2 <= ``r2_max``, mz^2 + (1 - xi^2) r2 >= 0
    and the unit ray has z > -w2 (``c`` from :func:`lift_constants`); invalid rays are
    (0, 0, 1). ``p`` maps every name of :data:`PARAMETER_NAMES`.
    """
    xi, alpha = p["xi"], p["alpha"]
    mx, my = (u - p["cx"]) / p["fx"], (v - p["cy"]) / p["fy"]
    r2 = mx * mx + my * my
    valid = ops.isfinite(r2) & (r2 <= c["r2_max"])
    inner = ops.where(valid, 1.0 - (2.0 * alpha - 1.0) * r2, 0.0)
    mz = (1.0 - alpha * alpha * r2) / (alpha * ops.sqrt(ops.maximum(inner, 0.0)) + 1.0 - alpha)
    disc = mz * mz + (1.0 - xi * xi) * r2
    valid = valid & (disc >= 0.0)
    coeff = (mz * xi + ops.sqrt(ops.where(valid, disc, 0.0))) / (mz * mz + r2)
    x, y, z = coeff * mx, coeff * my, coeff * mz - xi
    norm = ops.sqrt(x * x + y * y + z * z)
    valid = valid & (norm > 0.0)
    norm = ops.where(norm > 0.0, norm, 1.0)
    x, y, z = x / norm, y / norm, z / norm
    valid = valid & (z > -c["w2"])
    return (ops.where(valid, x, 0.0), ops.where(valid, y, 0.0), ops.where(valid, z, 1.0),
            valid)


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...) by :func:`lift`."""
    return unproject_by_lift(lift, lift_constants, PARAMETER_NAMES, params, pixels)


@dataclass(frozen=True)
class DoubleSphereCamera(CameraModelBase):
    """basalt's ``ds``: fx, fy, cx, cy in pixels (fx, fy > 0), xi in (-1, 1], alpha in
    [0, 1]."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    xi: float
    alpha: float

    MODEL = "ds"
    PARAMETER_NAMES = PARAMETER_NAMES
    PROJECT = staticmethod(project)
    UNPROJECT = staticmethod(unproject)
    LIFT = staticmethod(lift)
    LIFT_CONSTANTS = staticmethod(lift_constants)
    POSITIVE = ("fx", "fy")

    def _check(self) -> None:
        if not -1.0 < self.xi <= 1.0:
            raise CameraParameterError(f"camera.xi: must be in (-1, 1], got {self.xi}")
        if not 0.0 <= self.alpha <= 1.0:
            raise CameraParameterError(f"camera.alpha: must be in [0, 1], got {self.alpha}")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians): arccos(-w2)."""
        return float(np.arccos(np.clip(-_w2(self.xi, self.alpha), -1.0, 1.0)))
