"""A camera's lens effects: vignetting, a thin-lens aperture (defocus), a field-dependent PSF.

The functions here are array-generic (numpy in float64 through
:data:`omnisynth.render.cameras.base.NUMPY_OPS`, Dr.Jit in float32 through the sensor's ops),
like the camera models' ``LIFT``: the sensor plugin (render/sensor.py) and the truth (the
``vignetting`` layer, the predicted blur) evaluate the very same formulas. Angles are radians,
lengths metres, blur in pixels. Directions are unit rays in the OpenCV camera frame (x right,
y down, z forward); the field angle of a ray d is theta = atan2(sqrt(d_x^2 + d_y^2), d_z).

**Vignetting** (relative illumination, 1 on the optical axis), the sensor's importance: each
film sample's radiance is weighted by V(theta) of its chief ray,

* ``"cos4"``: V = cos^4 theta for theta < 90 degrees, 0 beyond (the natural fall-off of a
  rectilinear lens; a fisheye's own is far milder: give its polynomial);
* a polynomial (the lens's own): V = max(0, 1 + a1 theta^2 + a2 theta^4 + ... + an theta^2n).

**Defocus** (a thin lens of aperture radius R, focused at distance F): the entrance pupil is a
disc of radius R centred on the projection centre and perpendicular to each film sample's chief
ray d (a fisheye's pupil turns with the field: it is seen face-on along every chief ray, so the
blur is the same disc at every field angle, which the cos-foreshortened disc of a fixed plane
could not give beyond 90 degrees). The surface in focus is the sphere of radius F about the
projection centre (the points at distance F along their chief rays; the plane z = F would not
exist at theta >= 90 degrees). A pupil point o = R sqrt(r) (cos phi t1 + sin phi t2) (concentric
map of the aperture sample; t1, t2 a basis of the plane perpendicular to d) shoots the ray
o + s (F d - o) / |F d - o|. A point at depth D along d (the distance along the chief ray) is
then spread over a disc of lateral radius R |1 - D / F|, seen from the centre under the angle

    beta = R |1/F - 1/D|   (radians; small-angle)

so its circle of confusion has radius c = beta f_local pixels, f_local the projection's local
scale (pixels per radian) at the point's pixel (:func:`local_scale`). R = 0 is the pinhole.

**Point-spread blur** (optional, any lens): the film position of a sample is jittered by a
Gaussian of standard deviation sigma(theta) = max(0, s0 + s1 theta^2 + s2 theta^4 + ...) pixels
(theta of the sample's unjittered chief ray; at most :data:`MAX_PSF_SIGMA_PX`), before the
lift: the rendered pixel is then the box pixel convolved with that Gaussian (a sample jittered
out of the model's valid region has weight 0, so pixels within a few sigma of the image
circle's rim lose light to it, as behind a real lens).

The geometry layers and the corner truth ignore all three (the chief ray through the pixel
centre: render/geometry_pass.py traces with the lens off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from omnisynth.render.cameras.base import Array, ArrayOps

VIGNETTING_MODES = ("none", "cos4", "polynomial")
MAX_POLYNOMIAL_TERMS = 8
"""Most coefficients of the vignetting or PSF polynomial (theta^2 ... theta^16: lens design
programs fit relative illumination with 3 to 5)."""
MAX_PSF_SIGMA_PX = 20.0
"""Largest PSF sigma the sensor applies (pixels; larger values are clipped to it)."""


@dataclass(frozen=True)
class Lens:
    """A camera's lens effects (module docstring). Defaults: none (a pinhole, no fall-off).

    ``vignetting``: "none", "cos4" or "polynomial" with ``vignetting_coefficients``
    (a1, a2, ...: V = 1 + a1 theta^2 + a2 theta^4 + ...); ``aperture_radius`` R (m, 0: a
    pinhole) and ``focus_distance`` F (m, the radius of the sphere in focus; only with R > 0);
    ``psf_sigma`` (s0, s1, ...): sigma(theta) = s0 + s1 theta^2 + ... pixels (empty: none)."""

    vignetting: str = "none"
    vignetting_coefficients: tuple[float, ...] = ()
    aperture_radius: float = 0.0
    focus_distance: float = 0.0
    psf_sigma: tuple[float, ...] = ()

    @property
    def trivial(self) -> bool:
        """True for the default lens: the sensor renders exactly as it did before lenses."""
        return not (self.has_vignetting or self.has_aperture or self.has_psf)

    @property
    def has_vignetting(self) -> bool:
        """Whether the sensor weights samples by V(theta) (and the EXR has the layer)."""
        return self.vignetting != "none"

    @property
    def has_aperture(self) -> bool:
        """Whether rays start on a pupil disc (R > 0)."""
        return self.aperture_radius > 0.0

    @property
    def has_psf(self) -> bool:
        """Whether film positions are jittered (a non-zero sigma polynomial)."""
        return any(s != 0.0 for s in self.psf_sigma)

    def record(self) -> dict[str, Any]:
        """dataset.json's ``lens`` entry of a camera (only a non-default lens has one)."""
        out: dict[str, Any] = {"vignetting": self.vignetting}
        if self.vignetting == "polynomial":
            out["vignetting_coefficients"] = list(self.vignetting_coefficients)
        out.update({"aperture_radius": self.aperture_radius,
                    "focus_distance": self.focus_distance, "psf_sigma": list(self.psf_sigma),
                    "convention": LENS_CONVENTION})
        return out


LENS_CONVENTION = (
    "theta = angle of the chief ray to the optical axis (rad); vignetting V(theta) = cos^4 "
    "theta or 1 + sum a_k theta^(2k), the weight of each sample (EXR layer 'vignetting': V of "
    "the pixel centre's chief ray); thin lens: pupil disc of aperture_radius (m) perpendicular "
    "to the chief ray, in focus on the sphere of radius focus_distance (m); blur at depth D: "
    "circle of confusion radius aperture_radius |1/focus_distance - 1/D| f_local px; psf_sigma: "
    "Gaussian film jitter sigma(theta) = sum s_k theta^(2k) px; the geometry layers and the "
    "corner truth are the pinhole chief ray's")


def field_angle(dx: Array, dy: Array, dz: Array, ops: ArrayOps) -> Array:
    """theta = atan2(sqrt(dx^2 + dy^2), dz) (radians, in [0, pi]) of a direction."""
    return ops.atan2(ops.sqrt(dx * dx + dy * dy), dz)


def even_polynomial(theta: Array, coefficients: tuple[Any, ...]) -> Array:
    """sum_k c_k theta^(2k) for k = 0 .. n-1 (Horner in theta^2); 0 when empty."""
    t2 = theta * theta
    out = 0.0 * theta
    for c in reversed(coefficients):
        out = out * t2 + c
    return out


def vignetting(theta: Array, mode: str, coefficients: tuple[Any, ...], ops: ArrayOps) -> Array:
    """Relative illumination V(theta) (module docstring): 1 for "none", cos^4 theta (0 beyond
    90 degrees) for "cos4", max(0, 1 + a1 theta^2 + ...) for "polynomial"."""
    if mode == "none":
        return 0.0 * theta + 1.0
    if mode == "cos4":
        c = ops.cos(theta)
        c2 = c * c
        return ops.where(c > 0.0, c2 * c2, 0.0 * theta)
    if mode == "polynomial":
        return ops.maximum(1.0 + theta * theta * even_polynomial(theta, coefficients),
                           0.0 * theta)
    raise ValueError(f"lens.vignetting: must be one of {', '.join(VIGNETTING_MODES)}, got "
                     f"{mode!r}")


def psf_sigma(theta: Array, coefficients: tuple[Any, ...], ops: ArrayOps) -> Array:
    """sigma(theta) = clip(s0 + s1 theta^2 + ..., 0, MAX_PSF_SIGMA_PX), pixels."""
    s = ops.maximum(even_polynomial(theta, coefficients), 0.0 * theta)
    return ops.where(s > MAX_PSF_SIGMA_PX, 0.0 * theta + MAX_PSF_SIGMA_PX, s)


def gaussian_pair(u1: Array, u2: Array, log: Any, ops: ArrayOps) -> tuple[Array, Array]:
    """Two independent standard normal values from two uniforms in [0, 1) (Box-Muller:
    r = sqrt(-2 ln(1 - u1)), (r cos 2 pi u2, r sin 2 pi u2)); ``log`` is the array library's
    natural logarithm."""
    r = ops.sqrt(-2.0 * log(ops.maximum(1.0 - u1, 0.0 * u1 + 1e-30)))
    phi = 2.0 * math.pi * u2
    return r * ops.cos(phi), r * ops.sin(phi)


def concentric_disk(sx: Array, sy: Array, ops: ArrayOps) -> tuple[Array, Array]:
    """Shirley and Chiu's concentric map of the unit square onto the unit disc (area
    preserving, (0.5, 0.5) -> (0, 0)): a = 2 sx - 1, b = 2 sy - 1; |a| > |b|: radius a, angle
    pi/4 b/a, else radius b, angle pi/2 - pi/4 a/b."""
    a = 2.0 * sx - 1.0
    b = 2.0 * sy - 1.0
    first = ops.abs(a) > ops.abs(b)
    safe_a = ops.where(a == 0.0, 0.0 * a + 1.0, a)
    safe_b = ops.where(b == 0.0, 0.0 * b + 1.0, b)
    r = ops.where(first, a, b)
    phi = ops.where(first, (math.pi / 4) * (b / safe_a), math.pi / 2 - (math.pi / 4) * (a / safe_b))
    return r * ops.cos(phi), r * ops.sin(phi)


def orthonormal_basis(dx: Array, dy: Array, dz: Array, ops: ArrayOps
                      ) -> tuple[tuple[Array, Array, Array], tuple[Array, Array, Array]]:
    """Two unit vectors t1, t2 with (t1, t2, d) orthonormal, for a unit d (Duff et al. 2017,
    branch-free: s = sign(dz), a = -1/(s + dz), b = dx dy a; t1 = (1 + s dx^2 a, s b, -s dx),
    t2 = (b, s + dy^2 a, -dy))."""
    s = ops.where(dz >= 0.0, 0.0 * dz + 1.0, 0.0 * dz - 1.0)
    a = -1.0 / (s + dz)
    b = dx * dy * a
    return (1.0 + s * dx * dx * a, s * b, -s * dx), (b, s + dy * dy * a, -dy)


def thin_lens(dx: Array, dy: Array, dz: Array, sx: Array, sy: Array, aperture_radius: Any,
              focus_distance: Any, ops: ArrayOps
              ) -> tuple[tuple[Array, Array, Array], tuple[Array, Array, Array]]:
    """The defocused ray of chief ray d (unit, camera frame) for aperture sample (sx, sy) in
    [0, 1)^2: origin o = R (x t1 + y t2) ((x, y) = :func:`concentric_disk`, metres, camera
    frame) and unit direction normalize(F d - o); where o = 0 (the sample (0.5, 0.5)) the
    direction is d itself, bit for bit."""
    x, y = concentric_disk(sx, sy, ops)
    t1, t2 = orthonormal_basis(dx, dy, dz, ops)
    ox, oy, oz = (aperture_radius * (x * p + y * q) for p, q in zip(t1, t2, strict=True))
    px, py, pz = focus_distance * dx - ox, focus_distance * dy - oy, focus_distance * dz - oz
    n = ops.sqrt(px * px + py * py + pz * pz)
    centre = (x == 0.0) & (y == 0.0)
    safe = ops.where(centre, 0.0 * n + 1.0, n)
    return (ox, oy, oz), (ops.where(centre, dx, px / safe), ops.where(centre, dy, py / safe),
                          ops.where(centre, dz, pz / safe))


def blur_angle(aperture_radius: float, focus_distance: float, depth: Any) -> Any:
    """beta = R |1/F - 1/D| (radians): the angular radius of the circle of confusion of a point
    at depth D (m, along its chief ray) for a thin lens of radius R focused at F (0 for R = 0)."""
    if aperture_radius <= 0.0:
        return 0.0 * np.asarray(depth, dtype=float)
    return aperture_radius * np.abs(1.0 / focus_distance - 1.0 / np.asarray(depth, dtype=float))


LOCAL_SCALE_STEP_RAD = 1e-4
"""The angle :func:`local_scale` turns a ray by (radians): small enough that the projection is
linear over it (its second-order error, about step x the relative change of scale per radian, is
1e-4 of the value), large enough that float64 differences keep 10 digits."""


def local_scale(camera: Any, direction: np.ndarray) -> float:
    """f_local (pixels per radian) of ``camera`` (a registry model) around the unit ray
    ``direction`` (3,) (camera frame): the mean of |d pixel| / angle over turns of the ray by
    LOCAL_SCALE_STEP_RAD towards t1, -t1, t2 and -t2 (:func:`orthonormal_basis`), i.e. the
    radius in pixels of a small circle of that angular radius; NaN where the ray or its turns
    do not project."""
    from omnisynth.render.cameras.base import NUMPY_OPS

    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    t1, t2 = (np.array(t, dtype=float) for t in orthonormal_basis(*d, NUMPY_OPS))
    h = LOCAL_SCALE_STEP_RAD
    rays = np.array([d] + [math.cos(h) * d + math.sin(h) * t for t in (t1, -t1, t2, -t2)])
    px, ok = camera.project(rays)
    if not np.all(ok):
        return math.nan
    return float(np.mean(np.linalg.norm(px[1:] - px[0], axis=1)) / h)


def vignetting_layer(camera: Any, lens: Lens) -> np.ndarray:
    """The EXR's ``vignetting`` layer (H, W) float32: V(theta) (float64, then rounded) of the
    chief ray through each pixel centre, 0 where the model does not lift the pixel."""
    from omnisynth.render.cameras.base import NUMPY_OPS

    rays, valid = camera.unproject(camera.pixel_grid())
    with np.errstate(invalid="ignore"):
        theta = field_angle(rays[..., 0], rays[..., 1], rays[..., 2], NUMPY_OPS)
        v = vignetting(theta, lens.vignetting, lens.vignetting_coefficients, NUMPY_OPS)
    return np.where(valid, v, 0.0).astype(np.float32)


def board_blur(camera: Any, lens: Lens, points_cam: np.ndarray) -> dict[str, float] | None:
    """The predicted blur at a board whose corners are ``points_cam`` (N, 3) (camera frame,
    metres; rows with NaN or behind the model are skipped): ``distance_m`` D = the mean corner
    distance, ``f_local_px_per_rad`` at the mean corner ray, ``coc_radius_px`` = R |1/F - 1/D|
    f_local and ``psf_sigma_px`` = sigma(theta) of that ray; None for a lens without aperture
    and PSF or where no corner projects."""
    from omnisynth.render.cameras.base import NUMPY_OPS

    if not (lens.has_aperture or lens.has_psf):
        return None
    pts = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return None
    _, ok = camera.project(pts)
    pts = pts[np.asarray(ok, dtype=bool)]
    if not len(pts):
        return None
    distance = float(np.mean(np.linalg.norm(pts, axis=1)))
    mean_ray = np.mean(pts / np.linalg.norm(pts, axis=1, keepdims=True), axis=0)
    mean_ray /= np.linalg.norm(mean_ray)
    f_local = local_scale(camera, mean_ray)
    theta = float(field_angle(*mean_ray, NUMPY_OPS))
    return {"distance_m": distance, "f_local_px_per_rad": f_local,
            "coc_radius_px": float(blur_angle(lens.aperture_radius, lens.focus_distance,
                                              distance) * f_local),
            "psf_sigma_px": float(psf_sigma(np.float64(theta), lens.psf_sigma, NUMPY_OPS))
            if lens.has_psf else 0.0}


# -- the sensor plugin's properties (render/sensor.py) -------------------------------------------

PROPERTY_PREFIX = "lens_"
"""The sensor dictionary's lens entries: ``lens_vignetting`` ("cos4" or "polynomial"),
``lens_vignetting_a1`` ..., ``lens_aperture_radius``, ``lens_focus_distance``,
``lens_psf_s0`` ...; a default lens has none (the dictionary keeps its old entries)."""


def lens_properties(lens: Lens) -> dict[str, Any]:
    """The sensor dictionary's entries for ``lens`` (PROPERTY_PREFIX; none for the default)."""
    out: dict[str, Any] = {}
    if lens.has_vignetting:
        out["lens_vignetting"] = lens.vignetting
        out.update({f"lens_vignetting_a{k + 1}": float(a)
                    for k, a in enumerate(lens.vignetting_coefficients)})
    if lens.has_aperture:
        out.update({"lens_aperture_radius": float(lens.aperture_radius),
                    "lens_focus_distance": float(lens.focus_distance)})
    if lens.has_psf:
        out.update({f"lens_psf_s{k}": float(s) for k, s in enumerate(lens.psf_sigma)})
    return out


def lens_from_properties(props: Any) -> Lens:
    """The Lens of a sensor's properties (``mi.Properties`` or a mapping; inverse of
    :func:`lens_properties`); ValueError with one line naming the property otherwise."""
    def number(name: str) -> float:
        value = props.get(name)
        if isinstance(value, bool) or not isinstance(value, int | float) or \
                not math.isfinite(float(value)):
            raise ValueError(f"omnidir sensor: {name}: must be a finite number, got {value!r}")
        return float(value)

    def series(stem: str, first: int) -> tuple[float, ...]:
        out, k = [], first
        while f"{stem}{k}" in props and len(out) < MAX_POLYNOMIAL_TERMS:
            out.append(number(f"{stem}{k}"))
            k += 1
        return tuple(out)

    mode = props.get("lens_vignetting", "none") if "lens_vignetting" in props else "none"
    if mode not in VIGNETTING_MODES:
        raise ValueError(f"omnidir sensor: lens_vignetting: must be one of "
                         f"{', '.join(VIGNETTING_MODES)}, got {mode!r}")
    coefficients = series("lens_vignetting_a", 1) if mode == "polynomial" else ()
    radius = number("lens_aperture_radius") if "lens_aperture_radius" in props else 0.0
    focus = number("lens_focus_distance") if "lens_focus_distance" in props else 0.0
    if radius < 0.0 or (radius > 0.0 and focus <= 0.0):
        raise ValueError("omnidir sensor: lens_aperture_radius must be >= 0 and, when > 0, "
                         f"lens_focus_distance > 0 (m); got {radius!r}, {focus!r}")
    return Lens(vignetting=mode, vignetting_coefficients=coefficients, aperture_radius=radius,
                focus_distance=focus, psf_sigma=series("lens_psf_s", 0))
