"""One template of checks for every camera model of the registry (omnidir, ucm, ds, kb4, eucm,
pinhole_radtan8).

Each case carries a camera and two values written here independently of the model modules:
the largest valid angle from the optical axis and, where the valid region ends at a finite
image circle, that circle's radius in pixels along +x. Every generic check runs on every case;
the reference checks (cv2.omnidir, cv2.fisheye and the closed-form equivalences between the
models) run on the cases of the models they apply to. To add a model, add it to the registry,
add at least two cases below and, where one exists, a reference check.
"""

import dataclasses
import math
import re
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from scipy.optimize import brentq

from omnisynth.render.cameras import (
    MODELS,
    CameraModelBase,
    CameraParameterError,
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    PinholeRadtan8Camera,
    UcmCamera,
    UnifiedCamera,
)
from omnisynth.render.cameras.base import ArrayOps

# ---------------------------------------------------------------------------------------------
# Expected valid regions, written from the papers rather than from the model modules
# ---------------------------------------------------------------------------------------------


def mei_theta_max(xi: float, k1: float = 0.0, k2: float = 0.0) -> float:
    """Mei: the fold arccos(-1/xi) for xi > 1, arccos(-xi) (r -> inf) for 0 < xi <= 1.

    With distortion only where the radial term r (1 + k1 r^2 + k2 r^4) never folds, i.e. its
    derivative 1 + 3 k1 rho + 5 k2 rho^2 (rho = r^2) has no positive root (the small
    tangential terms are not considered).
    """
    roots = np.roots([5.0 * k2, 3.0 * k1, 1.0])
    assert not any(abs(z.imag) < 1e-12 and z.real > 0 for z in roots), "distortion folds"
    return math.acos(-1.0 / xi) if xi > 1.0 else math.acos(-xi)


def ucm_w(alpha: float) -> float:
    """UCM (Usenko, Demmel, Cremers 2018): points need z > -w d."""
    return alpha / (1.0 - alpha) if alpha <= 0.5 else (1.0 - alpha) / alpha


def ds_theta_max(xi: float, alpha: float) -> float:
    """Double sphere (Usenko, Demmel, Cremers 2018, as in basalt): z > -w2 d1.

    NB: basalt's w2 lies inside the exact fold -xi (1 - w1^2) - w1 sqrt(1 - xi^2 (1 - w1^2))
    (the cosine where (xi + z) / d2 = -w1) unless xi = 0; see the edge and alpha = 0 checks.
    """
    w1 = ucm_w(alpha)
    w2 = (w1 + xi) / math.sqrt(2.0 * w1 * xi + xi * xi + 1.0)
    return math.acos(-w2)


def ds_radius(fx: float, xi: float, alpha: float, theta: float) -> float:
    """Pixel radius of the ray at theta (Usenko et al. 2018, eq. 40-45, unit ray):
    fx sin / (alpha d2 + (1 - alpha) (xi + cos)), d2 = sqrt(sin^2 + (xi + cos)^2)."""
    s, k = math.sin(theta), xi + math.cos(theta)
    return fx * s / (alpha * math.hypot(s, k) + (1.0 - alpha) * k)


def kb4_theta_d(theta: float, k: tuple[float, ...]) -> float:
    """theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)."""
    return float(np.polyval([k[3], 0, k[2], 0, k[1], 0, k[0], 0, 1, 0], theta))


def kb4_theta_max(k: tuple[float, ...]) -> float:
    """First zero in (0, pi] of d theta_d / d theta = 1 + 3 k1 t^2 + ... + 9 k4 t^8, else pi."""
    roots = np.roots([9 * k[3], 0, 7 * k[2], 0, 5 * k[1], 0, 3 * k[0], 0, 1])
    real = [z.real for z in roots if abs(z.imag) < 1e-12 and 0 < z.real <= math.pi]
    return min(real, default=math.pi)


def eucm_theta_max(alpha: float, beta: float) -> float:
    """EUCM (Khomenko et al. 2016, basalt): z > -w sqrt(beta (x^2 + y^2) + z^2), w as ucm's;
    the boundary angle found numerically (pi when every angle passes)."""
    w = ucm_w(alpha)

    def margin(theta: float) -> float:
        s, c = math.sin(theta), math.cos(theta)
        return c + w * math.sqrt(beta * s * s + c * c)

    return math.pi if margin(math.pi - 1e-12) > 0 else brentq(margin, 0.0, math.pi, xtol=1e-15)


def radtan8_theta_max(k: tuple[float, ...]) -> float:
    """Rational radial factor N(u) / D(u), u = r^2 = tan^2 theta: the image folds where
    d(r N / D)/dr = (N D + 2 u (N' D - N D')) / D^2 first reaches 0, or where D does; as
    polynomial roots in u (np.polynomial), else pi / 2."""
    k1, k2, _, _, k3, k4, k5, k6 = k
    n = np.polynomial.Polynomial([1.0, k1, k2, k3])
    d = np.polynomial.Polynomial([1.0, k4, k5, k6])
    u = np.polynomial.Polynomial([0.0, 1.0])
    slope = n * d + 2 * u * (n.deriv() * d - n * d.deriv())
    roots = [z.real for poly in (slope, d) for z in np.atleast_1d(poly.roots())
             if abs(z.imag) < 1e-12 and z.real > 0]
    return math.atan(math.sqrt(min(roots))) if roots else math.pi / 2


def radtan8_radius(k: tuple[float, ...], theta: float) -> float:
    """The distorted normalised radius of the ray at theta along +x (no tangential terms)."""
    k1, k2, _, _, k3, k4, k5, k6 = k
    u = math.tan(theta) ** 2
    return math.sqrt(u) * (1 + k1 * u + k2 * u**2 + k3 * u**3) / (1 + k4 * u + k5 * u**2
                                                                 + k6 * u**3)


# ---------------------------------------------------------------------------------------------
# The cases: realistic fisheye parameters at 640 x 480, at least two per model
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    id: str
    camera: CameraModelBase
    theta_max: float  # expected largest valid angle from the optical axis (radians)
    edge_px: float | None  # expected image-circle radius along +x (pixels), None if unbounded


def kb4_case(id_: str, fx: float, fy: float, k: tuple[float, ...]) -> Case:
    theta_max = kb4_theta_max(k)
    return Case(id_, KannalaBrandtCamera(640, 480, fx, fy, 319.4, 241.2, *k), theta_max,
                fx * kb4_theta_d(theta_max, k))  # the image of theta_max (pi: of the back pole)


CASES = [
    Case("omnidir-orifl190",  # the paper's ORIFL190-3; normalised circle 1 / sqrt(xi^2 - 1)
         UnifiedCamera(width=640, height=480, fu=870.60, fv=868.34, u0=327.37, v0=231.87,
                       xi=2.916),
         mei_theta_max(2.916), 870.60 / math.sqrt(2.916**2 - 1)),
    Case("omnidir-mei-distorted",
         UnifiedCamera(width=640, height=480, fu=305.2, fv=303.9, s=0.8, u0=318.6, v0=242.3,
                       xi=0.82, k1=-0.18, k2=0.035, p1=4e-4, p2=-6e-4),
         mei_theta_max(0.82, -0.18, 0.035), None),
    Case("ucm-alpha-0.35",
         UcmCamera(width=640, height=480, fx=182.5, fy=181.9, cx=320.4, cy=240.7, alpha=0.35),
         math.acos(-ucm_w(0.35)), None),
    Case("ucm-alpha-0.62",  # image circle r2 <= 1 / (2 alpha - 1)
         UcmCamera(width=640, height=480, fx=258.3, fy=257.6, cx=318.2, cy=241.1, alpha=0.62),
         math.acos(-ucm_w(0.62)), 258.3 / math.sqrt(2 * 0.62 - 1)),
    # ds: basalt's bound w2 ends the valid rays before the image circle r2 <= 1 / (2 alpha - 1)
    # (0.065 px before it here, 0.45 px in the next case): the edge is the image of theta_max
    Case("ds-xi-neg",  # TUM-VI-like
         DoubleSphereCamera(width=640, height=480, fx=190.2, fy=189.7, cx=321.7, cy=239.2,
                            xi=-0.165, alpha=0.595),
         ds_theta_max(-0.165, 0.595),
         ds_radius(190.2, -0.165, 0.595, ds_theta_max(-0.165, 0.595))),
    Case("ds-xi-pos",
         DoubleSphereCamera(width=640, height=480, fx=150.3, fy=150.1, cx=319.6, cy=240.4,
                            xi=0.3, alpha=0.65),
         ds_theta_max(0.3, 0.65), ds_radius(150.3, 0.3, 0.65, ds_theta_max(0.3, 0.65))),
    kb4_case("kb4-monotonic", 190.4, 190.1, (0.0083, 0.0012, -0.0004, 0.00003)),  # up to pi
    kb4_case("kb4-wide", 200.2, 199.8, (0.0082, -0.0011, 0.00023, -0.000031)),  # 174 deg
    kb4_case("kb4-turnover", 250.6, 250.1, (-0.013, -0.006, 0.004, -0.0012)),  # 108 deg
    # eucm: basalt's own test cameras (extended_camera.hpp getTestProjections: EuRoC, TUM VI
    # 512), image circle r2 = 1 / (beta (2 alpha - 1)); and one with alpha < 0.5 (unbounded)
    Case("eucm-euroc",
         EucmCamera(752, 480, 460.76484651566468, 459.4051018049483, 365.8937161309615,
                    249.33499869752445, 0.5903365915227143, 1.127468196965374),
         eucm_theta_max(0.5903365915227143, 1.127468196965374),
         460.76484651566468 / math.sqrt(1.127468196965374 * (2 * 0.5903365915227143 - 1))),
    Case("eucm-tumvi",
         EucmCamera(512, 512, 191.14799816648748, 191.13150946585135, 254.95857715233118,
                    256.8815466235898, 0.6291060871161842, 1.0418067403139693),
         eucm_theta_max(0.6291060871161842, 1.0418067403139693),
         191.14799816648748 / math.sqrt(1.0418067403139693 * (2 * 0.6291060871161842 - 1))),
    Case("eucm-alpha-0.45",
         EucmCamera(640, 480, 205.3, 204.8, 321.1, 238.7, 0.45, 0.82),
         eucm_theta_max(0.45, 0.82), None),
    # pinhole_radtan8: mrcal's OPENCV8 example (doc/data/figueroa-overpass-looking-S, its
    # distortion with the focal length scaled to 640 px), which never folds radially; its
    # tangential terms (4e-5) would fold the image beyond 89.9 degrees, where they outgrow the
    # radial factor (-> k3 / k6), and max_theta is radial only (as the unified model's), so
    # they are 0 here. EuRoC's cam0 (pinhole-radtan, k2 r^5 outgrows the tangential terms),
    # and k1 < 0 alone, which folds at 44.3 degrees (the image circle is the fold's image)
    Case("radtan8-mrcal-wide",
         PinholeRadtan8Camera(640, 480, 220.6, 220.9, 319.6, 239.8, 0.4791613797, 0.0266824914,
                              0.0, 0.0, 8.959722542e-05, 0.7666912469, 0.09633561231,
                              0.001407513313),
         radtan8_theta_max((0.4791613797, 0.0266824914, 0.0, 0.0, 8.959722542e-05, 0.7666912469,
                            0.09633561231, 0.001407513313)),
         None),
    Case("radtan8-euroc",
         PinholeRadtan8Camera(752, 480, 458.654, 457.296, 367.215, 248.375, -0.28340811,
                              0.07395907, 0.00019359, 1.76187114e-05),
         radtan8_theta_max((-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0, 0, 0, 0)),
         None),
    Case("radtan8-fold",
         PinholeRadtan8Camera(640, 480, 520.4, 519.6, 319.4, 241.2, k1=-0.35),
         radtan8_theta_max((-0.35, 0, 0, 0, 0, 0, 0, 0)),
         520.4 * radtan8_radius((-0.35, 0, 0, 0, 0, 0, 0, 0),
                                radtan8_theta_max((-0.35, 0, 0, 0, 0, 0, 0, 0)))),
]


def cases(keep=lambda case: True) -> list:
    """The cases for which ``keep(case)`` holds, as pytest params named by their ids."""
    return [pytest.param(c, id=c.id) for c in CASES if keep(c)]


def of_model(name: str):
    return lambda case: case.camera.MODEL == name


# ---------------------------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------------------------


def ray(theta: float, phi: float = 0.0) -> np.ndarray:
    """Unit ray at angle theta from +z, azimuth phi from +x."""
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                     math.cos(theta)])


def sample_points(n: int, theta_max: float, seed: int) -> np.ndarray:
    """n points (n, 3): angles uniform in [0, theta_max], any azimuth, distances 0.05..50 m."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.0, theta_max, n)
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    dist = np.exp(rng.uniform(math.log(0.05), math.log(50.0), n))
    return dist[:, None] * np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


def unit(points: np.ndarray) -> np.ndarray:
    return points / np.linalg.norm(points, axis=-1, keepdims=True)


def principal_point(cam: CameraModelBase) -> np.ndarray:
    """The image of the optical axis."""
    return cam.project(np.array([[0.0, 0.0, 1.0]]))[0][0]


# ---------------------------------------------------------------------------------------------
# 0. Every model has its cases; max_theta matches the independent value
# ---------------------------------------------------------------------------------------------


def test_registry_lists_exactly_the_six_models():
    assert MODELS == {"omnidir": UnifiedCamera, "ucm": UcmCamera, "ds": DoubleSphereCamera,
                      "kb4": KannalaBrandtCamera, "eucm": EucmCamera,
                      "pinhole_radtan8": PinholeRadtan8Camera}
    for name, cls in MODELS.items():
        assert cls.MODEL == name
        assert sum(c.camera.MODEL == name for c in CASES) >= 2, f"{name}: add test cases"


@pytest.mark.parametrize("case", cases())
def test_every_model_has_project_and_unproject_on_raw_parameters(case):
    """Each model's module-level project(params, points) / unproject(params, pixels) (what
    fits and conversions call) are the methods' (the same arrays, bit for bit)."""
    cam = case.camera
    cls = type(cam)
    assert callable(cls.PROJECT) and callable(cls.UNPROJECT)
    points = sample_points(500, min(case.theta_max, math.pi) - 1e-3, seed=9)
    for method, raw, arg in ((cam.project, cls.PROJECT, points),
                             (cam.unproject, cls.UNPROJECT, cam.pixel_grid(16).reshape(-1, 2))):
        (a, ok_a), (b, ok_b) = method(arg), raw(cam.params(), arg)
        np.testing.assert_array_equal(ok_a, ok_b)
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("case", cases())
def test_max_theta_matches_the_independent_value(case):
    # 1e-9 rad: the closed forms are exact; kb4's model bisects to ~1e-16, np.roots ~1e-14
    assert case.camera.max_theta == pytest.approx(case.theta_max, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# 1. Round trips over the valid region
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", cases())
def test_project_then_unproject_returns_the_ray(case):
    cam = case.camera
    points = sample_points(4000, min(case.theta_max, math.pi) - 1e-3, seed=1)
    uv, valid = cam.project(points)
    assert valid.all()
    assert np.isfinite(uv).all()
    # The lift is required where an image can be: within one image size of the image (the
    # distorted Mei camera: up to ~118 deg). Far beyond (from 126 deg, > 4500 px out, up to
    # 1e15 px near arccos(-xi)) its 10 Newton steps from the distorted point stop converging,
    # which its docstring allows (invalid). The closed-form lifts pass everywhere.
    near = cam.in_image(uv, margin=-max(cam.width, cam.height))
    assert near.mean() > 0.5
    rays, ok = cam.unproject(uv[near])
    assert ok.all()
    # 1e-9: closed forms and converged Newton steps give ~1e-13 here; rounding is amplified
    # only near a fold, where dr/dtheta -> 0 (1e-3 rad away: ~1e3 x 1e-16)
    assert np.abs(rays - unit(points[near])).max() < 1e-9


@pytest.mark.parametrize("case", cases())
def test_every_valid_pixel_projects_back_to_itself(case):
    cam = case.camera
    grid = cam.pixel_grid(4).reshape(-1, 2)
    rays, valid = cam.unproject(grid)
    assert valid.mean() > 0.5  # every case sees most of its image
    assert np.isnan(rays[~valid]).all()
    assert np.abs(np.linalg.norm(rays[valid], axis=1) - 1.0).max() < 1e-12
    back, ok = cam.project(rays[valid])
    bad = grid[valid][~ok]
    assert ok.all(), (f"{len(bad)} pixels unproject validly but their rays do not project, e.g. "
                      f"{bad[:3].tolist()} at {np.linalg.norm(bad[0] - principal_point(cam)):.3f}"
                      " px from the principal point" if len(bad) else "")
    # 1e-6 px: float64 round trips reach ~1e-12 px; the Mei lift's own acceptance is 1e-3 px
    # but its Newton steps converge far below that inside the image
    assert np.abs(back - grid[valid]).max() < 1e-6


SCALAR_OPS = ArrayOps(sqrt=math.sqrt, where=lambda c, a, b: a if c else b,
                      isfinite=math.isfinite, maximum=max, atan2=math.atan2, sin=math.sin,
                      cos=math.cos, abs=abs)
"""The math module's functions on Python floats: a library the lifts were not written for."""


class _NoNumpy:
    """Stands for ``np`` in the model modules while their lift runs: any use fails."""

    def __getattr__(self, name):
        raise AssertionError(f"the lift called numpy.{name}: the sensor's Dr.Jit cannot")


@pytest.mark.parametrize("case", cases())
def test_the_lift_is_array_generic(case, monkeypatch):
    """Each model's ``LIFT``, which the Mitsuba sensor runs on Dr.Jit arrays and ``unproject``
    on numpy's, uses only the ArrayOps it is given and arithmetic (numpy itself is taken away
    from the model modules while it runs): on Python floats with the math module's functions
    it gives unproject's masks and rays, inside the image and beyond its edges (where the
    image circles and folds are)."""
    import sys

    cam = case.camera
    cls = type(cam)
    grid = cam.pixel_grid(9).reshape(-1, 2)
    grid = np.concatenate([grid, 3.0 * grid - grid.max(axis=0)])  # and over 3 x 3 images
    rays, valid = cam.unproject(grid)
    assert 0 < valid.sum() < len(grid) or case.edge_px is None
    params = {n: getattr(cam, n) for n in cls.PARAMETER_NAMES}
    constants = cls.LIFT_CONSTANTS(params)  # float64 numbers computed once, numpy allowed
    for module in {sys.modules[cls.__module__], sys.modules[UnifiedCamera.__module__]}:
        monkeypatch.setattr(module, "np", _NoNumpy())
    for (u, v), ray_np, ok in zip(grid, rays, valid, strict=True):
        x, y, z, good = cls.LIFT(float(u), float(v), params, constants, SCALAR_OPS)
        assert bool(good) == ok, (u, v)
        # 1e-12: the same float64 arithmetic; numpy's sqrt, sin and cos may differ from libm's
        # by an ulp, which the Newton steps do not amplify inside the valid region
        expected = ray_np if ok else np.array([0.0, 0.0, 1.0])  # invalid rays are (0, 0, 1)
        assert np.abs(np.array([x, y, z]) - expected).max() < 1e-12, (u, v)


# ---------------------------------------------------------------------------------------------
# 2. Masks at the boundary of the valid region
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", cases())
def test_rays_inside_the_valid_region_project_and_beyond_do_not(case):
    cam, t = case.camera, case.theta_max
    azimuths = np.linspace(0.0, 2.0 * math.pi, 7)[:-1]
    uv, valid = cam.project(np.stack([ray(t - 1e-4, phi) for phi in azimuths]))
    assert valid.all() and np.isfinite(uv).all()
    if t < math.pi - 1e-3:
        uv, valid = cam.project(np.stack([ray(t + 1e-4, phi) for phi in azimuths]))
        assert not valid.any() and np.isnan(uv).all()
        uv, valid = cam.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -3.0]]))  # straight back
        assert not valid.any() and np.isnan(uv).all()


@pytest.mark.parametrize("case", cases(lambda c: c.edge_px is not None))
def test_the_image_circle_edge_bounds_valid_pixels(case):
    cam = case.camera
    pp = principal_point(cam)
    edge = pp + np.array([case.edge_px, 0.0])
    # The valid rays end at the edge: the ray just inside theta_max along +x images onto it.
    # 1e-6 px: at a fold dr/dtheta = 0, so stepping 1e-9 rad inwards moves the pixel ~1e-18 px;
    # kb4 without a fold (theta_max = pi) moves by fx theta_d'(pi) 1e-9 < 1e-6 px.
    boundary, ok = cam.project(ray(case.theta_max - 1e-9)[None])
    assert ok[0]
    assert np.abs(boundary[0] - edge).max() < 1e-6, (
        f"the boundary ray images {np.linalg.norm(boundary[0] - pp):.4f} px from the principal "
        f"point, the image circle's edge is {case.edge_px:.4f} px")
    pixels = pp + np.array([[0.999 * case.edge_px, 0.0], [1.001 * case.edge_px, 0.0]])
    rays, valid = cam.unproject(pixels)
    assert valid.tolist() == [True, False]
    assert np.isnan(rays[1]).all()


@pytest.mark.parametrize("case", cases())
def test_zero_length_points_and_nan_pixels_are_invalid(case):
    uv, valid = case.camera.project(np.zeros((2, 3)))
    assert not valid.any() and np.isnan(uv).all()
    rays, valid = case.camera.unproject(np.array([[np.nan, 100.0], [100.0, np.nan]]))
    assert not valid.any() and np.isnan(rays).all()


# ---------------------------------------------------------------------------------------------
# 3. Independent references
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("case", cases(of_model("omnidir")))
def test_omnidir_matches_cv2_omnidir(case):
    cam = case.camera
    K, D = cam.K, cam.D.reshape(1, 4)
    points = sample_points(3000, math.radians(80), seed=2)
    uv, valid = cam.project(points)
    assert valid.all()
    ref, _ = cv2.omnidir.projectPoints(points.reshape(-1, 1, 3), np.zeros((1, 3)),
                                       np.zeros((1, 3)), K, cam.xi, D)
    # 1e-6 px: the same float64 formula; differences are rounding (~1e-12 px)
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-6
    # cv2 returns X/Z, Y/Z of the lifted ray, so only rays in front of the camera compare
    points = sample_points(3000, math.radians(75), seed=3)
    uv, _ = cam.project(points)
    rays, ok = cam.unproject(uv)
    assert ok.all()
    ref = cv2.omnidir.undistortPoints(uv.reshape(-1, 1, 2), K, D, np.array([[cam.xi]]),
                                      np.eye(3)).reshape(-1, 2)
    # 1e-9 (x/z up to tan 75 = 3.7): cv2 undistorts by 20 fixed-point steps; ~1e-13 here
    assert np.abs(rays[:, :2] / rays[:, 2:] - ref).max() < 1e-9


@pytest.mark.parametrize("case", cases(of_model("kb4")))
def test_kb4_matches_cv2_fisheye(case):
    cam = case.camera
    K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
    D = np.array([cam.k1, cam.k2, cam.k3, cam.k4])
    points = sample_points(3000, math.radians(85), seed=4)  # cv2.fisheye: z > 0 only
    uv, valid = cam.project(points)
    assert valid.all()
    ref, _ = cv2.fisheye.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-6  # same formula: rounding only
    rays, ok = cam.unproject(uv)
    assert ok.all()
    ref = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), K, D).reshape(-1, 2)
    # 1e-9 (x/z up to tan 85 = 11): both solve theta_d(theta) = r_d by Newton; ~1e-13 here
    assert np.abs(rays[:, :2] / rays[:, 2:] - ref).max() < 1e-9


def assert_same_camera(a: CameraModelBase, b: CameraModelBase, theta_max: float):
    """Same pixels and masks for rays up to theta_max, same rays and masks for pixels."""
    points = sample_points(3000, theta_max, seed=5)
    (uv_a, ok_a), (uv_b, ok_b) = a.project(points), b.project(points)
    assert ok_a.all() and ok_b.all()
    # relative 1e-12: the same ratio written differently; pixels grow to ~1e6 px near r -> inf
    np.testing.assert_allclose(uv_a, uv_b, rtol=1e-12, atol=1e-9)
    grid = a.pixel_grid(8).reshape(-1, 2)
    grid = 3.0 * grid - grid.max(axis=0)  # pixels over 3 x 3 images centred on the image
    (ray_a, ok_a), (ray_b, ok_b) = a.unproject(grid), b.unproject(grid)
    np.testing.assert_array_equal(ok_a, ok_b)
    assert np.abs(ray_a[ok_a] - ray_b[ok_a]).max() < 1e-12


def assert_same_masks(a: CameraModelBase, b: CameraModelBase):
    """Same validity over the whole sphere."""
    points = sample_points(20000, math.pi, seed=6)
    ok_a, ok_b = a.project(points)[1], b.project(points)[1]
    theta = np.degrees(np.arccos(unit(points)[:, 2]))
    differ = theta[ok_a != ok_b]
    assert differ.size == 0, (f"{differ.size} rays valid in only one model, angles "
                              f"{differ.min():.3f}..{differ.max():.3f} deg")


@pytest.mark.parametrize("case", cases(of_model("ucm")))
def test_ucm_is_unified_with_xi_alpha_over_one_minus_alpha(case):
    cam = case.camera
    a = cam.alpha
    mei = UnifiedCamera(width=cam.width, height=cam.height, fu=cam.fx / (1 - a),
                        fv=cam.fy / (1 - a), u0=cam.cx, v0=cam.cy, xi=a / (1 - a))
    assert_same_camera(cam, mei, min(cam.max_theta, mei.max_theta) - 1e-3)
    assert_same_masks(cam, mei)


@pytest.mark.parametrize("case", cases(of_model("ds")))
def test_ds_with_xi_zero_is_ucm(case):
    cam = case.camera
    ds = dataclasses.replace(cam, xi=0.0)
    ucm = UcmCamera(width=cam.width, height=cam.height, fx=cam.fx, fy=cam.fy, cx=cam.cx,
                    cy=cam.cy, alpha=cam.alpha)
    assert_same_camera(ds, ucm, min(ds.max_theta, ucm.max_theta) - 1e-3)
    assert_same_masks(ds, ucm)


@pytest.mark.parametrize("case", cases(lambda c: c.camera.MODEL == "ds" and c.camera.xi >= 0))
def test_ds_with_alpha_zero_is_unified(case):
    cam = case.camera  # the unified model needs xi >= 0
    ds = dataclasses.replace(cam, alpha=0.0)
    mei = UnifiedCamera(width=cam.width, height=cam.height, fu=cam.fx, fv=cam.fy, u0=cam.cx,
                        v0=cam.cy, xi=cam.xi)
    assert_same_camera(ds, mei, min(ds.max_theta, mei.max_theta) - 1e-3)
    # the same formula; basalt's valid region (z > -xi / sqrt(1 + xi^2)) is inside Mei's
    # (z > -xi), so only that inclusion holds for the masks
    assert ds.max_theta <= mei.max_theta + 1e-12


@pytest.mark.parametrize("case", cases(of_model("eucm")))
def test_eucm_with_beta_one_is_ucm(case):
    cam = dataclasses.replace(case.camera, beta=1.0)
    ucm = UcmCamera(width=cam.width, height=cam.height, fx=cam.fx, fy=cam.fy, cx=cam.cx,
                    cy=cam.cy, alpha=cam.alpha)
    assert_same_camera(cam, ucm, min(cam.max_theta, ucm.max_theta) - 1e-3)
    assert_same_masks(cam, ucm)


@pytest.mark.parametrize("case", cases(of_model("eucm")))
def test_eucm_is_ucm_of_the_point_scaled_by_sqrt_beta(case):
    """Khomenko et al.: d = sqrt(beta (x^2 + y^2) + z^2) is |(sqrt(beta) x, sqrt(beta) y, z)|,
    so eucm(f) of X is ucm(f / sqrt(beta)) of that point, pixels and masks alike."""
    cam = case.camera
    sb = math.sqrt(cam.beta)
    ucm = UcmCamera(width=cam.width, height=cam.height, fx=cam.fx / sb, fy=cam.fy / sb,
                    cx=cam.cx, cy=cam.cy, alpha=cam.alpha)
    points = sample_points(20000, math.pi, seed=7)
    scaled = points * np.array([sb, sb, 1.0])
    (uv, ok), (uv_ref, ok_ref) = cam.project(points), ucm.project(scaled)
    np.testing.assert_array_equal(ok, ok_ref)
    np.testing.assert_allclose(uv[ok], uv_ref[ok], rtol=1e-12, atol=1e-9)


def radtan8_cv(cam: PinholeRadtan8Camera) -> tuple[np.ndarray, np.ndarray]:
    K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
    return K, cam.params()[4:].copy()  # OpenCV's order k1 k2 p1 p2 k3 k4 k5 k6


@pytest.mark.parametrize("case", cases(of_model("pinhole_radtan8")))
def test_pinhole_radtan8_matches_cv2_project_points(case):
    cam = case.camera
    K, D = radtan8_cv(cam)
    points = sample_points(3000, min(cam.max_theta - 1e-3, math.radians(75)), seed=8)
    uv, valid = cam.project(points)
    assert valid.all()
    ref, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(uv - ref.reshape(-1, 2)).max() < 1e-6  # the same formula: rounding only
    rays, ok = cam.unproject(uv)
    assert ok.all()
    # cv2.undistortPoints iterates a fixed point that stalls near a fold (1e-3 here at 44 deg),
    # so the lift is checked through OpenCV's own projection instead: our rays are the ones
    # OpenCV images at the pixels (1e-9 px; ~1e-12 here)
    back, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    assert np.abs(back.reshape(-1, 2) - uv).max() < 1e-9


@pytest.mark.parametrize("case", cases(lambda c: c.camera.MODEL == "pinhole_radtan8"
                                       and c.theta_max == math.pi / 2))
def test_pinhole_radtan8_without_k3_to_k6_is_unified_with_xi_zero(case):
    cam = dataclasses.replace(case.camera, k3=0.0, k4=0.0, k5=0.0, k6=0.0)
    mei = UnifiedCamera(width=cam.width, height=cam.height, fu=cam.fx, fv=cam.fy, u0=cam.cx,
                        v0=cam.cy, xi=0.0, k1=cam.k1, k2=cam.k2, p1=cam.p1, p2=cam.p2)
    assert_same_camera(cam, mei, math.radians(80))
    assert_same_masks(cam, mei)


# ---------------------------------------------------------------------------------------------
# 4. Parameter order and validation
# ---------------------------------------------------------------------------------------------

PARAMETER_ORDER = {  # as the registry documents it (render/cameras/__init__.py)
    "omnidir": ("fu", "fv", "s", "u0", "v0", "xi", "k1", "k2", "p1", "p2"),
    "ucm": ("fx", "fy", "cx", "cy", "alpha"),
    "ds": ("fx", "fy", "cx", "cy", "xi", "alpha"),
    "kb4": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
    "eucm": ("fx", "fy", "cx", "cy", "alpha", "beta"),
    "pinhole_radtan8": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
}


@pytest.mark.parametrize("case", cases())
def test_parameters_round_trip_in_the_documented_order(case):
    cam = case.camera
    assert cam.PARAMETER_NAMES == PARAMETER_ORDER[cam.MODEL]
    values = cam.params()
    assert len(cam.PARAMETER_NAMES) == len(values)
    assert values.tolist() == [getattr(cam, name) for name in PARAMETER_ORDER[cam.MODEL]]
    assert {f.name for f in dataclasses.fields(cam)} == {"width", "height", *cam.PARAMETER_NAMES}
    assert type(cam).from_params(values, cam.width, cam.height) == cam


@pytest.mark.parametrize("case", cases())
def test_a_negative_focal_length_is_refused_by_name(case):
    cam = case.camera
    focal = [n for n in cam.PARAMETER_NAMES if n in ("fu", "fv", "fx", "fy")]
    assert len(focal) == 2
    for name in focal:
        with pytest.raises(CameraParameterError, match=rf"camera\.{name}\b"):
            dataclasses.replace(cam, **{name: -getattr(cam, name)})


@pytest.mark.parametrize("value, shown", [(10**400, "1.00e+400"), (-(10**30), "-1.00e+30"),
                                          (123_456_789_012_345, "1.23e+14"), (0, "0"),
                                          (True, "True"), (640.5, "640.5")])
def test_an_image_size_out_of_range_is_named_whatever_its_size(value, shown):
    """A TOML integer has no size limit: 10**400 cannot become a float, and the message must
    still be one line naming the field (found by tests/render/test_spec.py's hypothesis)."""
    from omnisynth.render.cameras.base import image_size

    with pytest.raises(CameraParameterError, match=rf"^camera\.width: .* got {re.escape(shown)}$"):
        image_size("camera.width", value)
