"""Where each pixel's ray meets a planar target, with derivatives: the geometry of the
photometric calibrator's renderer.

For pixel p the unified model lifts a unit ray d(p; theta) in the camera frame
(:func:`omnisynth.render.cameras.unified.unproject`: the sensor's own lift). Its derivative
with respect to the intrinsics theta follows from project(d(p; theta); theta) = p without
differentiating the Newton iterations: with J_P = d(u,v)/dP and J_theta = d(u,v)/d theta at
P = d (:mod:`omnisynth.validate.solver.jacobians`), and |d| = 1,

    [J_P; d^T] dd/dtheta = [-J_theta; 0]        (a 3 x 3 solve per pixel)

(J_P d = 0: the projection does not see a ray's length, so the unit-norm row completes it).

The target's pose T_cam_target = (R, t); in the target frame the ray starts at o = -R^T t and
runs along e = R^T d; it meets the board (z = 0) at

    lambda = -o_z / e_z,        (x, y) = o_xy + lambda e_xy          metres, target frame

and, with P = [[1, 0, -e_x / e_z], [0, 1, -e_y / e_z]],

    d(x, y)/d theta = lambda P R^T dd/dtheta
    d(x, y)/d dw    = P R^T (lambda [d]x - [t]x)      (R <- exp([dw]x) R, as in solver/bundle.py)
    d(x, y)/d dt    = -P R^T                           (t <- t + dt)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omnisynth.core.geometry import skew
from omnisynth.render.cameras.unified import unproject
from omnisynth.validate.solver.jacobians import project_with_jacobians


@dataclass
class BoardHits:
    """Target-frame hit points of the rays of ``pixels`` (N, 2), their derivatives where asked
    for, and ``ok`` (N,): the pixel lifts and its ray meets the board's plane in front of the
    camera."""

    xy: np.ndarray  # (N, 2) metres
    ok: np.ndarray  # (N,)
    rays: np.ndarray | None = None  # (N, 3) unit rays in the camera frame ((0, 0, 1) where
    # the pixel does not lift)
    d_params: np.ndarray | None = None  # (N, 2, 10): d(x, y)/d intrinsics (INTRINSIC_NAMES)
    d_pose: np.ndarray | None = None  # (N, 2, 6): d(x, y)/d(dw, dt); both None unless asked


def ray_derivatives(params: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """dd/d theta (N, 3, 10) of the lifted unit rays (module docstring)."""
    _, d_point, d_params = project_with_jacobians(params, rays)
    # the inverse of the 3 x 3 [r1; r2; r3] has the columns r2 x r3, r3 x r1, r1 x r2 / det;
    # only the first two columns are needed (the right-hand side's third row is zero)
    r1, r2, r3 = d_point[:, 0], d_point[:, 1], rays
    c1, c2 = np.cross(r2, r3), np.cross(r3, r1)
    det = np.einsum("ni,ni->n", r1, c1)
    inverse = np.stack([c1, c2], axis=2) / det[:, None, None]  # (N, 3, 2)
    return -inverse @ d_params


def board_hits(params: np.ndarray, pixels: np.ndarray, rotation: np.ndarray,
               translation: np.ndarray, derivatives: bool = True) -> BoardHits:
    """Hit points of the pixels' rays on the board of pose (rotation, translation)."""
    rays, lifted = unproject(params, pixels)
    rays = np.where(lifted[:, None], rays, np.array([0.0, 0.0, 1.0]))
    origin = -rotation.T @ translation
    e = rays @ rotation  # rows R^T d
    ez = np.where(np.abs(e[:, 2]) > 1e-12, e[:, 2], 1e-12)
    lam = -origin[2] / ez
    ok = lifted & (lam > 0) & np.isfinite(lam)
    xy = origin[:2] + lam[:, None] * e[:, :2]
    if not derivatives:
        return BoardHits(xy=xy, ok=ok, rays=rays)
    n = len(pixels)
    proj = np.zeros((n, 2, 3))
    proj[:, 0, 0] = 1.0
    proj[:, 1, 1] = 1.0
    proj[:, 0, 2] = -e[:, 0] / ez
    proj[:, 1, 2] = -e[:, 1] / ez
    p_rt = proj @ rotation.T  # P R^T
    d_params = lam[:, None, None] * (p_rt @ ray_derivatives(params, rays))
    d_rot = p_rt @ (lam[:, None, None] * skew(rays) - skew(translation)[None])
    d_pose = np.concatenate([d_rot, -p_rt], axis=2)
    return BoardHits(xy=xy, d_params=d_params, d_pose=d_pose, ok=ok, rays=rays)
