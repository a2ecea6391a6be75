"""``omnisynth-photometric``: refine intrinsics and board poses by matching rendered boards
to the observed images (calibration by inverse rendering).

Start: a corner-based calibration (intrinsics and T_cam_target of every view). For each view
the board is rendered at every usable pixel p with the current estimate:

    I(p) = V(theta_p) (S_v(x, y) a_sigma(x, y) + b_v)         linear radiance

where (x, y) is where p's ray meets the board (the model's own lift,
:mod:`~omnisynth.validate.calibrators.photometric.plane_render`), theta_p that ray's field angle
and V the lens's vignetting in the renderer's own form (render/lens.py, the same function):
V = max(0, 1 + a1 theta^2 + ... + an theta^2n), the coefficients fitted (``vignetting_terms``
of them, all views sharing them). a_sigma is the printed albedo blurred by a Gaussian: for a
checkerboard the closed form of
:mod:`~omnisynth.validate.calibrators.photometric.checker_albedo` with a blur of sigma_v image
pixels per view, mapped onto the board through the pixel-to-board Jacobian (along the board's x
axis sigma_v |dx/d(u, v)|, along y sigma_v |dy/d(u, v)|, taken at the level's start geometry),
sigma_v fitted (as ln sigma_v); for other targets a grid of fixed ``blur_sigma`` metres
(:mod:`~omnisynth.validate.calibrators.photometric.board_albedo`) and sigma not fitted.
sigma_v stands for everything that blurs the image of the board: the pixel's box footprint
(variance 1/12 px^2), the lens's PSF and the defocus disc (radius c: variance c^2 / 4), each
view at its own depth (a thin lens's blur varies with depth, so one sigma per view rather than
one for all). S_v = sum_k g_vk phi_k(x, y) a shading field over the
board (phi: 1, x, y, x^2, x y, y^2 in board-normalised coordinates; it absorbs exposure,
irradiance and its smooth fall-off) and b_v an offset. The observation is the dataset's PNG
turned back into linear radiance through the dataset's camera response (sRGB or gamma curve
inverted, divided by the exposure), grey as the mean of R, G, B.

Unknowns: the free intrinsics (the groups of :data:`omnisynth.validate.solver.calibration.GROUPS`)
and the vignetting coefficients (global), and per view its pose (R <- exp([dw]x) R,
t <- t + dt), its 7 photometric terms and ln sigma_v (``fit_vignetting`` and ``fit_blur``
False fix them at their start). The cost
0.5 sum (I(p) - I_obs(p))^2 is minimised by Levenberg-Marquardt with analytic Jacobians
(d I / d(x, y) = V (S grad a + a grad S), chained with the hit point's derivatives;
d I / d a_k = theta^2k (S a + b); d I / d ln sigma = V S sigma d a / d sigma) and the Schur
complement over the views of :meth:`omnisynth.validate.solver.bundle.Bundle.damped_step`. Two
second-order terms are left out of the Jacobian (not of the residuals, so the minimum is the
model's): V's change with the intrinsics through theta (d V / d theta ~ 0.4 times a ray's turn
of ~1e-3 rad per pixel, against the edges' 0.76 albedo step per pixel: ~1e-3 relative) and
the blur mapping's change with the pose.

Which pixels count (recomputed at each linearisation, kept for its trial steps):
* inside the start camera's image circle eroded by ``circle_erosion_px`` (the circle's edge
  moves with xi, f and the centre, and no derivative sees that discontinuity);
* not clipped (8-bit values 1 to 254);
* whose ray meets the board at least ``edge_margin_sigmas`` blur sigmas inside the sheet's
  outer edge (the sheet's silhouette against the background is a discontinuity too, and the
  background is not modelled).

What is not modelled (its effect measured on renders is in docs/DESIGN.md): sensor noise (zero
mean, not weighted), the pixel's box footprint (a blur of 1/sqrt(12) px, symmetric), lighting
beyond a quadratic shading field and the vignetting polynomial, a blur that is not a Gaussian
(the box footprint and the defocus disc are taken as Gaussians of their variance; one sigma per
view, not per field position), and the background.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from omnisynth.core.geometry import rigid, rodrigues
from omnisynth.render.cameras import INTRINSIC_NAMES, UnifiedCamera
from omnisynth.render.cameras.base import NUMPY_OPS
from omnisynth.render.lens import MAX_POLYNOMIAL_TERMS, field_angle, vignetting
from omnisynth.validate.calibrators.photometric.board_albedo import BlurredAlbedo
from omnisynth.validate.calibrators.photometric.checker_albedo import CheckerAlbedo
from omnisynth.validate.calibrators.photometric.plane_render import board_hits
from omnisynth.validate.solver.bundle import Bundle
from omnisynth.validate.solver.calibration import free_parameters

N_PHOTOMETRIC = 7  # six shading coefficients and an offset
N_BLOCK = 6 + N_PHOTOMETRIC  # a view's unknowns with its blur fixed (one more when fitted)
N_PARAMS = len(INTRINSIC_NAMES)
BLUR_RANGE_PX = (0.05, 20.0)
"""The fitted sigma_v is kept in this range (pixels; render/lens.py's largest PSF sigma)."""
MARGIN_BLUR_PX = 1.5
"""The sheet-edge margin of a checkerboard view counts at least this blur (pixels): the fitted
sigma may grow beyond its start and the background must stay out of reach of it."""
FD_STEP_PX = 0.5
"""Step (pixels) of the central differences giving a pixel's board Jacobian d(x, y)/d(u, v)."""
MAX_LAMBDA = 1e12
MAX_TRIALS = 6
"""Damped steps tried per iteration; none lowering the cost (lambda grown 2^21-fold) ends
the fit: a minimum to the model's resolution."""
EDGE_GRADIENT_FRACTION = 1e-4
"""Pixels whose albedo gradient is below this fraction of the view's largest get no geometric
derivatives (the Gaussian's tail there is below 1e-4 of its peak: about 4.3 sigmas from the
nearest edge)."""


@dataclass
class PhotometricSettings:
    """The calibrator's knobs (units in the names); ``fixed_groups`` as our solver's."""

    fixed_groups: tuple[str, ...] = ()
    blur_sigma_px: float = 0.5  # the board's blur, in pixels at the median view's board centre
    circle_erosion_px: float = 20.0
    edge_margin_sigmas: float = 4.0
    max_iterations: int = 20
    vignetting_terms: int = 2  # coefficients a1 .. an of V = 1 + a1 theta^2 + ... (0: none)
    vignetting: tuple[float, ...] = ()  # their start (zeros where not given)
    fit_vignetting: bool = True
    fit_blur: bool = True  # sigma_v per view (checkerboards only; else blur_sigma_px fixed)
    tolerance_chi2: float = 1e-3  # the iterations stop when a Gauss-Newton step would lower
    # the chi-square (residuals over their variance) by less: the parameters are then within
    # about sqrt(tolerance) of a standard deviation of the minimum, along every direction
    pixel_step: int = 1  # every pixel_step-th pixel in x and y


@dataclass
class PhotometricView:
    """One board in one image: candidate pixels (N, 2), their observed linear radiance (N,)
    and whether each is usable (not clipped, inside the eroded circle)."""

    id: str
    pixels: np.ndarray
    observed: np.ndarray
    albedo: BlurredAlbedo | CheckerAlbedo
    margin_m: float
    board_scale: np.ndarray | None = None
    """(N, 2) metres per image pixel along the board's x and y axes at each pixel
    (|dx/d(u, v)|, |dy/d(u, v)|, at the level's start geometry): maps an image blur onto the
    board; None for a grid albedo (its blur is fixed in metres)."""
    blur_px: float = 0.5  # the image blur sigma (pixels) where it is not a fitted unknown

    @property
    def analytic(self) -> bool:
        """Whether the view's albedo takes an image blur (a checkerboard's closed form)."""
        return isinstance(self.albedo, CheckerAlbedo)


@dataclass
class PhotometricResult:
    camera: UnifiedCamera
    poses: dict[str, np.ndarray]
    photometric: dict[str, list[float]]  # view id -> [g0..g5, b]
    rms_curve: list[float]  # RMS residual (linear radiance) at the start and each iterate
    pixels_curve: list[int]
    iterations: int
    seconds: list[float] = field(default_factory=list)  # per iteration
    converged: bool = False
    vignetting: list[float] = field(default_factory=list)  # a1 .. an
    blur_px: dict[str, float] = field(default_factory=dict)  # view id -> sigma_v (pixels)
    vignetting_std: list[float] = field(default_factory=list)
    blur_std_px: dict[str, float] = field(default_factory=dict)  # where sigma_v is fitted
    std: dict[str, float] = field(default_factory=dict)
    """Standard deviations of the free intrinsics: s^2 S^-1 at the last linearisation (S the
    Schur complement of J^T J over the views, s^2 = SSR / (m - n)); pixels' errors are taken
    as independent, which the model's own errors at edges are not: a lower bound. The same
    for ``vignetting_std`` and ``blur_std_px`` (sigma_v times the std of ln sigma_v)."""


# ---------------------------------------------------------------------------------------------
# observations
# ---------------------------------------------------------------------------------------------


def srgb_decode(encoded: np.ndarray) -> np.ndarray:
    """Inverse of IEC 61966-2-1: c / 12.92 below 0.04045, else ((c + 0.055) / 1.055)^2.4."""
    return np.where(encoded <= 0.04045, encoded / 12.92,
                    np.power((np.maximum(encoded, 0.04045) + 0.055) / 1.055, 2.4))


def linear_image(values: np.ndarray, response: dict) -> tuple[np.ndarray, np.ndarray]:
    """8-bit image (H, W[, C]) -> (grey linear radiance (H, W), usable (H, W)): the dataset's
    response (``exposure``, ``curve`` srgb / gamma / linear, ``gamma``) inverted, usable where
    no channel is clipped (1 to 254)."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 2:
        v = v[:, :, None]
    usable = np.all((v >= 1) & (v <= 254), axis=2)
    c = v / 255.0
    curve = response.get("curve", "srgb")
    if curve == "srgb":
        lin = srgb_decode(c)
    elif curve == "gamma":
        lin = np.power(c, float(response.get("gamma", 2.2)))
    else:
        lin = c
    return lin.mean(axis=2) / float(response.get("exposure", 1.0)), usable


def circle_mask(camera: UnifiedCamera, erosion_px: float) -> np.ndarray:
    """(H, W): pixels the camera lifts, farther than ``erosion_px`` from any it does not (or
    from outside the image)."""
    grid = camera.pixel_grid(1)
    valid = camera.unproject(grid.reshape(-1, 2))[1].reshape(grid.shape[:2])
    padded = np.pad(valid, 1, constant_values=False)
    # here, not at the top: scipy.ndimage takes 0.2 s to import (see board_albedo)
    from scipy.ndimage import distance_transform_edt

    return distance_transform_edt(padded)[1:-1, 1:-1] > erosion_px


def metres_per_pixel(camera: UnifiedCamera, pose: np.ndarray, target: object) -> float:
    """Board metres per image pixel at the board's centre: 1 cm along the board's x and y,
    projected, averaged (used to state the blur in pixels)."""
    x0, x1, y0, y1 = target.bounds()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    pts = np.stack([centre, centre + [0.01, 0, 0], centre + [0, 0.01, 0]])
    uv, ok = camera.project(pts @ pose[:3, :3].T + pose[:3, 3])
    if not ok.all():
        return math.nan
    return 0.01 / (0.5 * (np.linalg.norm(uv[1] - uv[0]) + np.linalg.norm(uv[2] - uv[0])))


@dataclass
class Observation:
    """One board in one image, as :func:`prepare_views` takes it."""

    view_id: str
    target_id: str
    target: object
    image: np.ndarray  # grey linear radiance (H, W)
    usable: np.ndarray  # (H, W)
    pose: np.ndarray  # start T_cam_target


def board_scale(camera: UnifiedCamera, pixels: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(N, 2) metres per image pixel along the board's x and y axes at each pixel: the rows of
    the pixel-to-board Jacobian J = d(x, y)/d(u, v) (central differences of FD_STEP_PX), as
    (|J_x.|, |J_y.|): an image Gaussian of sigma pixels has the board marginals sigma |J_x.|
    along x and sigma |J_y.| along y. Pixels whose neighbours do not hit get the median."""
    h = FD_STEP_PX
    params, r, t = camera.params(), pose[:3, :3], pose[:3, 3]
    cols, ok = [], np.ones(len(pixels), dtype=bool)
    for offset in ((h, 0.0), (0.0, h)):
        plus = board_hits(params, pixels + offset, r, t, derivatives=False)
        minus = board_hits(params, pixels - np.array(offset), r, t, derivatives=False)
        cols.append((plus.xy - minus.xy) / (2 * h))  # (N, 2): d(x, y)/du, then /dv
        ok &= plus.ok & minus.ok
    jac = np.stack(cols, axis=2)  # (N, 2 board axes, 2 pixel axes)
    scale = np.linalg.norm(jac, axis=2)
    ok &= np.all(np.isfinite(scale), axis=1)
    if not ok.any():
        raise ValueError("photometric: no pixel of a view has a finite board scale")
    return np.where(ok[:, None], scale, np.median(scale[ok], axis=0))


def prepare_views(observations: list[Observation], camera: UnifiedCamera,
                  settings: PhotometricSettings) -> tuple[list[PhotometricView], float]:
    """The views to fit and the blur sigma in metres (``blur_sigma_px`` times the median board
    metres-per-pixel over the views: the grid albedo's blur, for targets other than
    checkerboards). Candidate pixels of a view: usable, in the eroded circle, hitting the board
    at the start pose within its bounds widened by 10 % (so that it can move). A checkerboard
    takes the closed-form albedo and each pixel its board scale (:func:`board_scale`), every
    other target one grid albedo blurred by that sigma. Views with under 100 pixels are left
    out."""
    scales = [metres_per_pixel(camera, o.pose, o.target) for o in observations]
    sigma = settings.blur_sigma_px * float(np.nanmedian(scales))
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError("photometric: no board projects to a finite pixel scale")
    circle = circle_mask(camera, settings.circle_erosion_px)
    albedos: dict[str, BlurredAlbedo | CheckerAlbedo] = {}
    views = []
    step = settings.pixel_step
    for obs in observations:
        if obs.target_id not in albedos:
            albedos[obs.target_id] = CheckerAlbedo.of(obs.target) or BlurredAlbedo.of(
                obs.target, sigma)
        albedo = albedos[obs.target_id]
        ys, xs = np.nonzero(obs.usable & circle)
        keep = (ys % step == 0) & (xs % step == 0)
        pixels = np.stack([xs[keep], ys[keep]], axis=1).astype(np.float64)
        hits = board_hits(camera.params(), pixels, obs.pose[:3, :3], obs.pose[:3, 3],
                          derivatives=False)
        x0, x1, y0, y1 = obs.target.bounds()
        wx, wy = 0.1 * (x1 - x0), 0.1 * (y1 - y0)
        x, y = hits.xy.T
        near = hits.ok & (x > x0 - wx) & (x < x1 + wx) & (y > y0 - wy) & (y < y1 + wy)
        if near.sum() < 100:
            continue
        pixels = pixels[near]
        observed = obs.image[pixels[:, 1].astype(int), pixels[:, 0].astype(int)]
        scale, margin = None, settings.edge_margin_sigmas * sigma
        if isinstance(albedo, CheckerAlbedo):
            scale = board_scale(camera, pixels, obs.pose)
            margin = settings.edge_margin_sigmas * max(settings.blur_sigma_px,
                                                       MARGIN_BLUR_PX) * float(
                np.percentile(scale.max(axis=1), 95))
        views.append(PhotometricView(id=obs.view_id, pixels=pixels, observed=observed,
                                     albedo=albedo, margin_m=margin, board_scale=scale,
                                     blur_px=settings.blur_sigma_px))
    return views, sigma


# ---------------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------------


def _shading_basis(view: PhotometricView, x: np.ndarray, y: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """phi (N, 6) and its derivatives d phi / dx, d phi / dy (per metre)."""
    x0, x1, y0, y1 = view.albedo.bounds
    cx, cy, hx, hy = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
    u, v = (x - cx) / hx, (y - cy) / hy
    one, zero = np.ones_like(u), np.zeros_like(u)
    phi = np.stack([one, u, v, u * u, u * v, v * v], axis=1)
    dphi_x = np.stack([zero, one, zero, 2 * u, v, zero], axis=1) / hx
    dphi_y = np.stack([zero, zero, one, zero, u, 2 * v], axis=1) / hy
    return phi, dphi_x, dphi_y


def board_samples(view: PhotometricView, params: np.ndarray, rotation: np.ndarray,
                  translation: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, mask, theta) of the view's candidate pixels: where their rays meet the board
    (metres, target frame), which count (they lift, and hit at least ``margin_m`` inside the
    sheet's outer edge; pixels that do not count get the board's centre) and the rays' field
    angles (radians)."""
    hits = board_hits(params, view.pixels, rotation, translation, derivatives=False)
    x, y = hits.xy[:, 0], hits.xy[:, 1]
    x0, x1, y0, y1 = view.albedo.bounds
    m = view.margin_m
    mask = hits.ok & (x > x0 + m) & (x < x1 - m) & (y > y0 + m) & (y < y1 - m)
    x, y = np.where(mask, x, 0.5 * (x0 + x1)), np.where(mask, y, 0.5 * (y0 + y1))
    d = hits.rays
    theta = field_angle(d[:, 0], d[:, 1], d[:, 2], NUMPY_OPS)
    return x, y, mask, theta


def lens_falloff(theta: np.ndarray, coefficients: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V (N,), dV/da (N, n)): render/lens.py's polynomial V = max(0, 1 + sum a_k theta^2k)
    (the renderer's own function) and its derivatives theta^2k (0 where V is clipped)."""
    coefficients = tuple(float(c) for c in coefficients)
    if not coefficients:
        return np.ones_like(theta), np.zeros((len(theta), 0))
    v = vignetting(theta, "polynomial", coefficients, NUMPY_OPS)
    powers = np.stack([theta ** (2 * (k + 1)) for k in range(len(coefficients))], axis=1)
    return v, np.where((v > 0.0)[:, None], powers, 0.0)


def view_albedo(view: PhotometricView, x: np.ndarray, y: np.ndarray, blur_px: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a, da/dx, da/dy, da/d ln sigma) at the view's hit points: a checkerboard's closed form
    blurred by ``blur_px`` image pixels (sigma |J_x.| and sigma |J_y.| along the board's axes:
    ``board_scale``), or the grid albedo (its own fixed blur, so da/d ln sigma = 0)."""
    if not view.analytic:
        a, ax, ay = view.albedo.evaluate(x, y)
        return a, ax, ay, np.zeros_like(a)
    sx, sy = blur_px * view.board_scale[:, 0], blur_px * view.board_scale[:, 1]
    a, ax, ay, asx, asy = view.albedo.evaluate(x, y, sx, sy)
    return a, ax, ay, asx * sx + asy * sy


def evaluate(view: PhotometricView, params: np.ndarray, rotation: np.ndarray,
             translation: np.ndarray, photo: np.ndarray, derivatives: bool = True,
             lens: np.ndarray | tuple[float, ...] = ()
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(residual I - I_obs (N,), mask (N,), d r / d(intrinsics, vignetting) (N, 10 + n),
    d r / d(pose, photo) (N, 6 + len(photo))) over the view's candidate pixels; derivatives
    None when not asked for. ``photo`` = [g0..g5, b] or [g0..g5, b, ln sigma] (the first: the
    view's own ``blur_px``); ``lens`` the vignetting coefficients a1 .. an."""
    x, y, mask, theta = board_samples(view, params, rotation, translation)
    blur = math.exp(photo[7]) if len(photo) > N_PHOTOMETRIC else view.blur_px
    a, ax, ay, a_blur = view_albedo(view, x, y, blur)
    v, dv = lens_falloff(theta, np.asarray(lens, dtype=float))
    phi, dphi_x, dphi_y = _shading_basis(view, x, y)
    g, b = photo[:6], photo[6]
    shade = phi @ g
    base = shade * a + b
    residual = v * base - view.observed
    if not derivatives:
        return residual, mask, None, None
    d_xy = v[:, None] * np.stack([shade * ax + a * (dphi_x @ g),
                                  shade * ay + a * (dphi_y @ g)], axis=1)
    # the hit point's derivatives only where the image moves with it: on flat albedo (most of
    # the board at a small blur) d I / d(x, y) is the shading's slope times the albedo, which
    # carries no geometry worth the cost: keep the pixels whose albedo gradient is not ~0
    grad = np.hypot(ax, ay)
    edge = mask & (grad > EDGE_GRADIENT_FRACTION * max(float(grad.max(initial=0.0)), 1e-300))
    j_params = np.zeros((len(a), N_PARAMS))
    j_pose = np.zeros((len(a), 6))
    if edge.any():
        sub = board_hits(params, view.pixels[edge], rotation, translation)
        j_params[edge] = np.einsum("nk,nkj->nj", d_xy[edge], sub.d_params)
        j_pose[edge] = np.einsum("nk,nkj->nj", d_xy[edge], sub.d_pose)
    j_global = np.concatenate([j_params, dv * base[:, None]], axis=1)
    columns = [j_pose, phi * (v * a)[:, None], v[:, None]]
    if len(photo) > N_PHOTOMETRIC:
        columns.append((v * shade * a_blur)[:, None])
    return residual, mask, j_global, np.concatenate(columns, axis=1)


def initial_photometry(view: PhotometricView, params: np.ndarray, pose: np.ndarray,
                       lens: np.ndarray | tuple[float, ...] = ()) -> np.ndarray:
    """The photometric terms [g0..g5, b] that best fit the start geometry, blur and vignetting
    (linear least squares)."""
    x, y, mask, theta = board_samples(view, params, pose[:3, :3], pose[:3, 3])
    a = view_albedo(view, x, y, view.blur_px)[0][mask]
    v = lens_falloff(theta, np.asarray(lens, dtype=float))[0][mask]
    phi, _, _ = _shading_basis(view, x[mask], y[mask])
    design = np.concatenate([phi * (v * a)[:, None], v[:, None]], axis=1)
    coef, *_ = np.linalg.lstsq(design, view.observed[mask], rcond=None)
    return coef


# ---------------------------------------------------------------------------------------------
# the solve
# ---------------------------------------------------------------------------------------------


def solve(views: list[PhotometricView], camera: UnifiedCamera, poses: list[np.ndarray],
          settings: PhotometricSettings,
          progress: Callable[[int, float, int, float], None] | None = None
          ) -> PhotometricResult:
    """Levenberg-Marquardt over (free intrinsics, vignetting coefficients; per view pose,
    photometry and ln sigma_v): module docstring. A trial step is compared with the
    linearisation point on the pixels both count. ``progress(iteration, rms, pixels,
    seconds)`` after every iteration."""
    n_vig = settings.vignetting_terms
    if not 0 <= n_vig <= MAX_POLYNOMIAL_TERMS:
        raise ValueError(f"photometric vignetting terms: must be 0 to {MAX_POLYNOMIAL_TERMS}, "
                         f"got {n_vig}")
    start_vig = np.zeros(n_vig)
    given = np.asarray(settings.vignetting, dtype=float)[:n_vig]
    start_vig[:len(given)] = given
    fit_blur = settings.fit_blur and all(v.analytic for v in views)
    free = [INTRINSIC_NAMES.index(n) for n in free_parameters(settings.fixed_groups)]
    if settings.fit_vignetting:
        free += [N_PARAMS + k for k in range(n_vig)]
    free = np.array(free, dtype=int)
    unknowns = np.concatenate([camera.params(), start_vig])  # intrinsics, then a1 .. an
    rot = np.stack([p[:3, :3] for p in poses])
    trans = np.stack([p[:3, 3] for p in poses])
    photo = np.stack([np.append(initial_photometry(v, unknowns[:N_PARAMS], p, start_vig),
                                math.log(v.blur_px)) for v, p in zip(views, poses, strict=True)])
    n_block = N_BLOCK + int(fit_blur)
    n_photo = n_block - 6
    lo, hi = (math.log(b) for b in BLUR_RANGE_PX)
    lam, nu = 1e-3, 2.0
    rms_curve: list[float] = []
    pixels_curve: list[int] = []
    seconds: list[float] = []
    converged = False
    iterations = 0
    n_i, n_v = len(free), len(views)
    last_linearisation: tuple[np.ndarray, np.ndarray, np.ndarray, float, int] | None = None

    def model(k: int, values: np.ndarray, r_k: np.ndarray, t_k: np.ndarray, p_k: np.ndarray,
              derivatives: bool) -> tuple:
        return evaluate(views[k], values[:N_PARAMS], r_k, t_k, p_k[:n_photo], derivatives,
                        values[N_PARAMS:])

    while iterations < settings.max_iterations:
        start = time.perf_counter()
        a = np.zeros((n_i, n_i))
        b = np.zeros((n_v, n_i, n_block))
        c = np.zeros((n_v, n_block, n_block))
        g_i = np.zeros(n_i)
        g_b = np.zeros((n_v, n_block))
        residuals, masks = [], []
        for k in range(n_v):
            r, mask, j_global, j_block = model(k, unknowns, rot[k], trans[k], photo[k], True)
            residuals.append(r)
            masks.append(mask)
            rm, ji, jb = r[mask], j_global[mask][:, free], j_block[mask]
            a += ji.T @ ji
            b[k] = ji.T @ jb
            c[k] = jb.T @ jb
            g_i += ji.T @ rm
            g_b[k] = jb.T @ rm
        n_here = sum(int(m.sum()) for m in masks)
        ssr = sum(float(np.sum(r[m] ** 2)) for r, m in zip(residuals, masks, strict=True))
        if not rms_curve:
            rms_curve.append(math.sqrt(ssr / max(n_here, 1)))
            pixels_curve.append(n_here)
        iterations += 1
        accepted = None
        last_linearisation = (a, b, c, ssr, n_here)
        # the Gauss-Newton decrement: the chi-square an undamped step would still gain
        d_i, d_b = Bundle.damped_step(a, b, c, g_i, g_b, 0.0)
        decrement = -float(g_i @ d_i + np.sum(g_b * d_b)) / max(ssr / max(n_here, 1), 1e-300)
        if decrement < settings.tolerance_chi2:
            iterations -= 1
            converged = True
            break
        for _trial in range(MAX_TRIALS):
            if lam > MAX_LAMBDA:
                break
            d_i, d_b = Bundle.damped_step(a, b, c, g_i, g_b, lam)
            trial = unknowns.copy()
            trial[free] += d_i
            trial_rot = rodrigues(d_b[:, :3]) @ rot
            trial_trans = trans + d_b[:, 3:6]
            trial_photo = photo.copy()
            trial_photo[:, :n_photo] += d_b[:, 6:]
            trial_photo[:, N_PHOTOMETRIC] = np.clip(trial_photo[:, N_PHOTOMETRIC], lo, hi)
            old, new, total, n = 0.0, 0.0, 0.0, 0
            for k in range(n_v):
                r, mask, _, _ = model(k, trial, trial_rot[k], trial_trans[k], trial_photo[k],
                                      False)
                both = mask & masks[k]
                old += float(np.sum(residuals[k][both] ** 2))
                new += float(np.sum(r[both] ** 2))
                total += float(np.sum(r[mask] ** 2))
                n += int(mask.sum())
            if math.isfinite(new) and new < old:
                accepted = (trial, trial_rot, trial_trans, trial_photo, old, new, total, n)
                lam = max(lam / 3.0, 1e-9)
                nu = 2.0
                break
            lam *= nu
            nu *= 2.0
        seconds.append(time.perf_counter() - start)
        if accepted is None:
            converged = True  # no step lowers the cost: a minimum to rounding
            break
        unknowns, rot, trans, photo, old, new, total, n = accepted
        rms_curve.append(math.sqrt(total / max(n, 1)))
        pixels_curve.append(n)
        if progress:
            progress(iterations, rms_curve[-1], n, seconds[-1])

    std: dict[str, float] = {}
    vig_std = [math.nan] * n_vig
    blur_std: dict[str, float] = {}
    if last_linearisation is not None:  # the standard deviations at the last one
        names = [INTRINSIC_NAMES[k] if k < N_PARAMS else f"a{k - N_PARAMS + 1}"
                 for k in free]
        std_all, block_std = _standard_deviations(*last_linearisation, n_i + n_block * n_v,
                                                  names)
        std = {k: v for k, v in std_all.items() if k in INTRINSIC_NAMES}
        vig_std = [std_all.get(f"a{k + 1}", math.nan) for k in range(n_vig)]
        if fit_blur:
            blur_std = {v.id: float(math.exp(photo[k, N_PHOTOMETRIC]) * block_std[k, -1])
                        for k, v in enumerate(views)}
    return PhotometricResult(
        camera=camera.with_params(unknowns[:N_PARAMS]),
        poses={v.id: rigid(rot[k], trans[k]) for k, v in enumerate(views)},
        photometric={v.id: photo[k, :N_PHOTOMETRIC].tolist() for k, v in enumerate(views)},
        vignetting=unknowns[N_PARAMS:].tolist(),
        blur_px={v.id: float(math.exp(photo[k, N_PHOTOMETRIC])) for k, v in enumerate(views)},
        vignetting_std=vig_std, blur_std_px=blur_std,
        rms_curve=rms_curve, pixels_curve=pixels_curve, iterations=iterations,
        seconds=seconds, converged=converged, std=std)


def _standard_deviations(a: np.ndarray, b: np.ndarray, c: np.ndarray, ssr: float, m: int,
                         n: int, names: list[str]
                         ) -> tuple[dict[str, float], np.ndarray]:
    """(sqrt(diag(s^2 H^-1)) of the global unknowns by name, (V, k) of every view's block)
    from the Schur complement S = A - sum B C^-1 B^T: the globals' covariance s^2 S^-1, a
    block's s^2 (C^-1 + C^-1 B^T S^-1 B C^-1) (see PhotometricResult.std); NaN where a matrix
    is singular."""
    scale = ssr / max(m - n, 1)
    try:
        c_inv = np.linalg.inv(c)
        s = a - np.einsum("vij,vjk,vlk->il", b, c_inv, b)
        s_inv = np.linalg.inv(s) if len(s) else s
        cov = s_inv * scale
        cb = np.einsum("vij,vkj->vik", c_inv, b)  # C^-1 B^T: (V, k, n_i)
        blocks = c_inv + np.einsum("vij,jk,vlk->vil", cb, s_inv, cb)
        block_std = np.sqrt(np.maximum(np.einsum("vii->vi", blocks) * scale, 0.0))
        return ({k: float(np.sqrt(max(v, 0.0))) for k, v in zip(names, np.diag(cov),
                                                                 strict=True)}, block_std)
    except np.linalg.LinAlgError:
        return dict.fromkeys(names, math.nan), np.full(c.shape[:2], math.nan)
