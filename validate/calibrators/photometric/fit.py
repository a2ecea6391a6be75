"""``omnisynth-photometric``: refine intrinsics and board poses by matching rendered boards
to the observed images (calibration by inverse rendering).

Start: a corner-based calibration (intrinsics and T_cam_target of every view). For each view
the board is rendered at every usable pixel p with the current estimate:

    I(p) = S_v(x, y) a_sigma(x, y) + b_v                       linear radiance

where (x, y) is where p's ray meets the board (the model's own lift,
:mod:`~omnisynth.validate.calibrators.photometric.plane_render`), a_sigma the printed albedo
blurred by a Gaussian of ``blur_sigma`` metres
(:mod:`~omnisynth.validate.calibrators.photometric.board_albedo`),
S_v = sum_k g_vk phi_k(x, y) a shading field over the
board (phi: 1, x, y, x^2, x y, y^2 in board-normalised coordinates; it absorbs exposure,
irradiance and its smooth fall-off) and b_v an offset. The observation is the dataset's PNG
turned back into linear radiance through the dataset's camera response (sRGB or gamma curve
inverted, divided by the exposure), grey as the mean of R, G, B.

Unknowns: the free intrinsics (the groups of :data:`omnisynth.validate.solver.calibration.GROUPS`),
and per view its pose (R <- exp([dw]x) R, t <- t + dt) and its 7 photometric terms. The cost
0.5 sum (I(p) - I_obs(p))^2 is minimised by Levenberg-Marquardt with analytic Jacobians
(d I / d(x, y) = S grad a + a grad S, chained with the hit point's derivatives) and the Schur
complement over the views of :meth:`omnisynth.validate.solver.bundle.Bundle.damped_step`.

Which pixels count (recomputed at each linearisation, kept for its trial steps):
* inside the start camera's image circle eroded by ``circle_erosion_px`` (the circle's edge
  moves with xi, f and the centre, and no derivative sees that discontinuity);
* not clipped (8-bit values 1 to 254);
* whose ray meets the board at least ``edge_margin_sigmas`` blur sigmas inside the sheet's
  outer edge (the sheet's silhouette against the background is a discontinuity too, and the
  background is not modelled).

What is not modelled (its effect measured on renders is in docs/DESIGN.md): sensor noise (zero
mean, not weighted), the pixel's box footprint (a blur of 1/sqrt(12) px, symmetric), lighting
beyond a quadratic shading field, vignetting, lens blur, and the background.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from omnisynth.core.geometry import rigid, rodrigues
from omnisynth.render.cameras import INTRINSIC_NAMES, UnifiedCamera
from omnisynth.validate.calibrators.photometric.board_albedo import BlurredAlbedo
from omnisynth.validate.calibrators.photometric.plane_render import board_hits
from omnisynth.validate.solver.bundle import Bundle
from omnisynth.validate.solver.calibration import free_parameters

N_PHOTOMETRIC = 7  # six shading coefficients and an offset
N_BLOCK = 6 + N_PHOTOMETRIC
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
    albedo: BlurredAlbedo
    margin_m: float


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
    std: dict[str, float] = field(default_factory=dict)
    """Standard deviations of the free intrinsics: s^2 S^-1 at the last linearisation (S the
    Schur complement of J^T J over the views, s^2 = SSR / (m - n)); pixels' errors are taken
    as independent, which the model's own errors at edges are not: a lower bound."""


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


def prepare_views(observations: list[Observation], camera: UnifiedCamera,
                  settings: PhotometricSettings) -> tuple[list[PhotometricView], float]:
    """The views to fit and the blur sigma in metres: ``blur_sigma_px`` times the median
    board metres-per-pixel over the views; one blurred albedo per target. Candidate pixels
    of a view: usable, in the eroded circle, hitting the board at the start pose within its
    bounds widened by 10 % (so that it can move). Views with under 100 pixels are left out."""
    scales = [metres_per_pixel(camera, o.pose, o.target) for o in observations]
    sigma = settings.blur_sigma_px * float(np.nanmedian(scales))
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError("photometric: no board projects to a finite pixel scale")
    circle = circle_mask(camera, settings.circle_erosion_px)
    albedos: dict[str, BlurredAlbedo] = {}
    views = []
    step = settings.pixel_step
    for obs in observations:
        if obs.target_id not in albedos:
            albedos[obs.target_id] = BlurredAlbedo.of(obs.target, sigma)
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
        views.append(PhotometricView(id=obs.view_id, pixels=pixels, observed=observed,
                                     albedo=albedos[obs.target_id],
                                     margin_m=settings.edge_margin_sigmas * sigma))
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
                  translation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, y, mask) of the view's candidate pixels: where their rays meet the board (metres,
    target frame), and which count (they lift, and hit at least ``margin_m`` inside the
    sheet's outer edge); pixels that do not count get the board's centre."""
    hits = board_hits(params, view.pixels, rotation, translation, derivatives=False)
    x, y = hits.xy[:, 0], hits.xy[:, 1]
    x0, x1, y0, y1 = view.albedo.bounds
    m = view.margin_m
    mask = hits.ok & (x > x0 + m) & (x < x1 - m) & (y > y0 + m) & (y < y1 - m)
    x, y = np.where(mask, x, 0.5 * (x0 + x1)), np.where(mask, y, 0.5 * (y0 + y1))
    return x, y, mask


def evaluate(view: PhotometricView, params: np.ndarray, rotation: np.ndarray,
             translation: np.ndarray, photo: np.ndarray, derivatives: bool = True
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(residual I - I_obs (N,), mask (N,), d r / d intrinsics (N, 10), d r / d(pose, photo)
    (N, 13)) over the view's candidate pixels; derivatives None when not asked for."""
    x, y, mask = board_samples(view, params, rotation, translation)
    a, ax, ay = view.albedo.evaluate(x, y)
    phi, dphi_x, dphi_y = _shading_basis(view, x, y)
    g, b = photo[:6], photo[6]
    shade = phi @ g
    residual = shade * a + b - view.observed
    if not derivatives:
        return residual, mask, None, None
    d_xy = np.stack([shade * ax + a * (dphi_x @ g), shade * ay + a * (dphi_y @ g)], axis=1)
    # the hit point's derivatives only where the image moves with it: on flat albedo (most of
    # the board at a small blur) d I / d(x, y) is the shading's slope times the albedo, which
    # carries no geometry worth the cost: keep the pixels whose albedo gradient is not ~0
    grad = np.hypot(ax, ay)
    edge = mask & (grad > EDGE_GRADIENT_FRACTION * max(float(grad.max(initial=0.0)), 1e-300))
    j_params = np.zeros((len(a), 10))
    j_pose = np.zeros((len(a), 6))
    if edge.any():
        sub = board_hits(params, view.pixels[edge], rotation, translation)
        j_params[edge] = np.einsum("nk,nkj->nj", d_xy[edge], sub.d_params)
        j_pose[edge] = np.einsum("nk,nkj->nj", d_xy[edge], sub.d_pose)
    j_block = np.concatenate([j_pose, phi * a[:, None], np.ones((len(a), 1))], axis=1)
    return residual, mask, j_params, j_block


def initial_photometry(view: PhotometricView, params: np.ndarray, pose: np.ndarray
                       ) -> np.ndarray:
    """The photometric terms that best fit the start geometry (linear least squares)."""
    x, y, mask = board_samples(view, params, pose[:3, :3], pose[:3, 3])
    x, y = x[mask], y[mask]
    a = view.albedo.value(x, y)
    phi, _, _ = _shading_basis(view, x, y)
    design = np.concatenate([phi * a[:, None], np.ones((len(a), 1))], axis=1)
    coef, *_ = np.linalg.lstsq(design, view.observed[mask], rcond=None)
    return coef


# ---------------------------------------------------------------------------------------------
# the solve
# ---------------------------------------------------------------------------------------------


def solve(views: list[PhotometricView], camera: UnifiedCamera, poses: list[np.ndarray],
          settings: PhotometricSettings,
          progress: Callable[[int, float, int, float], None] | None = None
          ) -> PhotometricResult:
    """Levenberg-Marquardt over (free intrinsics; per view pose and photometry): module
    docstring. A trial step is compared with the linearisation point on the pixels both
    count. ``progress(iteration, rms, pixels, seconds)`` after every iteration."""
    free = np.array([INTRINSIC_NAMES.index(n) for n in free_parameters(settings.fixed_groups)],
                    dtype=int)
    params = camera.params()
    rot = np.stack([p[:3, :3] for p in poses])
    trans = np.stack([p[:3, 3] for p in poses])
    photo = np.stack([initial_photometry(v, params, p) for v, p in zip(views, poses,
                                                                      strict=True)])
    lam, nu = 1e-3, 2.0
    rms_curve: list[float] = []
    pixels_curve: list[int] = []
    seconds: list[float] = []
    converged = False
    iterations = 0
    n_i, n_v = len(free), len(views)
    std: dict[str, float] = {}
    last_linearisation: tuple[np.ndarray, np.ndarray, np.ndarray, float, int] | None = None
    while iterations < settings.max_iterations:
        start = time.perf_counter()
        a = np.zeros((n_i, n_i))
        b = np.zeros((n_v, n_i, N_BLOCK))
        c = np.zeros((n_v, N_BLOCK, N_BLOCK))
        g_i = np.zeros(n_i)
        g_b = np.zeros((n_v, N_BLOCK))
        residuals, masks = [], []
        for k, view in enumerate(views):
            r, mask, j_params, j_block = evaluate(view, params, rot[k], trans[k], photo[k])
            residuals.append(r)
            masks.append(mask)
            rm, ji, jb = r[mask], j_params[mask][:, free], j_block[mask]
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
            trial = params.copy()
            trial[free] += d_i
            trial_rot = rodrigues(d_b[:, :3]) @ rot
            trial_trans = trans + d_b[:, 3:6]
            trial_photo = photo + d_b[:, 6:]
            old, new, total, n = 0.0, 0.0, 0.0, 0
            for k, view in enumerate(views):
                r, mask, _, _ = evaluate(view, trial, trial_rot[k], trial_trans[k],
                                         trial_photo[k], derivatives=False)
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
        params, rot, trans, photo, old, new, total, n = accepted
        rms_curve.append(math.sqrt(total / max(n, 1)))
        pixels_curve.append(n)
        if progress:
            progress(iterations, rms_curve[-1], n, seconds[-1])

    if last_linearisation is not None:  # the standard deviations at the last one
        std = _intrinsic_std(*last_linearisation, n_i + N_BLOCK * n_v, free)
    return PhotometricResult(
        camera=camera.with_params(params),
        poses={v.id: rigid(rot[k], trans[k]) for k, v in enumerate(views)},
        photometric={v.id: photo[k].tolist() for k, v in enumerate(views)},
        rms_curve=rms_curve, pixels_curve=pixels_curve, iterations=iterations,
        seconds=seconds, converged=converged, std=std)


def _intrinsic_std(a: np.ndarray, b: np.ndarray, c: np.ndarray, ssr: float, m: int, n: int,
                   free: np.ndarray) -> dict[str, float]:
    """sqrt(diag(s^2 S^-1)) by name (see PhotometricResult.std); NaN where S is singular."""
    names = [INTRINSIC_NAMES[k] for k in free]
    try:
        c_inv = np.linalg.inv(c)
        s = a - np.einsum("vij,vjk,vlk->il", b, c_inv, b)
        cov = np.linalg.inv(s) * ssr / max(m - n, 1)
        return {k: float(np.sqrt(max(v, 0.0))) for k, v in zip(names, np.diag(cov),
                                                                  strict=True)}
    except np.linalg.LinAlgError:
        return dict.fromkeys(names, math.nan)
