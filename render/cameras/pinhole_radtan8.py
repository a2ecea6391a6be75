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
* unproject: the Newton residual is at most :data:`RESIDUAL_TOLERANCE_PX` pixels (plus
  :data:`RESIDUAL_RELATIVE` of the pixel's distance from the principal point), the Jacobian
  determinant is positive, the undistorted point lies inside ``max_theta`` and, for a radial
  fold, the pixel inside the fold's image.

With k3 = k4 = k5 = k6 = 0 it is the unified model with xi = 0 (cv2.omnidir's formula, Kalibr's
pinhole-radtan, mrcal's LENSMODEL_OPENCV4).

The lift is one array-generic function, :func:`lift` (numpy float64 for :func:`unproject`,
Dr.Jit float32 for the Mitsuba sensor, ``model = "pinhole_radtan8"``): one Newton count, one
tolerance, one validity rule, so the sensor's zero-weight pixels are the pixels
:func:`unproject` marks invalid. Without distortion (all eight terms 0) the Newton steps are
skipped: they would return the distorted point unchanged, residual 0.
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
    unproject_by_lift,
    with_nan,
)

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
DISTORTION_NAMES = PARAMETER_NAMES[4:]
NEWTON_ITERATIONS = 30
"""Newton steps of the undistortion (a rational map converges more slowly near its fold than
the unified model's polynomial, whose lift takes 10), numpy side and Mitsuba sensor alike."""
RESIDUAL_TOLERANCE_PX = 1e-3
"""Largest accepted undistortion residual |distort(x, y) - (xd, yd)| max(fx, fy), in pixels,
at the principal point, as the unified model's lift; :data:`RESIDUAL_RELATIVE` is added per
pixel of distance from the principal point."""
RESIDUAL_RELATIVE = 2e-6
"""The residual's allowance per pixel of distance |(xd, yd)| max(fx, fy) from the principal
point: float32 (the sensor) leaves a few ulps of the distorted point (1.2e-7 relative each),
measured up to 4.4e-7 of the distance (1.4e-3 px at 3200 px out on mrcal's OPENCV8 lens at
5120x3840), which a fixed 1e-3 px would refuse; float64 leaves ~1e-12 px."""


def _radial(r2: Array, k: Sequence[Array]) -> tuple[Array, Array, Array]:
    """(numerator, denominator, d rad / d r2) of the rational radial factor (array-generic;
    numpy callers silence its divisions by zero)."""
    k1, k2, _, _, k3, k4, k5, k6 = k
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
    dden = k4 + r2 * (2.0 * k5 + 3.0 * r2 * k6)
    drad = (dnum * den - num * dden) / (den * den)
    return num, den, drad


def distort(x: Array, y: Array, k: Sequence[Array]) -> tuple[Array, Array]:
    """The module docstring's (xd, yd) of the normalised point (x, y) (array-generic)."""
    p1, p2 = k[2], k[3]
    r2 = x * x + y * y
    num, den, _ = _radial(r2, k)
    rad = num / den
    return (x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


def jacobian(x: Array, y: Array, k: Sequence[Array]
             ) -> tuple[Array, Array, Array, Array]:
    """(dxd/dx, dxd/dy, dyd/dx, dyd/dy) of :func:`distort` (array-generic)."""
    p1, p2 = k[2], k[3]
    r2 = x * x + y * y
    num, den, drad = _radial(r2, k)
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
        with np.errstate(all="ignore"):
            num, den, drad = _radial(r2, k)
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


def lift_constants(values: Mapping[str, float]) -> dict[str, float | bool]:
    """From float64 values: ``tan_max`` = tan(:func:`theta_max`), the largest undistorted
    normalised radius that lifts; ``rd_max``, the image of the radial fold (its distorted
    radius tan_max rad(tan_max^2)) where the distortion is radial (p1 = p2 = 0) and folds
    before 90 degrees, else inf; ``has_distortion`` (any of the eight terms non-zero)."""
    k = np.array([float(values[n]) for n in DISTORTION_NAMES])
    t_max = theta_max(k)
    tan_max = math.tan(t_max)
    rd_max = math.inf
    if t_max < math.pi / 2 and k[2] == 0.0 and k[3] == 0.0:
        rd_max = float(distort(np.array(tan_max), np.array(0.0), k)[0])
    return {"tan_max": tan_max, "rd_max": rd_max, "has_distortion": bool(np.any(k != 0.0))}


def lift(u: Array, v: Array, p: Mapping[str, Array], c: Mapping[str, float | bool],
         ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """The one lift and validity rule: pixel (u, v) -> unit ray (X, Y, Z) and valid.

    (xd, yd) = ((u - cx) / fx, (v - cy) / fy), valid where |(xd, yd)| < ``rd_max``; with
    distortion, :data:`NEWTON_ITERATIONS` Newton steps on :func:`distort` from (xd, yd),
    accepted where the residual is at most :data:`RESIDUAL_TOLERANCE_PX` +
    :data:`RESIDUAL_RELATIVE` |(xd, yd)| max(fx, fy) pixels and the Jacobian determinant is
    positive; then valid where |(x, y)| < ``tan_max`` (``c`` from
    :func:`lift_constants`); ray = (x, y, 1) / norm. Invalid rays are (0, 0, 1). ``p`` maps
    every name of :data:`PARAMETER_NAMES`.

    The test on the pixel, |(xd, yd)| < ``rd_max``, decides a radial fold's edge where the
    Newton steps cannot: there the residual changes little along the radius, so the pixels
    within the tolerance (about 1e-4 px) outside the fold's image were accepted or not by
    rounding (numpy's own mask flipped back and forth there, and float32 disagreed with it).
    """
    xd, yd = (u - p["cx"]) / p["fx"], (v - p["cy"]) / p["fy"]
    valid = ops.isfinite(xd) & ops.isfinite(yd) & (ops.sqrt(xd * xd + yd * yd) < c["rd_max"])
    xd, yd = ops.where(valid, xd, 0.0), ops.where(valid, yd, 0.0)
    x, y = xd, yd
    if c["has_distortion"]:
        k = tuple(p[n] for n in DISTORTION_NAMES)
        for _ in range(NEWTON_ITERATIONS):
            fxd, fyd = distort(x, y, k)
            ex, ey = fxd - xd, fyd - yd
            a, b, cc, d = jacobian(x, y, k)
            det = a * d - b * cc
            x = x - (d * ex - b * ey) / det
            y = y - (a * ey - cc * ex) / det
        fxd, fyd = distort(x, y, k)
        ex, ey = fxd - xd, fyd - yd
        f = ops.maximum(p["fx"], p["fy"])
        residual = ops.sqrt(ex * ex + ey * ey) * f
        tolerance = RESIDUAL_TOLERANCE_PX + RESIDUAL_RELATIVE * ops.sqrt(xd * xd + yd * yd) * f
        a, b, cc, d = jacobian(x, y, k)
        valid = (valid & ops.isfinite(residual) & (residual <= tolerance)
                 & ((a * d - b * cc) > 0.0))
    valid = valid & (ops.sqrt(x * x + y * y) < c["tan_max"])
    x, y = ops.where(valid, x, 0.0), ops.where(valid, y, 0.0)
    norm = ops.sqrt(x * x + y * y + 1.0)
    return x / norm, y / norm, 1.0 / norm, valid


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...) by :func:`lift`."""
    return unproject_by_lift(lift, lift_constants, PARAMETER_NAMES, params, pixels)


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
    LIFT = staticmethod(lift)
    LIFT_CONSTANTS = staticmethod(lift_constants)
    POSITIVE = ("fx", "fy")

    @property
    def max_theta(self) -> float:
        """Largest valid angle from the optical axis (radians), see :func:`theta_max`."""
        return theta_max(self.params()[4:])
