"""Rigid transforms and rotations, shared by poses, solver, motion and navigation.

Conventions: 4x4 rigid transforms are named by the way they map (``T_cam_world`` takes world
points into the camera frame: X_c = R X_w + t); a rotation vector r (radians) is the axis
times the angle, R = exp([r]x) (Rodrigues). Units: metres and radians unless a name says deg.
"""

from __future__ import annotations

import math

import numpy as np


def rigid(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 transform [[R, t], [0, 1]]."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = translation
    return out


def invert(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: [[R^T, -R^T t], [0, 1]]."""
    r, t = transform[:3, :3], transform[:3, 3]
    return rigid(r.T, -r.T @ t)


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points (N, 3): X' = R X + t."""
    return points @ transform[:3, :3].T + transform[:3, 3]


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices [v]x (..., 3, 3) of vectors (..., 3): [v]x w = v x w."""
    v = np.asarray(v, dtype=np.float64)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def rodrigues(rvecs: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3).

    R = I + sin(a) [k]x + (1 - cos(a)) [k]x^2 with a = |r|, k = r / a; below a = 1e-12 the
    first-order form I + [r]x (exact to rounding there).
    """
    r = np.asarray(rvecs, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1)
    small = angle < 1e-12
    k = skew(r / np.where(small, 1.0, angle)[..., None])
    s = np.sin(angle)[..., None, None]
    c = (1.0 - np.cos(angle))[..., None, None]
    out = np.eye(3) + s * k + c * (k @ k)
    if np.any(small):
        out = np.where(small[..., None, None], np.eye(3) + skew(r), out)
    return out


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about the unit ``axis`` k:
    I + sin(a) [k]x + (1 - cos a) [k]x^2."""
    k = skew(np.asarray(axis, dtype=np.float64))
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def rotation_to_rvec(rotation: np.ndarray) -> np.ndarray:
    """Rotation vector (angle in [0, pi]) of a rotation matrix (OpenCV's Rodrigues inverse)."""
    import cv2

    return cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))[0].ravel()


def rotation_to_quaternion(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Hamilton convention, the
    one of EuRoC, ROS and Eigen): R = quaternion_to_rotation(q). Shepperd's method: the
    largest of 1 + trace and 1 + 2 R_ii - trace picks the component computed first, so no
    division by a small number."""
    r = np.asarray(rotation, dtype=np.float64)
    t = np.trace(r)
    k = int(np.argmax([t, r[0, 0], r[1, 1], r[2, 2]]))
    if k == 0:
        w = math.sqrt(1.0 + t) / 2.0
        q = [w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
             (r[1, 0] - r[0, 1]) / (4 * w)]
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        v = math.sqrt(1.0 + 2.0 * r[i, i] - t) / 2.0
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (r[m, j] - r[j, m]) / (4 * v)
        q[1 + i], q[1 + j], q[1 + m] = v, (r[j, i] + r[i, j]) / (4 * v), \
            (r[m, i] + r[i, m]) / (4 * v)
    q = np.array(q)
    return (q if q[0] >= 0 else -q) / np.linalg.norm(q)


def quaternion_to_rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z) (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def pose_matrix(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """4x4 transform of a rotation vector and a translation."""
    return rigid(rodrigues(np.asarray(rvec, dtype=float)), np.asarray(tvec, dtype=float))


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a rotation matrix in degrees by atan2(|vee(R - R^T)| / 2, (trace R - 1) / 2).

    Unlike arccos of the trace alone it is exact to rounding for small angles (arccos bottoms
    out near 1e-6 degrees).
    """
    r = rotation
    sin = 0.5 * np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    cos = (np.trace(r) - 1.0) / 2.0
    return math.degrees(math.atan2(sin, cos))


def rotation_error_deg(r_true: np.ndarray, r_est: np.ndarray) -> float:
    """Angle of R_true R_est^T in degrees (:func:`rotation_angle_deg`)."""
    return rotation_angle_deg(r_true @ r_est.T)


def unit(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) scaled to unit length."""
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def angles_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (radians) between unit vectors, row by row, by atan2 (exact for small ones)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("...i,...i->...", a, b))


def homography_dlt(src: np.ndarray, dst: np.ndarray) -> np.ndarray | None:
    """H (3x3, unit Frobenius norm, sign arbitrary) with dst ~ H src, by the DLT.

    ``src``, ``dst``: (N, 3) homogeneous points or rays, N >= 4. Each correspondence gives
    dst x (H src) = 0 (three rows, two independent); H is the right singular vector of the
    smallest singular value. None when the system is degenerate (second-smallest singular
    value below 1e-12): the points do not determine H. Nothing divides by z, so rays beyond
    90 degrees work. Normalise the inputs (Hartley) before calling when they are pixels.
    """
    zero = np.zeros_like(src)
    a, b, c = (dst[:, k: k + 1] for k in range(3))
    rows = np.concatenate([
        np.concatenate([zero, -c * src, b * src], axis=1),
        np.concatenate([c * src, zero, -a * src], axis=1),
        np.concatenate([-b * src, a * src, zero], axis=1),
    ])
    _, sing, vt = np.linalg.svd(rows, full_matrices=False)
    if sing[-2] < 1e-12:
        return None
    return vt[-1].reshape(3, 3)
