"""The solver's analytic Jacobians against central differences, and its Schur step against
a dense solve of the same normal equations."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.core.geometry import rodrigues
from omnisynth.render.cameras import INTRINSIC_NAMES
from omnisynth.validate.solver.bundle import Bundle, loss_rho
from omnisynth.validate.solver.calibration import project_params
from omnisynth.validate.solver.jacobians import project_with_jacobians
from tests.synthetic import synthetic_views

# a distorted camera with every term non-zero, so that no column is trivially zero
PARAMS = np.array([520.0, 518.0, 0.7, 402.5, 297.3, 1.7, -0.12, 0.03, 4e-4, -3e-4])


def _points(n: int = 200, seed: int = 0) -> np.ndarray:
    """Camera-frame points from 0 to 110 degrees off-axis, 0.3 to 2 m away."""
    rng = np.random.default_rng(seed)
    theta = np.radians(rng.uniform(0, 110, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    dirs = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)],
                    axis=1)
    return dirs * rng.uniform(0.3, 2.0, n)[:, None]


def _central(fun, x: np.ndarray, k: int, h: float) -> np.ndarray:
    step = np.zeros_like(x)
    step[k] = h
    return (fun(x + step) - fun(x - step)) / (2 * h)


def test_intrinsic_columns_match_central_differences():
    pts = _points()
    uv, _, d_params = project_with_jacobians(PARAMS, pts)
    assert np.allclose(uv, project_params(PARAMS, pts), atol=1e-9)
    for k, name in enumerate(INTRINSIC_NAMES):
        h = 1e-6 * max(1.0, abs(PARAMS[k]))
        numeric = _central(lambda p: project_params(p, pts), PARAMS, k, h)
        # central differences: truncation O(h^2 f''') and rounding ~1e-16 |u| / h ~ 1e-8 px
        # per unit of the parameter; 1e-6 relative to the column's size covers both
        scale = max(1.0, float(np.max(np.abs(numeric))))
        assert np.max(np.abs(d_params[:, :, k] - numeric)) < 1e-6 * scale, name


def test_point_columns_match_central_differences():
    pts = _points()
    _, d_point, _ = project_with_jacobians(PARAMS, pts)
    for axis in range(3):
        h = 1e-7
        step = np.zeros(3)
        step[axis] = h
        numeric = (project_params(PARAMS, pts + step)
                   - project_params(PARAMS, pts - step)) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(numeric))))
        assert np.max(np.abs(d_point[:, :, axis] - numeric)) < 1e-5 * scale


def _bundle_problem():
    views, truth = synthetic_views(sigma=0.2, seed=4, n_views=6)
    free = np.arange(10)
    bundle = Bundle(np.concatenate([v.object_points for v in views]),
                    np.concatenate([v.image_points for v in views]),
                    np.array([len(v.object_points) for v in views]), free)
    rot = np.stack([truth[v.id][:3, :3] for v in views])
    trans = np.stack([truth[v.id][:3, 3] for v in views])
    params = np.array([870.0, 868.0, 0.0, 327.0, 232.0, 2.9, 0.01, -0.002, 1e-4, 2e-4])
    return bundle, params, rot, trans


def test_pose_columns_are_the_manifold_derivative():
    """d r / d(dw, dt) with R <- exp([dw]x) R, t <- t + dt, by central differences."""
    bundle, params, rot, trans = _bundle_problem()
    _, _, j_pose = bundle.linearise(params, rot, trans)
    vop = bundle.view_of_point
    for k in range(6):
        h = 1e-7
        delta = np.zeros(6)
        delta[k] = h

        def moved(sign: float, delta: np.ndarray = delta) -> np.ndarray:
            d = sign * delta
            r = rodrigues(np.broadcast_to(d[:3], (len(rot), 3))) @ rot
            return bundle.residuals(params, r, trans + d[3:])

        numeric = (moved(1.0) - moved(-1.0)) / (2 * h)
        scale = max(1.0, float(np.max(np.abs(numeric))))
        assert np.max(np.abs(j_pose[:, :, k] - numeric)) < 1e-5 * scale
        assert vop.shape[0] == j_pose.shape[0]


@pytest.mark.parametrize("lam", [0.0, 1e-3, 10.0])
def test_schur_step_equals_the_dense_solve(lam):
    bundle, params, rot, trans = _bundle_problem()
    weights = np.ones_like(bundle.img)
    _, a, b, c, g_i, g_p = bundle.normal_equations(params, rot, trans, weights)
    d_i, d_p = bundle.damped_step(a, b, c, g_i, g_p, lam)
    n_i, v = a.shape[0], len(c)
    h = np.zeros((n_i + 6 * v,) * 2)
    h[:n_i, :n_i] = a
    for k in range(v):
        sl = slice(n_i + 6 * k, n_i + 6 * k + 6)
        h[:n_i, sl], h[sl, :n_i], h[sl, sl] = b[k], b[k].T, c[k]
    h += lam * np.diag(np.maximum(np.diag(h), 1e-12))
    dense = np.linalg.solve(h, -np.concatenate([g_i, g_p.ravel()]))
    step = np.concatenate([d_i, d_p.ravel()])
    assert np.allclose(step, dense, rtol=1e-6, atol=1e-9 * np.max(np.abs(dense)))


@pytest.mark.parametrize("loss", ["linear", "huber", "soft_l1", "cauchy", "arctan"])
def test_loss_derivative_matches_central_differences(loss):
    z = np.linspace(0.01, 9.0, 50)
    rho, drho = loss_rho(loss, z)
    h = 1e-6
    numeric = (loss_rho(loss, z + h)[0] - loss_rho(loss, z - h)[0]) / (2 * h)
    mask = np.abs(z - 1.0) > 2 * h  # huber's kink at z = 1
    assert np.allclose(drho[mask], numeric[mask], rtol=1e-6, atol=1e-8)
    assert rho.shape == z.shape
