"""omnisynth's own calibration solver for the unified model (planar targets).

Unknowns: the intrinsics of :data:`render.camera.INTRINSIC_NAMES` (any group may be fixed)
and one pose (Rodrigues vector, translation in metres) per view. Cost: the sum of squared
reprojection errors in pixels, optionally under a robust loss, minimised by scipy's
Levenberg-Marquardt-type ``least_squares`` (trust region reflective, exact trust-region
steps, a central-difference Jacobian that steps every view's pose at once since a pose only
moves its own view's residuals).

Initialisation that does not assume xi near 1: for every (xi, gamma) on a grid, with
gamma = f / (1 + xi) the focal length at the image centre, the principal point at the image
centre and no distortion, the observed corners are lifted to rays, each view's pose is found
from the plane-to-ray homography (DLT), and the grid point whose median per-view reprojection
RMS is lowest seeds the optimisation.

Views whose pose converged to a wrong solution (per-view RMS above max(1 px, 5 x median)) are
re-initialised from the plane-to-ray homography with the current intrinsics; a view still
above the bound is rejected. Both are reported.

Standard deviations: cov = s^2 (J^T J)^-1 at the solution, s^2 = SSR / (m - n).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from omnisynth.geometry import homography_dlt, pose_matrix, rodrigues, rotation_to_rvec
from omnisynth.render.cameras import INTRINSIC_NAMES, UnifiedCamera
from omnisynth.render.cameras.unified import distort, distorted_to_pixel, sphere_to_normalised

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
class View:
    """Observed corners of one view: object points (N, 3) in metres, image points (N, 2);
    ``corner_ids`` (N,), the target's id of each corner, where the view holds a subset of
    the target's corners (fiducial targets; None: the whole grid in order)."""

    id: str
    object_points: np.ndarray
    image_points: np.ndarray
    corner_ids: np.ndarray | None = None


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


# ---------------------------------------------------------------------------------------------
# the vectorised model
# ---------------------------------------------------------------------------------------------


def project_params(params: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of camera-frame points (N, 3) for an intrinsics vector (INTRINSIC_NAMES).

    No validity mask (the optimiser needs smooth values): the denominator is kept positive.
    """
    fu, fv, s, u0, v0, xi, k1, k2, p1, p2 = params
    xs, ys, zs = (points / np.linalg.norm(points, axis=1, keepdims=True)).T
    # keep zs + xi >= 1e-6 so that the optimiser never divides by zero
    x, y = sphere_to_normalised(xs, ys, np.maximum(zs, 1e-6 - xi), xi)
    xd, yd = distort(x, y, k1, k2, p1, p2)
    u, v = distorted_to_pixel(xd, yd, fu, fv, s, u0, v0)
    return np.stack([u, v], axis=1)


# ---------------------------------------------------------------------------------------------
# initialisation
# ---------------------------------------------------------------------------------------------


def pose_from_rays(object_points: np.ndarray, rays: np.ndarray) -> np.ndarray | None:
    """T_cam_target of a planar target (z = 0) from unit rays through its points (DLT).

    Solves rays x (H [X, Y, 1]) = 0 for H, fixes its sign so that H p points along the rays,
    and decomposes H = lambda [r1 r2 t]. Works for rays beyond 90 degrees. None if degenerate.
    """
    xy = object_points[:, :2]
    centre, scale = xy.mean(axis=0), np.sqrt(2) / max(np.std(xy - xy.mean(axis=0)), 1e-12)
    norm = np.array([[scale, 0, -scale * centre[0]], [0, scale, -scale * centre[1]], [0, 0, 1]])
    p = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ norm.T
    h = homography_dlt(p, rays)
    if h is None:
        return None
    h = h @ norm
    proj = np.concatenate([xy, np.ones((len(xy), 1))], axis=1) @ h.T
    if np.sum(np.einsum("ij,ij->i", proj, rays)) < 0:
        h = -h
    lam = 2.0 / (np.linalg.norm(h[:, 0]) + np.linalg.norm(h[:, 1]))
    r1, r2 = h[:, 0] * lam, h[:, 1] * lam
    u, _, wt = np.linalg.svd(np.stack([r1, r2, np.cross(r1, r2)], axis=1))
    rotation = u @ wt
    if np.linalg.det(rotation) < 0:
        return None
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation, h[:, 2] * lam
    return out


def _view_rms(camera_params: np.ndarray, view: View, pose: np.ndarray) -> float:
    pts = view.object_points @ pose[:3, :3].T + pose[:3, 3]
    if np.any(np.linalg.norm(pts, axis=1) <= 0):
        return math.inf
    err = project_params(camera_params, pts) - view.image_points
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def _grid_score(views: list[View], cam: UnifiedCamera) -> tuple[float, dict[str, np.ndarray]]:
    """Median per-view RMS after the plane-to-ray pose of each view, and those poses."""
    scores, poses = [], {}
    for view in views:
        rays, valid = cam.unproject(view.image_points)
        pose = None
        if valid.mean() >= 0.9 and valid.sum() >= 6:
            pose = pose_from_rays(view.object_points[valid], rays[valid])
        if pose is None:
            scores.append(math.inf)
            continue
        poses[view.id] = pose
        scores.append(_view_rms(cam.params(), view, pose))
    return float(np.median(scores)), poses


def initial_guess(views: list[View], width: int, height: int, max_grid_views: int = 8
                  ) -> tuple[UnifiedCamera, dict[str, np.ndarray]]:
    """Grid search over (xi, gamma) as described in the module docstring.

    A coarse grid (xi in 0..5 by 0.5, gamma log-spaced over 0.05..3 x the image size) and then
    a fine one around its best point (xi by 0.1, gamma by 3 %) are scored on up to
    ``max_grid_views`` views spread over the set; the poses of all views come from the best
    point.
    """
    u0, v0 = (width - 1) / 2, (height - 1) / 2
    size = max(width, height)
    subset = [views[k] for k in np.unique(np.linspace(0, len(views) - 1,
                                                      min(max_grid_views, len(views))
                                                      ).round().astype(int))]

    def camera(xi: float, gamma: float) -> UnifiedCamera:
        f = gamma * (1.0 + xi)
        return UnifiedCamera(width=width, height=height, fu=f, fv=f, u0=u0, v0=v0, xi=xi)

    def search(xis: np.ndarray, gammas: np.ndarray) -> tuple[float, float, float]:
        best = (math.inf, math.nan, math.nan)
        for xi in xis:
            for gamma in gammas:
                score, poses = _grid_score(subset, camera(float(xi), float(gamma)))
                if score < best[0] and len(poses) == len(subset):
                    best = (score, float(xi), float(gamma))
        return best

    score, xi, gamma = search(np.linspace(0.0, 5.0, 11), np.geomspace(0.05 * size, 3 * size, 24))
    if not math.isfinite(score):
        raise RuntimeError("initialisation failed: no (xi, focal) on the grid lifts every view")
    score, xi, gamma = search(np.clip(xi + np.linspace(-0.5, 0.5, 11), 0.0, None),
                              gamma * np.geomspace(1 / 1.2, 1.2, 13))
    cam = camera(xi, gamma)
    _, poses = _grid_score(views, cam)
    missing = [v.id for v in views if v.id not in poses]
    if missing:
        raise RuntimeError(f"initialisation failed for view(s) {', '.join(missing)}")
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


class _Problem:
    """Residuals of all views for a given set of free intrinsics."""

    def __init__(self, views: list[View], base: UnifiedCamera, free: tuple[str, ...]):
        self.views = views
        self.base = base.params()
        self.free_idx = np.array([INTRINSIC_NAMES.index(n) for n in free], dtype=int)
        self.free = free
        self.obj = np.concatenate([v.object_points for v in views])
        self.img = np.concatenate([v.image_points for v in views])
        self.view_of_point = np.concatenate([np.full(len(v.object_points), k)
                                             for k, v in enumerate(views)])
        self.n_free = len(free)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        params = self.base.copy()
        params[self.free_idx] = x[: self.n_free]
        poses = x[self.n_free:].reshape(-1, 6)
        return params, poses[:, :3], poses[:, 3:]

    def residuals(self, x: np.ndarray) -> np.ndarray:
        params, rvecs, tvecs = self.unpack(x)
        rot = rodrigues(rvecs)[self.view_of_point]
        pts = np.einsum("pij,pj->pi", rot, self.obj) + tvecs[self.view_of_point]
        return (project_params(params, pts) - self.img).ravel()

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """Dense Jacobian by central differences, poses perturbed all views at once.

        A pose parameter moves only its own view's residuals, so the j-th parameter of every
        view is stepped together: 2 (n_free + 6) residual evaluations in all. Step:
        1e-6 (1 + |x|), truncation error O(h^2) ~ 1e-12 relative.
        """
        m = 2 * len(self.obj)
        jac = np.zeros((m, x.size))
        row_view = np.repeat(self.view_of_point, 2)
        n_views = len(self.views)
        for j in range(self.n_free):
            h = 1e-6 * (1.0 + abs(x[j]))
            step = np.zeros_like(x)
            step[j] = h
            jac[:, j] = (self.residuals(x + step) - self.residuals(x - step)) / (2 * h)
        for j in range(6):
            cols = self.n_free + 6 * np.arange(n_views) + j
            h = 1e-6 * (1.0 + np.abs(x[cols]))
            step = np.zeros_like(x)
            step[cols] = h
            diff = (self.residuals(x + step) - self.residuals(x - step)) / (2 * h[row_view])
            jac[np.arange(m), cols[row_view]] = diff
        return jac

    def pack(self, params: np.ndarray, poses: list[np.ndarray]) -> np.ndarray:
        pose_vec = [np.concatenate([rotation_to_rvec(p[:3, :3]), p[:3, 3]]) for p in poses]
        return np.concatenate([params[self.free_idx], *pose_vec])


def _optimise(problem: _Problem, x0: np.ndarray, loss: str, f_scale: float,
              tolerance: float = 1e-14):
    return least_squares(problem.residuals, x0, jac=problem.jacobian, method="trf",
                         tr_solver="exact", x_scale="jac", loss=loss, f_scale=f_scale,
                         xtol=tolerance, ftol=tolerance, gtol=tolerance, max_nfev=200)


def _per_view_rms(problem: _Problem, x: np.ndarray) -> np.ndarray:
    """RMS over each view's corners of the Euclidean reprojection error (pixels)."""
    res = problem.residuals(x).reshape(-1, 2)
    sq = np.sum(res**2, axis=1)
    return np.sqrt(np.bincount(problem.view_of_point, sq) / np.bincount(problem.view_of_point))


def refine(views: list[View], camera: UnifiedCamera, poses: dict[str, np.ndarray],
           fixed_groups: tuple[str, ...], loss: str = "linear", f_scale: float = 1.0,
           tolerance: float = 1e-14) -> Solution:
    """Optimise from a starting point; re-initialise or reject views that converged badly.

    ``loss`` is scipy's robust loss ("linear", "huber", "soft_l1", "cauchy", ...) with
    ``f_scale`` in pixels; ``tolerance`` is the relative x / cost / gradient tolerance.
    """
    free = free_parameters(fixed_groups)
    reinitialised: list[str] = []
    rejected: list[str] = []
    iterations = 0
    active = list(views)
    current = dict(poses)
    for _attempt in range(3):
        problem = _Problem(active, camera, free)
        x0 = problem.pack(camera.params(), [current[v.id] for v in active])
        result = _optimise(problem, x0, loss, f_scale, tolerance)
        iterations += int(result.nfev)
        params, rvecs, tvecs = problem.unpack(result.x)
        camera = camera.with_params(params)
        current = {v.id: pose_matrix(rvecs[k], tvecs[k]) for k, v in enumerate(active)}
        rms = _per_view_rms(problem, result.x)
        bound = max(BAD_VIEW_PX, BAD_VIEW_FACTOR * float(np.median(rms)))
        bad = [v for v, r in zip(active, rms, strict=True) if r > bound]
        if not bad:
            break
        for view in bad:
            rays, valid = camera.unproject(view.image_points)
            pose = (pose_from_rays(view.object_points[valid], rays[valid])
                    if valid.sum() >= 6 else None)
            if view.id not in reinitialised and pose is not None and \
                    _view_rms(params, view, pose) < bound:
                current[view.id] = pose
                reinitialised.append(view.id)
            else:
                rejected.append(view.id)
                active = [v for v in active if v.id != view.id]
                current.pop(view.id, None)
        if len(active) < 2:
            raise RuntimeError("fewer than two views left after rejecting bad views")
    residuals = problem.residuals(result.x)
    m, n = residuals.size, result.x.size
    dof = max(m - n, 1)
    sigma2 = float(residuals @ residuals) / dof
    jac = problem.jacobian(result.x)
    try:
        cov = np.linalg.inv(jac.T @ jac) * sigma2
        std_all = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        std_all = np.full(n, np.nan)
    std = {name: float(std_all[k]) for k, name in enumerate(free)}
    per_view = dict(zip((v.id for v in active), _per_view_rms(problem, result.x).tolist(),
                        strict=True))
    return Solution(camera=camera, poses=current,
                    rms_px=float(np.sqrt(np.mean(np.sum(residuals.reshape(-1, 2) ** 2, axis=1)))),
                    per_view_rms_px=per_view, std=std, free=free,
                    reinitialised=reinitialised, rejected=rejected, iterations=iterations)


def calibrate(views: list[View], width: int, height: int,
              fixed_groups: tuple[str, ...] = PRESETS["fixed-distortion"],
              loss: str = "linear", f_scale: float = 1.0) -> Solution:
    """Initialise by the (xi, gamma) grid search, then :func:`refine`."""
    camera, poses = initial_guess(views, width, height)
    return refine(views, camera, poses, fixed_groups, loss, f_scale)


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


def xi_profile(views: list[View], start: Solution, xis: np.ndarray,
               fixed_groups: tuple[str, ...]) -> Profile:
    """For each xi: fix it, re-fit the other free parameters from the nearest solution."""
    groups = tuple(sorted(set(fixed_groups) | {"xi"}))
    order = np.argsort(np.abs(xis - start.camera.xi))
    rms = np.full(len(xis), np.nan)
    sols: list[Solution | None] = [None] * len(xis)
    seeds: dict[int, Solution] = {}
    for k in order:
        # start from the already solved neighbour closest in xi (continuation), else `start`
        done = [j for j in seeds if j != k]
        seed = seeds[min(done, key=lambda j: abs(xis[j] - xis[k]))] if done else start
        camera = seed.camera.with_params({"xi": float(xis[k])})
        try:
            sol = refine([v for v in views if v.id in seed.poses], camera, seed.poses, groups,
                         tolerance=1e-10)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            continue
        rms[k], sols[k], seeds[k] = sol.rms_px, sol, sol
    return Profile(xi=np.asarray(xis, dtype=float), rms_px=rms, solutions=sols)
