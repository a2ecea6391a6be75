"""The calibration problem of planar targets, solved by Levenberg-Marquardt with a Schur
complement: shared intrinsics, one pose per view, analytic Jacobians.

Unknowns: the free intrinsics (a subset of INTRINSIC_NAMES, fixed ones held at their value)
and, per view v, a pose T_cam_target = (R_v, t_v). Poses are updated on the manifold:
R_v <- exp([dw_v]x) R_v (dw_v a rotation vector in the camera frame), t_v <- t_v + dt_v.
Residuals: r = project(params, R_v X + t_v) - observed (pixels, 2 per corner); the
Jacobian of a corner with respect to its pose is d(u,v)/dP [-[R_v X]x | I]
(:mod:`omnisynth.validate.solver.jacobians` gives d(u,v)/dP and d(u,v)/d(params)).

Cost: 0.5 sum C^2 rho((r / C)^2) over every residual component, rho being scipy's losses
("linear", "huber", "soft_l1", "cauchy", "arctan"; C = ``f_scale`` pixels), minimised by
iteratively reweighted Gauss-Newton (weights rho'(z)) with Marquardt damping
(H + lambda diag(H)) and Nielsen's update of lambda.

Each pose touches only its own view's residuals, so the normal equations are

    [A   B ] [d_i]     [g_i]        A = J_i^T W J_i (n_i x n_i),  B_v = J_i^T W J_pv (n_i x 6),
    [B^T C ] [d_p] = - [g_p]        C = diag(C_v), C_v = J_pv^T W J_pv (6 x 6)

and are solved by the Schur complement S = A - sum_v B_v C_v^-1 B_v^T: one n_i x n_i
solve and V 6 x 6 solves per iteration, O(corners) work, vectorised over views.

Covariance (linear loss): Sigma = s^2 H^-1 with s^2 = SSR / (m - n) the observed residual
variance, m residuals and n unknowns; the intrinsics' block is s^2 S^-1, marginalised over
the poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnisynth.core.geometry import rodrigues, skew
from omnisynth.validate.solver.jacobians import project_params, project_with_jacobians

LOSS_NAMES = ("linear", "huber", "soft_l1", "cauchy", "arctan")
MAX_LAMBDA = 1e16
"""Damping beyond which no step can reduce the cost any more: the solver stops."""
DIAG_FLOOR = 1e-12
"""Least diagonal entry the damping scales by (a parameter the data do not constrain)."""


def loss_rho(name: str, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scipy's robust loss rho(z) and its derivative rho'(z), z = (r / C)^2."""
    if name == "linear":
        return z, np.ones_like(z)
    if name == "huber":
        root = np.sqrt(np.maximum(z, 1e-300))
        return np.where(z <= 1, z, 2 * root - 1), np.where(z <= 1, 1.0, 1.0 / root)
    if name == "soft_l1":
        root = np.sqrt(1 + z)
        return 2 * (root - 1), 1.0 / root
    if name == "cauchy":
        return np.log1p(z), 1.0 / (1 + z)
    if name == "arctan":
        return np.arctan(z), 1.0 / (1 + z * z)
    raise ValueError(f"loss: must be one of {', '.join(LOSS_NAMES)}, got {name!r}")


@dataclass
class BundleResult:
    params: np.ndarray  # (10,) all intrinsics, fixed ones unchanged
    rotations: np.ndarray  # (V, 3, 3)
    translations: np.ndarray  # (V, 3)
    residuals: np.ndarray  # (M, 2) pixels
    iterations: int
    cost: float
    converged: bool


class Bundle:
    """Residuals, Jacobians and the LM solve of one set of views (see the module docstring).

    ``object_points`` (M, 3) and ``image_points`` (M, 2) are every view's corners stacked view
    after view; ``counts`` (V,) the number of corners of each view.
    """

    def __init__(self, object_points: np.ndarray, image_points: np.ndarray,
                 counts: np.ndarray, free_index: np.ndarray):
        self.obj = np.asarray(object_points, dtype=np.float64)
        self.img = np.asarray(image_points, dtype=np.float64)
        self.counts = np.asarray(counts, dtype=int)
        self.starts = np.concatenate([[0], np.cumsum(self.counts)[:-1]]).astype(int)
        self.view_of_point = np.repeat(np.arange(len(self.counts)), self.counts)
        self.free = np.asarray(free_index, dtype=int)
        self.n_views = len(self.counts)

    # -- model -------------------------------------------------------------------------------

    def camera_points(self, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
        vop = self.view_of_point
        return np.einsum("pij,pj->pi", rotations[vop], self.obj) + translations[vop]

    def residuals(self, params: np.ndarray, rotations: np.ndarray,
                  translations: np.ndarray) -> np.ndarray:
        return project_params(params, self.camera_points(rotations, translations)) - self.img

    def linearise(self, params: np.ndarray, rotations: np.ndarray, translations: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residuals (M, 2), d r / d(free intrinsics) (M, 2, n_i), d r / d(dw, dt) (M, 2, 6)."""
        pts = self.camera_points(rotations, translations)
        uv, d_point, d_params = project_with_jacobians(params, pts)
        rotated = pts - translations[self.view_of_point]
        j_pose = np.concatenate([d_point @ -skew(rotated), d_point], axis=2)
        return uv - self.img, d_params[:, :, self.free], j_pose

    def _sum_views(self, per_point: np.ndarray) -> np.ndarray:
        """Sum of (M, ...) over each view's contiguous rows -> (V, ...)."""
        return np.add.reduceat(per_point, self.starts, axis=0)

    def normal_equations(self, params: np.ndarray, rotations: np.ndarray,
                         translations: np.ndarray, weights: np.ndarray
                         ) -> tuple[np.ndarray, ...]:
        """(r, A, B (V, n_i, 6), C (V, 6, 6), g_i, g_p (V, 6)) with weights W (M, 2)."""
        r, j_i, j_p = self.linearise(params, rotations, translations)
        wj_i = j_i * weights[:, :, None]
        wj_p = j_p * weights[:, :, None]
        a = np.einsum("mki,mkj->ij", wj_i, j_i)
        b = self._sum_views(np.einsum("mki,mkj->mij", wj_i, j_p))
        c = self._sum_views(np.einsum("mki,mkj->mij", wj_p, j_p))
        g_i = np.einsum("mki,mk->i", wj_i, r)
        g_p = self._sum_views(np.einsum("mki,mk->mi", wj_p, r))
        return r, a, b, c, g_i, g_p

    # -- the solve ---------------------------------------------------------------------------

    @staticmethod
    def damped_step(a: np.ndarray, b: np.ndarray, c: np.ndarray, g_i: np.ndarray,
                    g_p: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
        """(d_i, d_p) of (H + lam diag(H)) d = -g by the Schur complement; any block size
        (c: (V, k, k), b: (V, n_i, k), g_p: (V, k))."""
        n_i = a.shape[0]
        a_d = a + lam * np.diag(np.maximum(np.diag(a), DIAG_FLOOR))
        c_diag = np.maximum(np.einsum("vii->vi", c), DIAG_FLOOR)
        c_d = c + lam * c_diag[:, :, None] * np.eye(c.shape[-1])[None]
        c_inv = np.linalg.inv(c_d)
        b_cinv = b @ c_inv  # (V, n_i, 6)
        if n_i:
            s = a_d - np.einsum("vij,vkj->ik", b_cinv, b)
            rhs = -(g_i - np.einsum("vij,vj->i", b_cinv, g_p))
            scale = 1.0 / np.sqrt(np.maximum(np.diag(s), DIAG_FLOOR))
            try:
                d_i = scale * np.linalg.solve(s * scale[:, None] * scale[None, :], rhs * scale)
            except np.linalg.LinAlgError:
                d_i = np.linalg.lstsq(s, rhs, rcond=None)[0]
        else:
            d_i = np.zeros(0)
        d_p = -np.einsum("vij,vj->vi", c_inv, g_p + np.einsum("vij,i->vj", b, d_i))
        return d_i, d_p

    def cost(self, r: np.ndarray, loss: str, f_scale: float) -> float:
        rho, _ = loss_rho(loss, (r / f_scale) ** 2)
        return 0.5 * f_scale**2 * float(np.sum(rho))

    def solve(self, params: np.ndarray, rotations: np.ndarray, translations: np.ndarray,
              loss: str = "linear", f_scale: float = 1.0, tolerance: float = 1e-14,
              max_iterations: int = 200) -> BundleResult:
        """Levenberg-Marquardt from the given start (see the module docstring).

        Stops when an accepted step lowers the cost by less than ``tolerance`` relative, when
        the step is below ``tolerance`` relative to the unknowns, when the damping exceeds
        :data:`MAX_LAMBDA` (no step lowers the cost: a minimum to rounding), or after
        ``max_iterations`` linearisations.
        """
        params = np.asarray(params, dtype=np.float64).copy()
        rot, trans = rotations.copy(), translations.copy()
        r = self.residuals(params, rot, trans)
        cost = self.cost(r, loss, f_scale)
        lam, nu = 1e-3, 2.0
        iterations, converged = 0, False
        while iterations < max_iterations:
            iterations += 1
            _, weights = loss_rho(loss, (r / f_scale) ** 2)
            r, a, b, c, g_i, g_p = self.normal_equations(params, rot, trans, weights)
            if not np.all(np.isfinite(a)) or not np.all(np.isfinite(c)):
                break
            improved = False
            damping = self._damping_diag(a, c)  # the same for every trial of this iteration
            gradient = np.concatenate([g_i, g_p.ravel()])
            while lam <= MAX_LAMBDA:
                d_i, d_p = self.damped_step(a, b, c, g_i, g_p, lam)
                new_params = params.copy()
                new_params[self.free] += d_i
                new_rot = rodrigues(d_p[:, :3]) @ rot
                new_trans = trans + d_p[:, 3:]
                new_r = self.residuals(new_params, new_rot, new_trans)
                new_cost = self.cost(new_r, loss, f_scale)
                if math.isfinite(new_cost) and new_cost < cost:
                    step = np.concatenate([d_i, d_p.ravel()])
                    predicted = 0.5 * float(step @ (lam * damping * step) - step @ gradient)
                    gain = (cost - new_cost) / max(predicted, 1e-300)
                    lam *= max(1.0 / 3.0, 1.0 - (2.0 * gain - 1.0) ** 3)
                    nu = 2.0
                    small_step = np.linalg.norm(step) <= tolerance * (
                        np.linalg.norm(params[self.free]) + np.linalg.norm(trans) + tolerance)
                    small_gain = cost - new_cost <= tolerance * cost
                    params, rot, trans, r, cost = new_params, new_rot, new_trans, new_r, new_cost
                    improved = True
                    if small_step or small_gain:
                        converged = True
                    break
                lam *= nu
                nu *= 2.0
            if not improved:
                converged = True  # no step lowers the cost: a minimum to rounding
                break
            if converged:
                break
        return BundleResult(params=params, rotations=rot, translations=trans, residuals=r,
                            iterations=iterations, cost=cost, converged=converged)

    @staticmethod
    def _damping_diag(a: np.ndarray, c: np.ndarray) -> np.ndarray:
        return np.concatenate([np.maximum(np.diag(a), DIAG_FLOOR),
                               np.maximum(np.einsum("vii->vi", c), DIAG_FLOOR).ravel()])

    # -- covariance --------------------------------------------------------------------------

    def covariance(self, params: np.ndarray, rotations: np.ndarray, translations: np.ndarray
                   ) -> tuple[np.ndarray, float]:
        """(Sigma, s^2): the covariance s^2 H^-1 of (free intrinsics, then dw_v, dt_v per
        view) with H = J^T J at the given point and s^2 = SSR / max(m - n, 1)."""
        weights = np.ones_like(self.img)
        r, a, b, c, _, _ = self.normal_equations(params, rotations, translations, weights)
        n_i, v = a.shape[0], self.n_views
        n = n_i + 6 * v
        h = np.zeros((n, n))
        h[:n_i, :n_i] = a
        for k in range(v):
            sl = slice(n_i + 6 * k, n_i + 6 * k + 6)
            h[:n_i, sl] = b[k]
            h[sl, :n_i] = b[k].T
            h[sl, sl] = c[k]
        m = r.size
        s2 = float(np.sum(r * r)) / max(m - n, 1)
        scale = 1.0 / np.sqrt(np.maximum(np.diag(h), 1e-300))
        inv = np.linalg.inv(h * scale[:, None] * scale[None, :]) * scale[:, None] * scale[None, :]
        return s2 * inv, s2
