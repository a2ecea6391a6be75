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
theta_d < theta_d(theta_max) where the Newton residual is below 1e-9 (radians).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnisynth.render.cameras.base import CameraModelBase, unit_rows, with_nan

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")
NEWTON_ITERATIONS = 20
_RESIDUAL_RAD = 1e-9


def _theta_d(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    t2 = theta * theta
    return theta * (1 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def _slope(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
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


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...), as in the module docstring."""
    fx, fy, cx, cy = params[:4]
    k = np.asarray(params[4:], dtype=float)
    px = np.asarray(pixels, dtype=np.float64)
    mx, my = (px[..., 0] - cx) / fx, (px[..., 1] - cy) / fy
    rd = np.hypot(mx, my)
    t_max = theta_max(k)
    valid = np.isfinite(rd) & (rd < _theta_d(np.array(t_max), k))
    target = np.where(valid, rd, 0.0)
    theta = target.copy()
    with np.errstate(all="ignore"):
        for _ in range(NEWTON_ITERATIONS):
            theta = theta - (_theta_d(theta, k) - target) / _slope(theta, k)
        valid &= np.isfinite(theta) & (np.abs(_theta_d(theta, k) - target) <= _RESIDUAL_RAD)
        valid &= (theta >= 0) & (theta < t_max)
    sin = np.sin(theta)
    ratio = np.where(rd > 1e-15, sin / np.where(rd > 1e-15, rd, 1.0), 1.0)
    rays = np.stack([ratio * mx, ratio * my, np.cos(theta)], axis=-1)
    return with_nan(rays, valid), valid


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
    POSITIVE = ("fx", "fy")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians), see :func:`theta_max`."""
        return theta_max(self.params()[4:])
