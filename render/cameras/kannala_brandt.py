"""Kannala-Brandt equidistant polynomial (``kb4``), as OpenCV's ``cv2.fisheye`` and basalt write it.

Parameters ``fx, fy, cx, cy`` (pixels) and ``k1 .. k4``::

    theta = atan2(sqrt(x^2 + y^2), z)           (atan2: also beyond 90 degrees, as basalt's kb4;
                                                  cv2.fisheye itself uses atan(r / z), z > 0)
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    u = fx theta_d x / r + cx,   v = fy theta_d y / r + cy      (pixels, OpenCV convention)

Unprojection solves theta_d(theta) = |((u - cx) / fx, (v - cy) / fy)| for theta by
:data:`NEWTON_ITERATIONS` Newton steps from theta = theta_d.

Valid region: theta < theta_max, the first angle in (0, pi] where d theta_d / d theta = 0
(pi if the polynomial keeps increasing), so that the mapping is one to one; unproject accepts
theta_d < theta_d(theta_max) where the Newton residual |theta_d(theta) - r_d| max(fx, fy) is at
most :data:`RESIDUAL_TOLERANCE_PX` pixels plus :data:`RESIDUAL_RELATIVE` of the pixel's
distance from the principal point, and 0 <= theta < theta_max.

The lift is one array-generic function, :func:`lift` (numpy float64 for :func:`unproject`,
Dr.Jit float32 for the Mitsuba sensor, ``model = "kb4"``): one Newton count, one tolerance,
one validity rule, so the sensor's zero-weight pixels are the pixels :func:`unproject` marks
invalid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from omnisynth.render.cameras.base import (
    Array,
    ArrayOps,
    CameraModelBase,
    unit_rows,
    unproject_by_lift,
    with_nan,
)

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
NEWTON_ITERATIONS = 20
"""Newton steps of theta_d(theta) = r_d, numpy side and Mitsuba sensor alike."""
RESIDUAL_TOLERANCE_PX = 1e-3
"""Largest accepted Newton residual |theta_d(theta) - r_d| max(fx, fy), in pixels, at the
principal point: the lifted ray images within 1e-3 px of the pixel, as the unified model's
lift; :data:`RESIDUAL_RELATIVE` is added per pixel of distance from the principal point.
(Until issue 22 the numpy side accepted 1e-9 rad, which float32 cannot reach.)"""
RESIDUAL_RELATIVE = 2e-6
"""The residual's allowance per pixel of distance r_d max(fx, fy) from the principal point:
float32 (the sensor) leaves a few ulps of r_d (1.2e-7 relative each), measured up to 3.6e-7
of the distance (kb4 cameras from 640x480 to 5120x3840: 7.3e-4 px at 3200 px out), so a
fixed 1e-3 px would fail every large frame's rim; float64 leaves ~1e-13 px."""


def _theta_d(theta: Array, k: Sequence[Array]) -> Array:
    """theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8) (Horner's form)."""
    t2 = theta * theta
    return theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def _slope(theta: Array, k: Sequence[Array]) -> Array:
    """d theta_d / d theta = 1 + 3 k1 theta^2 + 5 k2 theta^4 + 7 k3 theta^6 + 9 k4 theta^8."""
    t2 = theta * theta
    return 1 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))


def theta_max(k: np.ndarray) -> float:
    """First zero of d theta_d / d theta in (0, pi], or pi: a dense scan, then bisection."""
    k = np.asarray(k, dtype=float)
    grid = np.linspace(0.0, math.pi, 4097)
    negative = np.flatnonzero(_slope(grid, k) <= 0)
    if negative.size == 0:
        return math.pi
    lo, hi = grid[negative[0] - 1], grid[negative[0]]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _slope(np.array(mid), k) > 0 else (lo, mid)
    return float(lo)


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> pixels (..., 2) and validity (...), as in the module docstring."""
    fx, fy, cx, cy = params[:4]
    k = np.asarray(params[4:], dtype=float)
    unit, norm = unit_rows(points)
    x, y, z = unit[..., 0], unit[..., 1], unit[..., 2]
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)
    # theta_d / r -> 1 as r -> 0 (theta ~ r on the unit sphere)
    scale = np.where(r > 1e-15, _theta_d(theta, k) / np.where(r > 1e-15, r, 1.0), 1.0)
    valid = (norm > 0) & (theta < theta_max(k))
    uv = np.stack([fx * scale * x + cx, fy * scale * y + cy], axis=-1)
    return with_nan(uv, valid), valid


def lift_constants(values: Mapping[str, float]) -> dict[str, float | bool]:
    """``theta_max`` (:func:`theta_max`, radians) and ``rd_max`` = theta_d(theta_max), the
    largest distorted radius that lifts (normalised units), float64."""
    k = np.array([float(values[n]) for n in ("k1", "k2", "k3", "k4")])
    t_max = theta_max(k)
    return {"theta_max": t_max, "rd_max": float(_theta_d(np.array(t_max), k))}


def lift(u: Array, v: Array, p: Mapping[str, Array], c: Mapping[str, float | bool],
         ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """The one lift and validity rule: pixel (u, v) -> unit ray (X, Y, Z) and valid.

    r_d = |((u - cx) / fx, (v - cy) / fy)| < ``rd_max``, then :data:`NEWTON_ITERATIONS`
    Newton steps on theta_d(theta) = r_d from theta = r_d, accepted where the residual is at
    most :data:`RESIDUAL_TOLERANCE_PX` + :data:`RESIDUAL_RELATIVE` r_d max(fx, fy) pixels and
    0 <= theta < ``theta_max`` (``c`` from
    :func:`lift_constants`); ray = (sin(theta) m / r_d, cos(theta)). Invalid rays are
    (0, 0, 1). ``p`` maps every name of :data:`PARAMETER_NAMES`.
    """
    k = (p["k1"], p["k2"], p["k3"], p["k4"])
    mx, my = (u - p["cx"]) / p["fx"], (v - p["cy"]) / p["fy"]
    rd = ops.sqrt(mx * mx + my * my)
    valid = ops.isfinite(rd) & (rd < c["rd_max"])
    target = ops.where(valid, rd, 0.0)
    theta = target
    for _ in range(NEWTON_ITERATIONS):
        theta = theta - (_theta_d(theta, k) - target) / _slope(theta, k)
    f = ops.maximum(p["fx"], p["fy"])
    residual = ops.abs(_theta_d(theta, k) - target) * f
    tolerance = RESIDUAL_TOLERANCE_PX + RESIDUAL_RELATIVE * target * f
    valid = (valid & ops.isfinite(theta) & (residual <= tolerance)
             & (theta >= 0.0) & (theta < c["theta_max"]))
    theta = ops.where(valid, theta, 0.0)
    # sin(theta) / r_d -> 1 as r_d -> 0 (theta ~ r_d)
    ratio = ops.where(rd > 1e-15, ops.sin(theta) / ops.where(rd > 1e-15, rd, 1.0), 1.0)
    return (ops.where(valid, ratio * mx, 0.0), ops.where(valid, ratio * my, 0.0),
            ops.where(valid, ops.cos(theta), 1.0), valid)


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...) by :func:`lift`."""
    return unproject_by_lift(lift, lift_constants, PARAMETER_NAMES, params, pixels)


@dataclass(frozen=True)
class KannalaBrandtCamera(CameraModelBase):
    """``kb4``: fx, fy, cx, cy in pixels (fx, fy > 0), k1 .. k4 (finite)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0

    MODEL = "kb4"
    PARAMETER_NAMES = PARAMETER_NAMES
    PROJECT = staticmethod(project)
    UNPROJECT = staticmethod(unproject)
    LIFT = staticmethod(lift)
    LIFT_CONSTANTS = staticmethod(lift_constants)
    POSITIVE = ("fx", "fy")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians), see :func:`theta_max`."""
        return theta_max(self.params()[4:])
