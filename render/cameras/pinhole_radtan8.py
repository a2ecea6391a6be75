"""Pinhole camera with OpenCV's rational radial-tangential distortion (``pinhole_radtan8``):
``cv2.calibrateCamera`` with ``CALIB_RATIONAL_MODEL`` (D = k1 k2 p1 p2 k3 k4 k5 k6), mrcal's
``LENSMODEL_OPENCV8``; OpenCV's 5-coefficient model and mrcal's ``LENSMODEL_OPENCV5`` are the
case k4 = k5 = k6 = 0.

Parameters ``fx, fy, cx, cy`` (pixels) and ``k1, k2, p1, p2, k3, k4, k5, k6`` (OpenCV's order)::

    x = X / Z,  y = Y / Z,  r2 = x^2 + y^2
    rad = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    xd = x rad + 2 p1 x y + p2 (r2 + 2 x^2),   yd = y rad + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx xd + cx,   v = fy yd + cy

Unprojection: :data:`NEWTON_ITERATIONS` Newton steps on the distortion from the distorted
point (as the unified model's lift), then ray = (x, y, 1) / |(x, y, 1)|.

Valid region:

* project: Z > 0, theta < ``max_theta`` (the first angle where the radial mapping
  r -> r rad(r^2) stops increasing or its denominator reaches 0: beyond it the image folds;
  pi / 2 if it never does), and the distortion's Jacobian determinant is positive there. The
  tangential terms are not part of ``max_theta``: where they fold the image (far out, where
  p r^2 outgrows r rad), the determinant rejects rays below it, as the unified model's;
* unproject: the Newton residual is at most :data:`RESIDUAL_TOLERANCE_PX` pixels, the
  Jacobian determinant is positive and the undistorted point lies inside ``max_theta``.

With k3 = k4 = k5 = k6 = 0 it is the unified model with xi = 0 (cv2.omnidir's formula, Kalibr's
pinhole-radtan, mrcal's LENSMODEL_OPENCV4).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnisynth.render.cameras.base import CameraModelBase, with_nan

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
NEWTON_ITERATIONS = 30
"""Newton steps of the undistortion (a rational map converges more slowly near its fold than
the unified model's polynomial, whose lift takes 10)."""
RESIDUAL_TOLERANCE_PX = 1e-3
"""Largest accepted undistortion residual (pixels), as the unified model's lift."""


def _radial(r2: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(numerator, denominator, d rad / d r2) of the rational radial factor."""
    k1, k2, _, _, k3, k4, k5, k6 = k
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
    dden = k4 + r2 * (2.0 * k5 + 3.0 * r2 * k6)
    with np.errstate(all="ignore"):
        drad = (dnum * den - num * dden) / (den * den)
    return num, den, drad


def distort(x: np.ndarray, y: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The module docstring's (xd, yd) of the normalised point (x, y)."""
    p1, p2 = k[2], k[3]
    r2 = x * x + y * y
    num, den, _ = _radial(r2, k)
    with np.errstate(all="ignore"):
        rad = num / den
    return (x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def jacobian(x: np.ndarray, y: np.ndarray, k: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(dxd/dx, dxd/dy, dyd/dx, dyd/dy) of :func:`distort`."""
    p1, p2 = k[2], k[3]
    r2 = x * x + y * y
    num, den, drad = _radial(r2, k)
    with np.errstate(all="ignore"):
        rad = num / den
    a = rad + 2.0 * x * x * drad + 2.0 * p1 * y + 6.0 * p2 * x
    b = 2.0 * x * y * drad + 2.0 * p1 * x + 2.0 * p2 * y
    d = rad + 2.0 * y * y * drad + 6.0 * p1 * y + 2.0 * p2 * x
    return a, b, b, d


def theta_max(k: np.ndarray) -> float:
    """First angle in (0, pi/2) where d(r rad(r^2))/dr <= 0 or the denominator <= 0 (a dense
    scan in theta, then bisection), or pi / 2."""
    k = np.asarray(k, dtype=float)

    def bad(theta: np.ndarray) -> np.ndarray:
        r2 = np.tan(theta) ** 2
        num, den, drad = _radial(r2, k)
        with np.errstate(all="ignore"):
            slope = num / den + 2.0 * r2 * drad
        return ~((den > 0) & (slope > 0))

    grid = np.linspace(0.0, math.pi / 2, 4097)[:-1]
    hits = np.flatnonzero(bad(grid))
    if hits.size == 0:
        return math.pi / 2
    lo, hi = grid[hits[0] - 1], grid[hits[0]]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if bad(np.array(mid)) else (mid, hi)
    return float(lo)


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> pixels (..., 2) and validity (...), as in the module docstring."""
    fx, fy, cx, cy = (float(v) for v in params[:4])
    k = np.asarray(params[4:], dtype=float)
    pts = np.asarray(points, dtype=np.float64)
    z = pts[..., 2]
    valid = z > 0
    safe = np.where(valid, z, 1.0)
    x, y = np.where(valid, pts[..., 0] / safe, 0.0), np.where(valid, pts[..., 1] / safe, 0.0)
    valid &= np.hypot(x, y) < math.tan(theta_max(k))
    with np.errstate(all="ignore"):
        xd, yd = distort(x, y, k)
        a, b, c, d = jacobian(x, y, k)
        valid &= (a * d - b * c) > 0.0
    uv = np.stack([fx * xd + cx, fy * yd + cy], axis=-1)
    return with_nan(uv, valid), valid


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...), as in the module docstring."""
    fx, fy, cx, cy = (float(v) for v in params[:4])
    k = np.asarray(params[4:], dtype=float)
    px = np.asarray(pixels, dtype=np.float64)
    xd, yd = (px[..., 0] - cx) / fx, (px[..., 1] - cy) / fy
    valid = np.isfinite(xd) & np.isfinite(yd)
    xd, yd = np.where(valid, xd, 0.0), np.where(valid, yd, 0.0)
    x, y = xd, yd
    with np.errstate(all="ignore"):
        for _ in range(NEWTON_ITERATIONS):
            fxd, fyd = distort(x, y, k)
            ex, ey = fxd - xd, fyd - yd
            a, b, c, d = jacobian(x, y, k)
            det = a * d - b * c
            x = x - (d * ex - b * ey) / det
            y = y - (a * ey - c * ex) / det
        fxd, fyd = distort(x, y, k)
        residual = np.hypot(fxd - xd, fyd - yd) * max(fx, fy)
        a, b, c, d = jacobian(x, y, k)
        valid &= np.isfinite(residual) & (residual <= RESIDUAL_TOLERANCE_PX)
        valid &= (a * d - b * c) > 0.0
        valid &= np.hypot(x, y) < math.tan(theta_max(k))
    rays = np.stack([np.where(valid, x, 0.0), np.where(valid, y, 0.0), np.ones_like(x)],
                    axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    return with_nan(rays, valid), valid


@dataclass(frozen=True)
class PinholeRadtan8Camera(CameraModelBase):
    """``pinhole_radtan8``: fx, fy, cx, cy in pixels (fx, fy > 0), k1 k2 p1 p2 k3 k4 k5 k6
    (finite, default 0)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0
    k5: float = 0.0
    k6: float = 0.0

    MODEL = "pinhole_radtan8"
    PARAMETER_NAMES = PARAMETER_NAMES
    PROJECT = staticmethod(project)
    UNPROJECT = staticmethod(unproject)
    POSITIVE = ("fx", "fy")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians), see :func:`theta_max`."""
        return theta_max(self.params()[4:])
