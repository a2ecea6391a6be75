"""The projection uncertainty of our solver's calibration over the image (the mrcal method).

For a pixel p, the recovered camera sees the unit ray v = lift(p). The camera frame itself is
only known through the boards, so, as mrcal does (Kogan, "projection uncertainty", mrcal's
docs: the ray is carried to each board's frame and back, and the frames averaged), a
perturbation of the solution moves the ray seen at p to

    v' = normalise(mean_v exp([dw_v]x) R_v (R_v^T v)) = v - [v]x mean_v dw_v + O(d^2)

(at infinity, so only the rotations enter), and its pixel to q' = project(params + d_i, v').
To first order, with G = [d q / d params_free | d q / dP (-[v]x)] (2 x (n_i + 3)) and
M the covariance of (d_i, mean_v dw_v) taken from the solver's s^2 H^-1 (poses coupled, the
observed residual variance s^2 as the noise level),

    Sigma(p) = G M G^T        (pixels^2)

Without that averaging the intrinsics' marginal covariance alone would count, as error, a
shift of the principal point that a common rotation of all poses undoes.
"""

from __future__ import annotations

import numpy as np

from omnisynth.core.geometry import skew
from omnisynth.render.cameras import INTRINSIC_NAMES
from omnisynth.validate.records import UncertaintyMap
from omnisynth.validate.solver.calibration import Solution
from omnisynth.validate.solver.jacobians import project_with_jacobians

GRID_STEP_PX = 8
"""Spacing of the map's pixel grid (4800 pixels at 640x480: a plot's resolution)."""

METHOD = ("linearised covariance s^2 H^-1 of intrinsics and poses (s^2 the residual "
          "variance), rays at infinity carried through the mean of the board rotations")


def mean_rotation_covariance(covariance: np.ndarray, n_free: int, n_views: int) -> np.ndarray:
    """Covariance (n_free + 3)^2 of (free intrinsics, mean_v dw_v) from the solver's over
    (free intrinsics, then dw_v, dt_v per view): T Sigma T^T."""
    t = np.zeros((n_free + 3, covariance.shape[0]))
    t[:n_free, :n_free] = np.eye(n_free)
    for k in range(n_views):
        col = n_free + 6 * k
        t[n_free:, col: col + 3] = np.eye(3) / n_views
    return t @ covariance @ t.T


def solver_uncertainty(solution: Solution, step: int = GRID_STEP_PX) -> UncertaintyMap | None:
    """Sigma(p) on a grid of every ``step`` pixels the recovered camera can lift (module
    docstring); None where the solver has no covariance."""
    if solution.covariance is None or not solution.covariance_views:
        return None
    camera = solution.camera
    grid = camera.pixel_grid(step).reshape(-1, 2)
    rays, ok = camera.unproject(grid)
    pixels, rays = grid[ok], rays[ok]
    free = [INTRINSIC_NAMES.index(n) for n in solution.free]
    _, d_point, d_params = project_with_jacobians(camera.params(), rays)
    g = np.concatenate([d_params[:, :, free], d_point @ -skew(rays)], axis=2)
    m = mean_rotation_covariance(solution.covariance, len(free), len(solution.covariance_views))
    cov = np.einsum("nai,ij,nbj->nab", g, m, g)
    theta = np.degrees(np.arccos(np.clip(rays[:, 2], -1.0, 1.0)))
    return UncertaintyMap(pixels=pixels, covariance=cov, method=METHOD, grid_step_px=step,
                          theta_deg=theta)
