"""The unified projection and its analytic Jacobians, for the solvers (numpy, float64).

For a camera-frame point P (metres) and the intrinsics vector of
:data:`omnisynth.render.cameras.INTRINSIC_NAMES` = (fu, fv, s, u0, v0, xi, k1, k2, p1, p2)::

    Xs = P / |P|                                   d Xs / d P = (I - Xs Xs^T) / |P|
    d = zs + xi,  x = xs / d,  y = ys / d          d(x, y)/d(xs, ys, zs) = [[1/d, 0, -x/d],
                                                                            [0, 1/d, -y/d]]
                                                   d(x, y)/d xi = (-x/d, -y/d)
    r2 = x^2 + y^2,  rad = 1 + k1 r2 + k2 r2^2
    xd = x rad + 2 p1 x y + p2 (r2 + 2 x^2)        d(xd, yd)/d(k1, k2, p1, p2) =
    yd = y rad + p1 (r2 + 2 y^2) + 2 p2 x y          [[x r2, x r2^2, 2 x y, r2 + 2 x^2],
                                                      [y r2, y r2^2, r2 + 2 y^2, 2 x y]]
    u = fu xd + s yd + u0,  v = fv yd + v0          d(u, v)/d(xd, yd) = [[fu, s], [0, fv]]
                                                   d u / d(fu, s, u0) = (xd, yd, 1),
                                                   d v / d(fv, v0) = (yd, 1)

As in :func:`project_params`, zs is clamped to zs >= 1e-6 - xi so
that the optimiser never divides by zero; where the clamp acts the derivatives through zs are
those of the clamped value (zero). tests/validate/solver/test_jacobians.py checks every column
against
central differences.
"""

from __future__ import annotations

import numpy as np

from omnisynth.render.cameras.unified import (
    distort,
    distorted_to_pixel,
    distortion_jacobian,
    sphere_to_normalised,
)

N_INTRINSICS = 10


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


def project_with_jacobians(params: np.ndarray, points: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera-frame points (N, 3), with d(u, v)/dP (N, 2, 3) and
    d(u, v)/d(intrinsics) (N, 2, 10) in the order of INTRINSIC_NAMES."""
    fu, fv, s, u0, v0, xi, k1, k2, p1, p2 = (float(p) for p in params)
    n = len(points)
    norm = np.linalg.norm(points, axis=1)
    xs, ys, zs = (points / norm[:, None]).T
    clamped = zs < 1e-6 - xi
    zc = np.where(clamped, 1e-6 - xi, zs)
    d = zc + xi
    x, y = xs / d, ys / d
    xd, yd = distort(x, y, k1, k2, p1, p2)
    u = fu * xd + s * yd + u0
    v = fv * yd + v0

    # d(u, v) / d(xd, yd)
    a, b, c, e = distortion_jacobian(x, y, k1, k2, p1, p2)  # dxd/dx, dxd/dy, dyd/dx, dyd/dy
    # d(u, v)/d(x, y) = K2 @ Dd
    du_dx, du_dy = fu * a + s * c, fu * b + s * e
    dv_dx, dv_dy = fv * c, fv * e

    # d(x, y)/d Xs (zs column zero where clamped), then d Xs / d P
    inv_d = 1.0 / d
    dz = np.where(clamped, 0.0, 1.0)
    dxy_dxs = np.zeros((n, 2, 3))
    dxy_dxs[:, 0, 0] = inv_d
    dxy_dxs[:, 1, 1] = inv_d
    dxy_dxs[:, 0, 2] = -x * inv_d * dz
    dxy_dxs[:, 1, 2] = -y * inv_d * dz
    duv_dxy = np.empty((n, 2, 2))
    duv_dxy[:, 0, 0], duv_dxy[:, 0, 1] = du_dx, du_dy
    duv_dxy[:, 1, 0], duv_dxy[:, 1, 1] = dv_dx, dv_dy
    unit = np.stack([xs, ys, zs], axis=1)
    dxs_dp = (np.eye(3)[None] - unit[:, :, None] * unit[:, None, :]) / norm[:, None, None]
    d_point = duv_dxy @ dxy_dxs @ dxs_dp

    d_params = np.zeros((n, 2, N_INTRINSICS))
    d_params[:, 0, 0] = xd           # fu
    d_params[:, 1, 1] = yd           # fv
    d_params[:, 0, 2] = yd           # s
    d_params[:, 0, 3] = 1.0          # u0
    d_params[:, 1, 4] = 1.0          # v0
    dx_dxi, dy_dxi = -x * inv_d, -y * inv_d
    d_params[:, 0, 5] = du_dx * dx_dxi + du_dy * dy_dxi
    d_params[:, 1, 5] = dv_dx * dx_dxi + dv_dy * dy_dxi
    r2 = x * x + y * y
    dd = np.stack([np.stack([x * r2, x * r2 * r2, 2 * x * y, r2 + 2 * x * x], axis=1),
                   np.stack([y * r2, y * r2 * r2, r2 + 2 * y * y, 2 * x * y], axis=1)],
                  axis=1)  # (N, 2, 4): d(xd, yd) / d(k1, k2, p1, p2)
    k2x2 = np.array([[fu, s], [0.0, fv]])
    d_params[:, :, 6:] = np.einsum("ij,njk->nik", k2x2, dd)
    return np.stack([u, v], axis=1), d_point, d_params
