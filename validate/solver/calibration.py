"""omnisynth's own calibration solver for the unified model (planar targets).

Unknowns: the intrinsics of :data:`omnisynth.render.cameras.INTRINSIC_NAMES` (any group may be
fixed)
and one pose (rotation, translation in metres) per view. Cost: the sum of squared
reprojection errors in pixels, optionally under a robust loss, minimised by
:meth:`omnisynth.validate.solver.bundle.Bundle.solve` (Levenberg-Marquardt with a Schur complement,
analytic Jacobians, poses updated on the manifold).

Initialisation that does not assume xi near 1: for every (xi, gamma) on a grid, with
gamma = f / (1 + xi) the focal length at the image centre, the principal point at the image
centre and no distortion, the observed corners are lifted to rays, each view's pose is found
from the plane-to-ray homography (DLT), and the grid point whose median per-view reprojection
RMS is lowest seeds the optimisation.

Views whose pose converged to a wrong solution (per-view RMS above max(1 px, 5 x median)) are
re-initialised from the plane-to-ray homography with the current intrinsics; a view still
above the bound is rejected. Both are reported.

Standard deviations: cov = s^2 (J^T J)^-1 at the solution, s^2 = SSR / (m - n)
(:meth:`omnisynth.validate.solver.bundle.Bundle.covariance`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from omnisynth.core.geometry import rigid
from omnisynth.render.cameras import INTRINSIC_NAMES, UnifiedCamera
from omnisynth.validate.records import View
from omnisynth.validate.solver.bundle import Bundle
from omnisynth.validate.solver.jacobians import project_params

GROUPS = {
    "focal": ("fu", "fv"),
    "skew": ("s",),
    "centre": ("u0", "v0"),
    "xi": ("xi",),
    "radial": ("k1", "k2"),
    "tangential": ("p1", "p2"),
}
PRESETS = {
    "fixed-distortion": ("skew", "radial", "tangential"),
    "all-free": (),
}
BAD_VIEW_PX = 1.0
BAD_VIEW_FACTOR = 5.0


@dataclass
class Solution:
    camera: UnifiedCamera
    poses: dict[str, np.ndarray]  # view id -> T_cam_target 4x4
    rms_px: float  # RMS over all corners of the Euclidean reprojection error
    per_view_rms_px: dict[str, float]
    std: dict[str, float]
    free: tuple[str, ...]
    reinitialised: list[str] = field(default_factory=list)
    rejected: list[str] = field(default_factory=list)
    iterations: int = 0
    covariance: np.ndarray | None = None
    """s^2 H^-1 over (free intrinsics in INTRINSIC_NAMES order, then per view of
    ``covariance_views`` its rotation increment dw (camera frame, R <- exp([dw]x) R) and its
    translation increment dt); None where H was singular."""
    covariance_views: list[str] = field(default_factory=list)
    residual_variance: float | None = None  # s^2, pixels^2 per residual component


# ---------------------------------------------------------------------------------------------
# initialisation
# ---------------------------------------------------------------------------------------------


def _plane_poses_from_rays(object_points: np.ndarray, rays: np.ndarray, valid: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
    """T_cam_target (G, 4, 4) of a planar target (z = 0)
    for G sets of unit rays (G, N, 3) through its points, rays where ``valid`` (G, N) is
    False left out; and a (G,) mask of the sets that gave a proper rotation.

    The DLT of :func:`omnisynth.core.geometry.homography_dlt` on Hartley-normalised target
    points: H is the eigenvector of the smallest eigenvalue of A^T A (A: the rows of
    rays x (H p) = 0), its sign such that H p points along the rays, then
    H = lambda [r1 r2 t] with lambda = 2 / (|h1| + |h2|) and R the nearest rotation to
    [r1 r2 r1 x r2].
    """
    xy = object_points[:, :2]
    centre = xy.mean(axis=0)
    scale = np.sqrt(2) / max(np.std(xy - centre), 1e-12)
    norm = np.array([[scale, 0, -scale * centre[0]], [0, scale, -scale * centre[1]], [0, 0, 1]])
    homog = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    p = homog @ norm.T  # (N, 3)
    w = valid.astype(float)
    # |rays x (H p)|^2 = |H p|^2 - (ray . H p)^2 for unit rays, so with h = vec(H) (row major)
    # and q = ray (x) p: A^T A = sum_n w_n [I3 (x) p p^T - q q^T]
    q = (rays[:, :, :, None] * p[None, :, None, :]).reshape(len(rays), len(p), 9)
    ata = -np.matmul((q * w[:, :, None]).transpose(0, 2, 1), q)
    ppt = np.einsum("gn,ni,nj->gij", w, p, p)
    for k in range(3):
        ata[:, 3 * k: 3 * k + 3, 3 * k: 3 * k + 3] += ppt
    _, vecs = np.linalg.eigh(ata)
    h = vecs[:, :, 0].reshape(-1, 3, 3) @ norm
    proj = np.einsum("ij,gkj->gik", homog, h)  # (G, N, 3)
    sign = np.where(np.sum(np.einsum("gni,gni->gn", proj, rays) * w, axis=1) < 0, -1.0, 1.0)
    h = h * sign[:, None, None]
    lam = 2.0 / (np.linalg.norm(h[:, :, 0], axis=1) + np.linalg.norm(h[:, :, 1], axis=1))
    r1, r2 = h[:, :, 0] * lam[:, None], h[:, :, 1] * lam[:, None]
    u, _, wt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], axis=2))
    rotation = u @ wt
    ok = (np.linalg.det(rotation) > 0) & np.all(np.isfinite(rotation), axis=(1, 2))
    poses = np.zeros((len(rays), 4, 4))
    poses[:, :3, :3] = rotation
    poses[:, :3, 3] = h[:, :, 2] * lam[:, None]
    poses[:, 3, 3] = 1.0
    return poses, ok


def pose_from_rays(object_points: np.ndarray, rays: np.ndarray) -> np.ndarray | None:
    """T_cam_target of a planar target (z = 0) from unit rays through its points (DLT).

    Solves rays x (H [X, Y, 1]) = 0 for H, fixes its sign so that H p points along the rays,
    and decomposes H = lambda [r1 r2 t] (:func:`_plane_poses_from_rays` for one set). Works
    for rays beyond 90 degrees. None without a proper rotation.
    """
    poses, ok = _plane_poses_from_rays(object_points, rays[None], np.ones((1, len(rays)), bool))
    return poses[0] if ok[0] else None


def _view_rms(camera_params: np.ndarray, view: View, pose: np.ndarray) -> float:
    pts = view.object_points @ pose[:3, :3].T + pose[:3, 3]
    if np.any(np.linalg.norm(pts, axis=1) <= 0):
        return math.inf
    err = project_params(camera_params, pts) - view.image_points
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def _repose(view: View, camera: UnifiedCamera, bound: float, min_lifted: float
            ) -> np.ndarray | None:
    """The view's plane-to-ray pose with ``camera``, from its corners that lift (at least 6
    and a ``min_lifted`` share of them), if its reprojection RMS is below ``bound`` pixels."""
    rays, valid = camera.unproject(view.image_points)
    if valid.sum() < 6 or valid.mean() < min_lifted:
        return None
    pose = pose_from_rays(view.object_points[valid], rays[valid])
    if pose is None or not _view_rms(camera.params(), view, pose) < bound:
        return None
    return pose


def _grid_rms(view: View, u0: float, v0: float, xi: np.ndarray, f: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Per grid point (xi, f: (G,)): the view's reprojection RMS after its plane-to-ray pose
    with an undistorted camera (f, f, u0, v0, xi), inf where the view cannot be posed (fewer
    than 90 % or 6 of its corners lift, or no proper rotation); and the poses (G, 4, 4)."""
    xi_c, f_c = xi[:, None], f[:, None]
    x = (view.image_points[None, :, 0] - u0) / f_c
    y = (view.image_points[None, :, 1] - v0) / f_c
    r2 = x * x + y * y
    disc = 1.0 + (1.0 - xi_c * xi_c) * r2
    lifted = disc >= 0
    eta = (xi_c + np.sqrt(np.maximum(disc, 0.0))) / (r2 + 1.0)
    rays = np.stack([eta * x, eta * y, eta - xi_c], axis=2)
    poses, ok = _plane_poses_from_rays(view.object_points, rays, lifted)
    ok &= (lifted.mean(axis=1) >= 0.9) & (lifted.sum(axis=1) >= 6)
    pts = np.einsum("gij,nj->gni", poses[:, :3, :3], view.object_points) + poses[:, None, :3, 3]
    norm = np.linalg.norm(pts, axis=2)
    ok &= np.all(norm > 0, axis=1)
    unit = pts / np.where(norm > 0, norm, 1.0)[..., None]
    zs = np.maximum(unit[..., 2], 1e-6 - xi_c)
    u = f_c * unit[..., 0] / (zs + xi_c) + u0
    v = f_c * unit[..., 1] / (zs + xi_c) + v0
    err2 = (u - view.image_points[None, :, 0]) ** 2 + (v - view.image_points[None, :, 1]) ** 2
    rms = np.sqrt(np.mean(err2, axis=1))
    return np.where(ok & np.isfinite(rms), rms, np.inf), poses


def initial_guess(views: list[View], width: int, height: int, max_grid_views: int = 8
                  ) -> tuple[UnifiedCamera, dict[str, np.ndarray]]:
    """Grid search over (xi, gamma) as described in the module docstring.

    A coarse grid (xi in 0..5 by 0.5, gamma log-spaced over 0.05..3 x the image size) and then
    a fine one around its best point (xi by 0.1, gamma by 3 %) are scored on up to
    ``max_grid_views`` views spread over the set; the poses of all views come from the best
    point. A view the best point cannot pose is left out of the poses (:func:`calibrate`
    poses it again with the refined camera); fewer than 3 posed views is an error.
    """
    u0, v0 = (width - 1) / 2, (height - 1) / 2
    size = max(width, height)
    subset = [views[k] for k in np.unique(np.linspace(0, len(views) - 1,
                                                      min(max_grid_views, len(views))
                                                      ).round().astype(int))]

    def search(xis: np.ndarray, gammas: np.ndarray) -> tuple[float, float, float]:
        xi_g, gamma_g = (a.ravel() for a in np.meshgrid(xis, gammas, indexing="ij"))
        f_g = gamma_g * (1.0 + xi_g)
        scores = np.stack([_grid_rms(view, u0, v0, xi_g, f_g)[0] for view in subset])
        # the median tolerates views the undistorted grid camera cannot pose (a distorted
        # lens's outer corners may lie beyond its image circle); more than half must pose
        score = np.median(scores, axis=0)
        k = int(np.argmin(score))  # the first of equal scores, as a scan in grid order
        return float(score[k]), float(xi_g[k]), float(gamma_g[k])

    score, xi, gamma = search(np.linspace(0.0, 5.0, 11), np.geomspace(0.05 * size, 3 * size, 24))
    if not math.isfinite(score):
        raise RuntimeError("initialisation failed: no (xi, focal) on the grid lifts every view")
    score, xi, gamma = search(np.clip(xi + np.linspace(-0.5, 0.5, 11), 0.0, None),
                              gamma * np.geomspace(1 / 1.2, 1.2, 13))
    f = gamma * (1.0 + xi)
    cam = UnifiedCamera(width=width, height=height, fu=f, fv=f, u0=u0, v0=v0, xi=xi)
    poses, missing = {}, []
    for view in views:
        rms, pose = _grid_rms(view, u0, v0, np.array([xi]), np.array([f]))
        if math.isfinite(rms[0]):
            poses[view.id] = pose[0]
        else:
            missing.append(view.id)
    if len(poses) < 3:
        raise RuntimeError(f"initialisation failed: only {len(poses)} view(s) could be posed "
                           f"with the best grid camera (xi {xi:.2f}, f {f:.1f} px); missing "
                           f"{', '.join(missing)}")
    return cam, poses


# ---------------------------------------------------------------------------------------------
# the optimisation
# ---------------------------------------------------------------------------------------------


def free_parameters(fixed_groups: tuple[str, ...]) -> tuple[str, ...]:
    unknown = set(fixed_groups) - set(GROUPS)
    if unknown:
        raise ValueError(f"fixed groups: unknown {sorted(unknown)}; allowed: {sorted(GROUPS)}")
    fixed = {name for g in fixed_groups for name in GROUPS[g]}
    return tuple(n for n in INTRINSIC_NAMES if n not in fixed)


def _bundle(views: list[View], free: tuple[str, ...]) -> Bundle:
    return Bundle(np.concatenate([v.object_points for v in views]),
                  np.concatenate([v.image_points for v in views]),
                  np.array([len(v.object_points) for v in views]),
                  np.array([INTRINSIC_NAMES.index(n) for n in free], dtype=int))


def _per_view_rms(bundle: Bundle, residuals: np.ndarray) -> np.ndarray:
    """RMS over each view's corners of the Euclidean reprojection error (pixels)."""
    sq = np.sum(residuals**2, axis=1)
    return np.sqrt(np.add.reduceat(sq, bundle.starts) / bundle.counts)


def refine(views: list[View], camera: UnifiedCamera, poses: dict[str, np.ndarray],
           fixed_groups: tuple[str, ...], loss: str = "linear", f_scale: float = 1.0,
           tolerance: float = 1e-14, with_covariance: bool = True) -> Solution:
    """Optimise from a starting point; re-initialise or reject views that converged badly.

    ``loss`` is scipy's robust loss name ("linear", "huber", "soft_l1", "cauchy", "arctan")
    with ``f_scale`` in pixels; ``tolerance`` is the relative cost / step tolerance of
    :meth:`Bundle.solve`. ``with_covariance`` False skips the covariance (profile points).
    """
    free = free_parameters(fixed_groups)
    reinitialised: list[str] = []
    rejected: list[str] = []
    iterations = 0
    active = list(views)
    current = dict(poses)
    params = camera.params()
    for _attempt in range(3):
        bundle = _bundle(active, free)
        rot = np.stack([current[v.id][:3, :3] for v in active])
        trans = np.stack([current[v.id][:3, 3] for v in active])
        result = bundle.solve(params, rot, trans, loss, f_scale, tolerance)
        iterations += result.iterations
        params = result.params
        camera = camera.with_params(params)
        current = {v.id: rigid(result.rotations[k], result.translations[k])
                   for k, v in enumerate(active)}
        rms = _per_view_rms(bundle, result.residuals)
        bound = max(BAD_VIEW_PX, BAD_VIEW_FACTOR * float(np.median(rms)))
        bad = [v for v, r in zip(active, rms, strict=True) if not r <= bound]
        if not bad:
            break
        for view in bad:
            pose = None if view.id in reinitialised else _repose(view, camera, bound, 0.0)
            if pose is not None:
                current[view.id] = pose
                reinitialised.append(view.id)
            else:
                rejected.append(view.id)
                active = [v for v in active if v.id != view.id]
                current.pop(view.id, None)
        if len(active) < 2:
            raise RuntimeError("fewer than two views left after rejecting bad views")
    residuals = result.residuals
    covariance, s2 = None, None
    std = {name: math.nan for name in free}
    if with_covariance:
        try:
            covariance, s2 = bundle.covariance(result.params, result.rotations,
                                               result.translations)
            std_all = np.sqrt(np.clip(np.diag(covariance), 0, None))
            std = {name: float(std_all[k]) for k, name in enumerate(free)}
        except np.linalg.LinAlgError:
            covariance = None
    per_view = dict(zip((v.id for v in active), rms.tolist(), strict=True))
    return Solution(camera=camera, poses=current,
                    rms_px=float(np.sqrt(np.mean(np.sum(residuals**2, axis=1)))),
                    per_view_rms_px=per_view, std=std, free=free,
                    reinitialised=reinitialised, rejected=rejected, iterations=iterations,
                    covariance=covariance, covariance_views=[v.id for v in active],
                    residual_variance=s2)


def calibrate(views: list[View], width: int, height: int,
              fixed_groups: tuple[str, ...] = PRESETS["fixed-distortion"],
              loss: str = "linear", f_scale: float = 1.0) -> Solution:
    """Initialise by the (xi, gamma) grid search, then :func:`refine`.

    Views the grid camera could not pose are posed from the plane-to-ray homography with the
    refined camera and the whole set refined again; a view that still cannot be posed within
    the bad-view bound is rejected (``Solution.rejected``).
    """
    camera, poses = initial_guess(views, width, height)
    posed = [v for v in views if v.id in poses]
    return admit_views(views, refine(posed, camera, poses, fixed_groups, loss, f_scale),
                       fixed_groups, loss, f_scale)


def admit_views(views: list[View], sol: Solution, fixed_groups: tuple[str, ...],
                loss: str = "linear", f_scale: float = 1.0) -> Solution:
    """``sol`` with the views it lacks (never posed, or rejected by a fit with fewer free
    parameters) posed from the plane-to-ray homography with its camera and the set refined
    again; a view whose pose stays above the bad-view bound is listed in ``rejected``."""
    missing = [v for v in views if v.id not in sol.poses]
    if not missing:
        return sol
    bound = max(BAD_VIEW_PX, BAD_VIEW_FACTOR * float(np.median(list(
        sol.per_view_rms_px.values()))))
    poses = dict(sol.poses)
    unposed = []
    for view in missing:
        pose = _repose(view, sol.camera, bound, 0.5)
        if pose is not None:
            poses[view.id] = pose
        else:
            unposed.append(view.id)
    if len(unposed) == len(missing):
        sol.rejected = sorted(set(sol.rejected) | set(unposed))
        return sol
    again = refine([v for v in views if v.id in poses], sol.camera, poses, fixed_groups, loss,
                   f_scale)
    again.rejected = sorted(set(unposed) | set(again.rejected))
    again.reinitialised = sorted(set(sol.reinitialised) | set(again.reinitialised))
    return again


@dataclass
class Profile:
    """Reprojection RMS against xi, every other free parameter re-fitted."""

    xi: np.ndarray
    rms_px: np.ndarray
    solutions: list[Solution | None]

    def best(self) -> int:
        return int(np.nanargmin(self.rms_px))

    def with_point(self, xi: float, rms_px: float, solution: Solution | None) -> Profile:
        """The profile with one more (xi, rms) sample, kept sorted by xi."""
        xis = np.append(self.xi, xi)
        order = np.argsort(xis, kind="stable")
        sols = [*self.solutions, solution]
        return Profile(xi=xis[order], rms_px=np.append(self.rms_px, rms_px)[order],
                       solutions=[sols[k] for k in order])

    def interval(self, n_residuals: int) -> tuple[float, float]:
        """xi range where the profile stays within a 95 % likelihood-ratio bound of its
        minimum: rms^2 <= rms_min^2 (1 + 3.84 / n_residuals), linearly interpolated."""
        rms2 = self.rms_px**2
        limit = rms2[self.best()] * (1.0 + 3.84 / n_residuals)
        inside = np.flatnonzero(rms2 <= limit)
        lo, hi = inside.min(), inside.max()

        def crossing(a: int, b: int) -> float:
            if not (0 <= b < len(self.xi)) or not np.isfinite(rms2[b]):
                return float(self.xi[a])
            t = (limit - rms2[a]) / (rms2[b] - rms2[a]) if rms2[b] != rms2[a] else 0.0
            return float(self.xi[a] + np.clip(t, 0, 1) * (self.xi[b] - self.xi[a]))

        return crossing(lo, lo - 1), crossing(hi, hi + 1)


PROFILE_TOLERANCE = 1e-10
"""Relative tolerance of a profile point's fit (the profile is compared at 1e-6 relative)."""


def _profile_point(views: list[View], seed: Solution, xi: float,
                   groups: tuple[str, ...]) -> Solution | None:
    camera = seed.camera.with_params({"xi": float(xi)})
    try:
        return refine([v for v in views if v.id in seed.poses], camera, seed.poses, groups,
                      tolerance=PROFILE_TOLERANCE, with_covariance=False)
    except (RuntimeError, ValueError, np.linalg.LinAlgError):
        return None


def xi_profile(views: list[View], start: Solution, xis: np.ndarray,
               fixed_groups: tuple[str, ...]) -> Profile:
    """For each xi: fix it, re-fit the other free parameters, warm-started from the already
    solved point nearest in xi (continuation outward from ``start``), else ``start``."""
    groups = tuple(sorted(set(fixed_groups) | {"xi"}))
    order = np.argsort(np.abs(xis - start.camera.xi), kind="stable")
    rms = np.full(len(xis), np.nan)
    sols: list[Solution | None] = [None] * len(xis)
    seeds: dict[int, Solution] = {}
    for k in order:
        done = [j for j in seeds if j != k]
        seed = seeds[min(done, key=lambda j: abs(xis[j] - xis[k]))] if done else start
        sol = _profile_point(views, seed, float(xis[k]), groups)
        if sol is None:
            continue
        rms[k], sols[k], seeds[k] = sol.rms_px, sol, sol
    return Profile(xi=np.asarray(xis, dtype=float), rms_px=rms, solutions=sols)


def refine_profile(views: list[View], profile: Profile, fixed_groups: tuple[str, ...],
                   n_residuals: int, min_step: float = 0.02, max_points: int = 24) -> Profile:
    """Bisect the profile where it matters, coarse to fine: the two intervals next to its
    minimum and every interval that crosses the 95 % likelihood bound
    rms^2 = rms_min^2 (1 + 3.84 / n_residuals), until they are narrower than ``min_step`` or
    ``max_points`` were added. Intervals wholly above the bound are left alone. Each new point
    is warm-started from the nearer end's solution."""
    groups = tuple(sorted(set(fixed_groups) | {"xi"}))
    added = 0
    while added < max_points:
        solved = [k for k in range(len(profile.xi)) if profile.solutions[k] is not None]
        if not solved:
            return profile
        rms2 = profile.rms_px**2
        best = profile.best()
        limit = rms2[best] * (1.0 + 3.84 / n_residuals)
        wanted = []
        for a, b in zip(solved, solved[1:], strict=False):
            if profile.xi[b] - profile.xi[a] <= min_step:
                continue
            crosses = (rms2[a] <= limit) != (rms2[b] <= limit)
            if best in (a, b) or crosses:
                wanted.append((a, b))
        if not wanted:
            return profile
        for a, b in wanted:
            xi = 0.5 * (profile.xi[a] + profile.xi[b])
            seed_k = a if rms2[a] <= rms2[b] else b
            sol = _profile_point(views, profile.solutions[seed_k], xi, groups)
            profile = profile.with_point(xi, sol.rms_px if sol else math.nan, sol)
            added += 1
    return profile
