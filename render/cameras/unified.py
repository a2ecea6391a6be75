"""The unified sphere camera model (Mei / OpenCV ``cv2.omnidir`` parameterisation).

One source of truth for the model: the numpy class :class:`UnifiedCamera` below and the
Mitsuba sensor (:mod:`omnisynth.render.sensor`) both call the array-generic functions of this
module, which work on numpy arrays and Dr.Jit arrays alike (the caller passes its array
library's functions as a :class:`~omnisynth.render.cameras.base.ArrayOps`). In
particular both lift a pixel with :func:`lift_pixel`: one Newton count, one residual
tolerance, one fold test, so the sensor's zero-weight pixels are the EXR ``valid`` layer.

Parameters (pixels unless stated), in OpenCV's order::

    K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]]     D = [k1, k2, p1, p2]     xi (unitless, >= 0)

Projection of a camera-frame point X (OpenCV frame: +x right, +y down, +z forward, metres):

    Xs = X / |X|
    x = Xs_x / (Xs_z + xi),  y = Xs_y / (Xs_z + xi)                   normalised plane
    r2 = x^2 + y^2,  rad = 1 + k1 r2 + k2 r2^2
    xd = x rad + 2 p1 x y + p2 (r2 + 2 x^2)
    yd = y rad + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fu xd + s yd + u0,  v = fv yd + v0                             pixels, (0,0) = centre
                                                                       of the top-left pixel
Lifting a pixel back to its unit ray: invert K, undo the distortion by Newton iterations, then

    eta = (xi + sqrt(1 + (1 - xi^2) r2)) / (r2 + 1),   ray = (eta x, eta y, eta - xi)

Without distortion the radius is r(theta) = f sin(theta) / (cos(theta) + xi) (Courbon et al.
2007, eq. 9), theta being the angle between the ray and the optical axis.

Validity is returned as a mask beside every result; nothing here raises on an invalid point:

* project: |X| > 0 and cos(theta) > -min(xi, 1/xi) (the second bound, for xi > 1, is the fold
  theta_max = arccos(-1/xi) beyond which r(theta) decreases again), and the distortion
  polynomial has a positive Jacobian determinant there (the image does not fold);
* unproject (lift): 1 + (1 - xi^2) r2 >= 0 (inside the image circle of normalised radius
  1/sqrt(xi^2 - 1) for xi > 1), the :data:`NEWTON_ITERATIONS` Newton steps of the undistortion
  reached a residual of at most :data:`RESIDUAL_TOLERANCE_PX` pixels, and the undistorted point
  lies where the distortion is invertible (positive Jacobian determinant).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from omnisynth.render.cameras.base import (  # ArrayOps, NUMPY_OPS: re-exported from here
    NUMPY_OPS,
    Array,
    ArrayOps,
    CameraModelBase,
    CameraParameterError,
    unit_rows,
    with_nan,
)

MODEL_NAME = "omnidir"
INTRINSIC_NAMES = ("fu", "fv", "s", "u0", "v0", "xi", "k1", "k2", "p1", "p2")
"""The model's parameter names, in the order used by solvers and by the Mitsuba plugin."""

NEWTON_ITERATIONS = 10
"""Newton steps of the undistortion, numpy side and Mitsuba sensor alike."""
RESIDUAL_TOLERANCE_PX = 1e-3
"""Largest accepted undistortion residual in pixels (normalised residual times max(fu, fv)).
The sensor works in float32, whose rounding leaves ~1e-5 px; a pixel that has not converged
to 1e-3 px after the Newton steps lies where the distortion folds or diverges."""


# ---------------------------------------------------------------------------------------------
# Array-generic maths (numpy, Python floats or Dr.Jit): one formula, used everywhere
# ---------------------------------------------------------------------------------------------


def sphere_to_normalised(xs: Array, ys: Array, zs: Array, xi: Array) -> tuple[Array, Array]:
    """Unit-sphere point -> normalised image plane: (xs / (zs + xi), ys / (zs + xi))."""
    denom = zs + xi
    return xs / denom, ys / denom


def distort(x: Array, y: Array, k1: Array, k2: Array, p1: Array, p2: Array
            ) -> tuple[Array, Array]:
    """Radial-tangential distortion on the normalised plane (OpenCV omnidir's terms).

    xd = x rad + 2 p1 x y + p2 (r2 + 2 x^2),  yd = y rad + p1 (r2 + 2 y^2) + 2 p2 x y,
    rad = 1 + k1 r2 + k2 r2^2.
    """
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + k2 * r2)
    xd = x * rad + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * rad + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def distortion_jacobian(x: Array, y: Array, k1: Array, k2: Array, p1: Array, p2: Array
                        ) -> tuple[Array, Array, Array, Array]:
    """Partial derivatives (dxd/dx, dxd/dy, dyd/dx, dyd/dy) of :func:`distort`."""
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + k2 * r2)
    drad = 2.0 * k1 + 4.0 * k2 * r2  # d rad / d x = drad * x,  d rad / d y = drad * y
    a = rad + drad * x * x + 2.0 * p1 * y + 6.0 * p2 * x
    b = drad * x * y + 2.0 * p1 * x + 2.0 * p2 * y
    d = rad + drad * y * y + 6.0 * p1 * y + 2.0 * p2 * x
    return a, b, b, d


def undistort(xd: Array, yd: Array, k1: Array, k2: Array, p1: Array, p2: Array,
              iterations: int) -> tuple[Array, Array, Array]:
    """Invert :func:`distort` by ``iterations`` Newton steps started at (xd, yd).

    Returns (x, y, residual) where residual = |distort(x, y) - (xd, yd)| (normalised units).
    Division by a vanishing determinant is avoided by the caller's validity test (det > 0).
    """
    x, y = xd, yd
    for _ in range(iterations):
        fx, fy = distort(x, y, k1, k2, p1, p2)
        ex, ey = fx - xd, fy - yd
        a, b, c, d = distortion_jacobian(x, y, k1, k2, p1, p2)
        det = a * d - b * c
        x = x - (d * ex - b * ey) / det
        y = y - (a * ey - c * ex) / det
    fx, fy = distort(x, y, k1, k2, p1, p2)
    ex, ey = fx - xd, fy - yd
    return x, y, ex * ex + ey * ey


def normalised_to_sphere(x: Array, y: Array, xi: Array, sqrt: Callable, where: Callable
                         ) -> tuple[Array, Array, Array, Array]:
    """Normalised plane -> unit ray: eta = (xi + sqrt(1 + (1 - xi^2) r2)) / (r2 + 1).

    Returns (X, Y, Z, valid) with valid = (1 + (1 - xi^2) r2 >= 0); invalid rays are (0, 0, 1).
    """
    r2 = x * x + y * y
    disc = 1.0 + (1.0 - xi * xi) * r2
    valid = disc >= 0.0
    root = sqrt(where(valid, disc, 0.0))
    eta = (xi + root) / (r2 + 1.0)
    rx = where(valid, eta * x, 0.0)
    ry = where(valid, eta * y, 0.0)
    rz = where(valid, eta - xi, 1.0)
    return rx, ry, rz, valid


def pixel_to_distorted(u: Array, v: Array, fu: Array, fv: Array, s: Array, u0: Array,
                       v0: Array) -> tuple[Array, Array]:
    """Invert K: yd = (v - v0) / fv,  xd = (u - u0 - s yd) / fu."""
    yd = (v - v0) / fv
    xd = (u - u0 - s * yd) / fu
    return xd, yd


def distorted_to_pixel(xd: Array, yd: Array, fu: Array, fv: Array, s: Array, u0: Array,
                       v0: Array) -> tuple[Array, Array]:
    """Apply K: u = fu xd + s yd + u0,  v = fv yd + v0."""
    return fu * xd + s * yd + u0, fv * yd + v0


def fold_cosine(xi: float) -> float:
    """Smallest cos(theta) that projects validly: -min(xi, 1/xi) (0 for a pinhole)."""
    if xi <= 0.0:
        return 0.0
    return -min(xi, 1.0 / xi)


def lift_pixel(u: Array, v: Array, intrinsics: Mapping[str, Array], has_distortion: bool,
               ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """The one lift and validity rule: pixel (u, v) -> unit ray (X, Y, Z) and valid.

    K^-1, then (if ``has_distortion``) :data:`NEWTON_ITERATIONS` Newton steps of
    :func:`undistort`, accepted where the residual is at most :data:`RESIDUAL_TOLERANCE_PX`
    pixels and the distortion's Jacobian determinant is positive, then
    :func:`normalised_to_sphere` (valid inside the image circle). Invalid rays are (0, 0, 1).
    ``intrinsics`` maps every name of :data:`INTRINSIC_NAMES` to a value of the caller's
    array library.
    """
    p = intrinsics
    xd, yd = pixel_to_distorted(u, v, p["fu"], p["fv"], p["s"], p["u0"], p["v0"])
    valid = ops.isfinite(xd) & ops.isfinite(yd)
    if has_distortion:
        k = (p["k1"], p["k2"], p["p1"], p["p2"])
        x, y, res2 = undistort(xd, yd, *k, NEWTON_ITERATIONS)
        a, b, c, d = distortion_jacobian(x, y, *k)
        tol = RESIDUAL_TOLERANCE_PX / ops.maximum(p["fu"], p["fv"])
        valid = valid & ops.isfinite(res2) & (res2 <= tol * tol) & ((a * d - b * c) > 0.0)
        x = ops.where(valid, x, 0.0)
        y = ops.where(valid, y, 0.0)
    else:
        x, y = ops.where(valid, xd, 0.0), ops.where(valid, yd, 0.0)
    rx, ry, rz, inside = normalised_to_sphere(x, y, p["xi"], ops.sqrt, ops.where)
    return rx, ry, rz, valid & inside


def lift_constants(values: Mapping[str, float]) -> dict[str, float | bool]:
    """``has_distortion``: whether :func:`lift_pixel` runs the undistortion (any of k1, k2,
    p1, p2 non-zero), the registry's ``LIFT_CONSTANTS`` for this model."""
    return {"has_distortion": any(float(values[k]) != 0.0 for k in ("k1", "k2", "p1", "p2"))}


def lift(u: Array, v: Array, p: Mapping[str, Array], c: Mapping[str, float | bool],
         ops: ArrayOps) -> tuple[Array, Array, Array, Array]:
    """:func:`lift_pixel` in the registry's ``LIFT`` form (``c`` from :func:`lift_constants`)."""
    return lift_pixel(u, v, p, bool(c["has_distortion"]), ops)


# ---------------------------------------------------------------------------------------------
# The model on a raw parameter vector (INTRINSIC_NAMES order), as every model of the registry
# ---------------------------------------------------------------------------------------------


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> pixels (..., 2) and validity (...); ``params`` in
    :data:`INTRINSIC_NAMES` order (fu, fv, s, u0, v0, xi, k1, k2, p1, p2)."""
    fu, fv, s, u0, v0, xi, k1, k2, p1, p2 = (float(v) for v in params)
    unit, norm = unit_rows(points)
    xs, ys, zs = unit[..., 0], unit[..., 1], unit[..., 2]
    valid = (norm > 0.0) & (zs > fold_cosine(xi))
    if xi == 0.0:
        valid &= zs > 0.0
    x, y = sphere_to_normalised(xs, ys, np.where(valid, zs, 1.0), np.where(valid, xi, 0.0))
    xd, yd = distort(x, y, k1, k2, p1, p2)
    if any(k != 0.0 for k in (k1, k2, p1, p2)):
        a, b, c, d = distortion_jacobian(x, y, k1, k2, p1, p2)
        valid &= (a * d - b * c) > 0.0
    u, v = distorted_to_pixel(xd, yd, fu, fv, s, u0, v0)
    return with_nan(np.stack([u, v], axis=-1), valid), valid


def unproject(params: np.ndarray, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (..., 2) -> unit rays (..., 3) and validity (...) by :func:`lift_pixel`;
    ``params`` in :data:`INTRINSIC_NAMES` order."""
    p = dict(zip(INTRINSIC_NAMES, (float(v) for v in params), strict=True))
    px = np.asarray(pixels, dtype=np.float64)
    has_distortion = any(p[k] != 0.0 for k in ("k1", "k2", "p1", "p2"))
    with np.errstate(all="ignore"):
        rx, ry, rz, valid = lift_pixel(px[..., 0], px[..., 1], p, has_distortion, NUMPY_OPS)
    return with_nan(np.stack([rx, ry, rz], axis=-1), valid), valid


# ---------------------------------------------------------------------------------------------
# The validated parameter set
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class UnifiedCamera(CameraModelBase):
    """Intrinsics of the unified sphere model, validated on construction.

    ================  ======================================================================
    ``width``         image width in pixels (integer >= 1)
    ``height``        image height in pixels (integer >= 1)
    ``fu``, ``fv``    generalised focal lengths in pixels (> 0)
    ``s``             skew in pixels (finite, default 0)
    ``u0``, ``v0``    principal point in pixels, OpenCV convention (finite)
    ``xi``            sphere-centre offset (>= 0): 0 pinhole, 1 parabolic/stereographic,
                      > 1 fisheye (the paper's ORIFL190-3: 2.916)
    ``k1``, ``k2``    radial distortion on the normalised plane (finite, default 0)
    ``p1``, ``p2``    tangential distortion on the normalised plane (finite, default 0)
    ================  ======================================================================
    """

    width: int
    height: int
    fu: float
    fv: float
    u0: float
    v0: float
    xi: float
    s: float = 0.0
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    MODEL = MODEL_NAME
    PARAMETER_NAMES = INTRINSIC_NAMES
    PROJECT = staticmethod(project)
    UNPROJECT = staticmethod(unproject)
    LIFT = staticmethod(lift)
    LIFT_CONSTANTS = staticmethod(lift_constants)
    POSITIVE = ("fu", "fv")

    def _check(self) -> None:
        if self.xi < 0.0:
            raise CameraParameterError(f"camera.xi: must be >= 0, got {self.xi}")

    # -- parameter views ------------------------------------------------------------------

    @property
    def K(self) -> np.ndarray:  # the matrix has this name everywhere (pep8-naming allows it)
        """3x3 camera matrix [[fu, s, u0], [0, fv, v0], [0, 0, 1]]."""
        return np.array([[self.fu, self.s, self.u0], [0.0, self.fv, self.v0], [0.0, 0.0, 1.0]])

    @property
    def D(self) -> np.ndarray:
        """Distortion vector [k1, k2, p1, p2]."""
        return np.array([self.k1, self.k2, self.p1, self.p2])

    @property
    def has_distortion(self) -> bool:
        """True when any of k1, k2, p1, p2 is non-zero."""
        return any(v != 0.0 for v in (self.k1, self.k2, self.p1, self.p2))

    def with_params(self, values: np.ndarray | Mapping[str, float]) -> UnifiedCamera:
        """A copy with intrinsics replaced (a vector in INTRINSIC_NAMES order or a mapping)."""
        if not isinstance(values, Mapping):
            values = dict(zip(INTRINSIC_NAMES, np.asarray(values, dtype=float), strict=True))
        current = asdict(self)
        current.update({k: float(v) for k, v in values.items()})
        return UnifiedCamera(**current)

    # -- the model ------------------------------------------------------------------------

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points (..., 3) in metres -> pixels (..., 2) and a validity mask (...).

        Invalid points (see the module docstring) get NaN pixels (module :func:`project`).
        """
        return project(self.params(), points)

    def unproject(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) -> unit rays (..., 3) in the camera frame and a validity mask (...).

        The rule of :func:`lift_pixel`, shared with the Mitsuba sensor. Invalid pixels get
        NaN rays (module :func:`unproject`).
        """
        return unproject(self.params(), pixels)

    # -- field of view --------------------------------------------------------------------

    @property
    def max_theta(self) -> float:
        """Largest angle (radians) from the optical axis that projects validly.

        arccos(-1/xi) for xi > 1 (the fold), arccos(-xi) for 0 < xi <= 1, pi/2 for a pinhole.
        The distortion is not taken into account: where it folds (a strongly negative k1),
        :meth:`project` rejects rays below this angle.
        """
        return math.acos(fold_cosine(self.xi)) if self.xi > 0 else math.pi / 2

    @property
    def image_circle_normalised_radius(self) -> float:
        """Radius 1/sqrt(xi^2 - 1) of the valid disc on the normalised plane (inf if xi <= 1)."""
        return 1.0 / math.sqrt(self.xi**2 - 1.0) if self.xi > 1.0 else math.inf

    def radius(self, theta: np.ndarray) -> np.ndarray:
        """Undistorted normalised radius r(theta) = sin(theta) / (cos(theta) + xi) (eq. 9 / f)."""
        theta = np.asarray(theta, dtype=np.float64)
        return np.sin(theta) / (np.cos(theta) + self.xi)

    def field_of_view(self, step: int = 4) -> float:
        """Full field of view (radians) seen by the image: 2 x the largest valid ray angle."""
        rays, valid = self.unproject(self.pixel_grid(step).reshape(-1, 2))
        if not valid.any():
            return 0.0
        return 2.0 * float(np.arccos(np.clip(rays[valid, 2], -1.0, 1.0)).max())

    def scaled(self, width: int, height: int) -> UnifiedCamera:
        """The same lens on a resized sensor: u' = (u + 0.5) * W'/W - 0.5, fu' = fu * W'/W."""
        sx, sy = width / self.width, height / self.height
        return UnifiedCamera(
            width=width, height=height, fu=self.fu * sx, fv=self.fv * sy, s=self.s * sx,
            u0=(self.u0 + 0.5) * sx - 0.5, v0=(self.v0 + 0.5) * sy - 0.5, xi=self.xi,
            k1=self.k1, k2=self.k2, p1=self.p1, p2=self.p2,
        )

    # -- (de)serialisation and conversions --------------------------------------------------

    def to_opencv(self) -> dict[str, Any]:
        """OpenCV omnidir form: K (3x3), D (1x4: k1, k2, p1, p2), xi."""
        return {"K": self.K.tolist(), "D": [self.D.tolist()], "xi": self.xi}

    @classmethod
    def from_opencv(cls, K: np.ndarray, D: np.ndarray, xi: float, width: int, height: int,
                    ) -> UnifiedCamera:
        K = np.asarray(K, dtype=float).reshape(3, 3)
        d = np.asarray(D, dtype=float).ravel()
        if d.size != 4:
            raise CameraParameterError(f"camera.D: expected 4 values (k1 k2 p1 p2), got {d.size}")
        if abs(K[1, 0]) > 0 or abs(K[2, 0]) > 0 or abs(K[2, 1]) > 0 or K[2, 2] != 1.0:
            raise CameraParameterError("camera.K: must be upper triangular with K[2,2] = 1")
        return cls(width=width, height=height, fu=K[0, 0], fv=K[1, 1], s=K[0, 1], u0=K[0, 2],
                   v0=K[1, 2], xi=float(np.asarray(xi).ravel()[0]), k1=d[0], k2=d[1], p1=d[2],
                   p2=d[3])

    def to_kalibr(self) -> dict[str, Any]:
        """Kalibr ``omni`` + ``radtan``: intrinsics [xi, fu, fv, pu, pv], [k1, k2, r1, r2]."""
        if self.s != 0.0:
            raise CameraParameterError(
                f"camera.s: Kalibr's omni model has no skew; s must be 0, got {self.s}"
            )
        return {
            "camera_model": "omni",
            "intrinsics": [self.xi, self.fu, self.fv, self.u0, self.v0],
            "distortion_model": "radtan",
            "distortion_coeffs": self.D.tolist(),
            "resolution": [self.width, self.height],
        }

    @classmethod
    def from_kalibr(cls, data: Mapping[str, Any]) -> UnifiedCamera:
        if data.get("camera_model") != "omni":
            raise CameraParameterError(
                f"camera_model: expected 'omni', got {data.get('camera_model')!r}"
            )
        model = data.get("distortion_model", "radtan")
        if model not in ("radtan", "none"):
            raise CameraParameterError(
                f"distortion_model: expected 'radtan' or 'none', got {model!r}"
            )
        xi, fu, fv, pu, pv = (float(v) for v in data["intrinsics"])
        coeffs = [float(c) for c in data.get("distortion_coeffs", [0, 0, 0, 0])]
        if len(coeffs) != 4:
            raise CameraParameterError(
                f"distortion_coeffs: expected 4 values (k1 k2 r1 r2), got {len(coeffs)}"
            )
        width, height = (int(v) for v in data["resolution"])
        return cls(width=width, height=height, fu=fu, fv=fv, u0=pu, v0=pv, xi=xi,
                   k1=coeffs[0], k2=coeffs[1], p1=coeffs[2], p2=coeffs[3])

    def to_ucm(self) -> dict[str, Any]:
        """basalt / Usenko et al. ``ucm`` (alpha form): [fx, fy, cx, cy, alpha].

        alpha = xi / (1 + xi),  f_ucm = f_mei / (1 + xi). Exact; needs no skew, no distortion.
        """
        if self.s != 0.0 or self.has_distortion:
            raise CameraParameterError(
                "camera: the ucm model has no skew or distortion; s, k1, k2, p1, p2 must be 0"
            )
        scale = 1.0 + self.xi
        return {
            "camera_type": "ucm",
            "intrinsics": {"fx": self.fu / scale, "fy": self.fv / scale, "cx": self.u0,
                           "cy": self.v0, "alpha": self.xi / scale},
            "resolution": [self.width, self.height],
        }

    @classmethod
    def from_ucm(cls, fx: float, fy: float, cx: float, cy: float, alpha: float, width: int,
                 height: int) -> UnifiedCamera:
        """Inverse of :meth:`to_ucm`: xi = alpha / (1 - alpha), f = f_ucm / (1 - alpha)."""
        if not 0.0 <= alpha < 1.0:
            raise CameraParameterError(f"ucm.alpha: must be in [0, 1), got {alpha}")
        return cls(width=width, height=height, fu=fx / (1.0 - alpha), fv=fy / (1.0 - alpha),
                   u0=cx, v0=cy, xi=alpha / (1.0 - alpha))


ORIFL190 = UnifiedCamera(width=640, height=480, fu=870.60, fv=868.34, u0=327.37, v0=231.87,
                         xi=2.916)
"""The paper's calibrated ORIFL190-3 camera (Courbon et al. 2007, Section IV-C)."""
