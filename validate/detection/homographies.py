"""Many small homographies at once: each fitted to its own few point pairs, as
``cv2.findHomography(src, dst, 0)`` fits one.

The checkerboard detector fits one homography per corner (its grid neighbourhood onto a
regular patch; the grid check's prediction of the corner from its neighbours), about fifty
per view. One OpenCV call each costs more in the call than in the fit, so they are fitted
here as one batch in NumPy, with OpenCV's method: the normalised direct linear transform
(Hartley: each set translated to its centroid and scaled to a mean distance of sqrt(2)),
then Gauss-Newton on the reprojection error in ``dst`` (OpenCV refines the DLT by
Levenberg-Marquardt for more than four points, modules/calib3d/src/fundam.cpp), so the
result is the least-squares homography in pixels, H[2, 2] = 1.

    u = (h11 x + h12 y + h13) / w,  v = (h21 x + h22 y + h23) / w,  w = h31 x + h32 y + 1
"""

from __future__ import annotations

import numpy as np

REFINE_ITERATIONS = 3
"""Gauss-Newton steps after the DLT: with 3 the squared error is never above OpenCV's
Levenberg-Marquardt result on noisy, bent sets (tests/validate/detection/test_homographies.py;
2 left it 4e-8 relative above on one set); each step costs about 0.1 ms for 50 sets."""


def _normaliser(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(N, 3, 3) similarity taking each set's masked points (N, K, 2) to centroid 0 and mean
    distance sqrt(2)."""
    weight = mask[..., None].astype(np.float64)
    count = np.maximum(weight.sum(axis=1), 1.0)  # (N, 1)
    centroid = (points * weight).sum(axis=1) / count
    distance = np.linalg.norm(points - centroid[:, None, :], axis=2) * mask
    mean = distance.sum(axis=1) / count[:, 0]
    scale = np.sqrt(2.0) / np.where(mean > 0, mean, 1.0)
    t = np.zeros((len(points), 3, 3))
    t[:, 0, 0] = t[:, 1, 1] = scale
    t[:, :2, 2] = -scale[:, None] * centroid
    t[:, 2, 2] = 1.0
    return t


def _apply(t: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Homographies (N, 3, 3) applied to points (N, K, 2)."""
    q = points @ t[:, :, :2].transpose(0, 2, 1) + t[:, None, :, 2]
    return q[..., :2] / q[..., 2:3]


def fit_homographies(src: np.ndarray, dst: np.ndarray, mask: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Homographies H (N, 3, 3) with dst ~ H src for each of N sets of K point pairs
    (``src``, ``dst``: (N, K, 2); ``mask`` (N, K): the pairs that count), and ``ok`` (N,):
    False where a set has fewer than 4 pairs or its fit is degenerate (H is then NaN)."""
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool) & np.isfinite(src).all(axis=2) & np.isfinite(
        dst).all(axis=2)
    n = len(src)
    src = np.where(mask[..., None], src, 0.0)
    dst = np.where(mask[..., None], dst, 0.0)
    ts, td = _normaliser(src, mask), _normaliser(dst, mask)
    a, b = _apply(ts, src), _apply(td, dst)
    x, y = a[..., 0], a[..., 1]
    u, v = b[..., 0], b[..., 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    rows_u = np.stack([x, y, one, zero, zero, zero, -u * x, -u * y, -u], axis=2)
    rows_v = np.stack([zero, zero, zero, x, y, one, -v * x, -v * y, -v], axis=2)
    design = np.concatenate([rows_u, rows_v], axis=1) * np.concatenate([mask, mask],
                                                                       axis=1)[..., None]
    normal = design.transpose(0, 2, 1) @ design
    ok = mask.sum(axis=1) >= 4
    normal[~ok] = np.eye(9)
    _, vectors = np.linalg.eigh(normal)
    h = vectors[:, :, 0].reshape(n, 3, 3)  # the smallest eigenvalue's vector
    with np.errstate(divide="ignore", invalid="ignore"):
        h = h / h[:, 2:3, 2:3]
    ok &= np.isfinite(h).all(axis=(1, 2))
    h[~ok] = np.eye(3)
    # refined where the points are normalised: the similarity scales dst's errors by one
    # factor per set, so the minimum is the one in pixels, and the normal equations stay
    # well conditioned
    for _ in range(REFINE_ITERATIONS):
        h = _gauss_newton_step(h, a, b, mask)
    h = np.linalg.inv(td) @ h @ ts
    with np.errstate(divide="ignore", invalid="ignore"):
        h = h / h[:, 2:3, 2:3]
    ok &= np.isfinite(h).all(axis=(1, 2))
    h[~ok] = np.nan
    return h, ok


def _gauss_newton_step(h: np.ndarray, src: np.ndarray, dst: np.ndarray, mask: np.ndarray
                       ) -> np.ndarray:
    """One Gauss-Newton step on sum |H src - dst|^2 over the masked pairs, in the eight
    parameters h11..h32 (h33 = 1)."""
    x, y = src[..., 0], src[..., 1]
    w = h[:, None, 2, 0] * x + h[:, None, 2, 1] * y + 1.0
    pu = (h[:, None, 0, 0] * x + h[:, None, 0, 1] * y + h[:, None, 0, 2]) / w
    pv = (h[:, None, 1, 0] * x + h[:, None, 1, 1] * y + h[:, None, 1, 2]) / w
    zero = np.zeros_like(x)
    ju = np.stack([x / w, y / w, 1 / w, zero, zero, zero, -pu * x / w, -pu * y / w], axis=2)
    jv = np.stack([zero, zero, zero, x / w, y / w, 1 / w, -pv * x / w, -pv * y / w], axis=2)
    jac = np.concatenate([ju, jv], axis=1) * np.concatenate([mask, mask], axis=1)[..., None]
    res = np.concatenate([pu - dst[..., 0], pv - dst[..., 1]], axis=1) * np.concatenate(
        [mask, mask], axis=1)
    lhs = jac.transpose(0, 2, 1) @ jac
    rhs = (jac.transpose(0, 2, 1) @ res[..., None])[..., 0]
    bad = ~np.isfinite(lhs).all(axis=(1, 2)) | ~np.isfinite(rhs).all(axis=1)
    lhs[bad], rhs[bad] = np.eye(8), 0.0
    # a whisper of damping keeps a degenerate set's solve from raising for the whole batch
    lhs += 1e-12 * np.trace(lhs, axis1=1, axis2=2)[:, None, None] * np.eye(8)
    step = np.linalg.solve(lhs, rhs[..., None])[..., 0]
    flat = h.reshape(-1, 9)[:, :8] - step
    return np.concatenate([flat, np.ones((len(h), 1))], axis=1).reshape(-1, 3, 3)


def transform(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Each homography (N, 3, 3) applied to its point (N, 2): (N, 2)."""
    return _apply(h, points[:, None, :])[:, 0]
