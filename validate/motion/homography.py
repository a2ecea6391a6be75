"""Camera motion from two views of a plane, through the homography between lifted rays.

Conventions. A point X1 in camera 1's frame has coordinates X2 = R21 X1 + t21 in camera 2's.
For the plane n1^T X1 = d (n1 unit, pointing from camera 1 into the plane, d > 0 metres),
X2 = (R21 + t21 n1^T / d) X1, so the unit rays of one point satisfy x2 ~ H x1 with

    H = R21 + t21 n1^T / d                      (the Euclidean homography; sigma_2(H) = 1)

It holds for rays beyond 90 degrees too: nothing here divides by z. The displacement reported
is camera 2 in camera 1's frame, as in the paper's Table III: R = R21^T, t = -R21^T t21, of
which only the direction t / |t| can be known.

Pipeline: normalised DLT on the rays (x2 x (H x1) = 0), a non-linear refinement of the
symmetric angular error, scale and sign fixed so that sigma_2(H) = 1 and x2 . H x1 > 0, then
the analytic decomposition (OpenCV's decomposeHomographyMat with K = I, Malis & Vargas 2007),
keeping the solution with every point in front of both cameras (n1 . x1 > 0, n2 . x2 > 0) and
the plane normal closest to a prior (the mean viewing ray unless the plane is known, such as
the floor below a level camera). A pure rotation (t = 0) is recognised by
model selection (GRIC, Torr 1998) between the homography (8 parameters) and a rotation
(3 parameters) fitted to the same rays; its translation is then undefined, not a random
direction.

Errors as in the paper: rotation error = angle of R_true R_est^-1; translation error = angle
between the true and the estimated unit translations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from omnisynth.core.geometry import (
    angles_between,
    homography_dlt,
    rotation_error_deg,
    rotation_to_rvec,
    unit,
)


@dataclass
class MotionEstimate:
    rotation: np.ndarray  # R: camera 2's axes in camera 1's frame
    translation_direction: np.ndarray | None  # t / |t| in camera 1's frame; None: pure rotation
    normal: np.ndarray | None  # plane normal in camera 1's frame
    homography: np.ndarray
    pure_rotation: bool
    centre_over_distance: np.ndarray  # camera 2's centre in camera 1's frame / plane distance
    rms_angle_deg: float
    gric: dict[str, float]


def normalise_homography(h: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Scale H so that its middle singular value is 1 and its sign maps x1 towards x2."""
    h = h / np.linalg.svd(h, compute_uv=False)[1]
    if np.sum(np.einsum("ij,ij->i", (x1 @ h.T), x2)) < 0:
        h = -h
    return h


def _residuals_h(params: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    h = params.reshape(3, 3)
    forward = unit(x1 @ h.T)
    backward = unit(x2 @ np.linalg.inv(h).T)
    return np.concatenate([np.cross(forward, x2).ravel(), np.cross(backward, x1).ravel()])


def refine_homography(h: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Minimise the symmetric angular error (|x2 x unit(H x1)|, |x1 x unit(H^-1 x2)|)."""
    h = h / np.linalg.norm(h)
    result = least_squares(_residuals_h, h.ravel(), args=(x1, x2), method="lm", xtol=1e-15,
                           ftol=1e-15, gtol=1e-15)
    return result.x.reshape(3, 3)


def fit_rotation(x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """R21 minimising sum |x2 - R x1|^2 (Kabsch / Procrustes on the unit rays)."""
    u, _, vt = np.linalg.svd(x2.T @ x1)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def gric(errors2: np.ndarray, sigma2: float, params: int, structure_dim: int = 2,
         data_dim: int = 4) -> float:
    """Torr's GRIC: sum min(e^2/sigma^2, 2 (r - d)) + log(r) d n + log(r n) k (r = 4, d = 2)."""
    n = errors2.size
    rho = np.minimum(errors2 / sigma2, 2.0 * (data_dim - structure_dim)).sum()
    return float(rho + math.log(data_dim) * structure_dim * n + math.log(data_dim * n) * params)


def _point_errors2(mapped: np.ndarray, x2: np.ndarray) -> np.ndarray:
    return angles_between(unit(mapped), x2) ** 2


def decompose(h: np.ndarray, x1: np.ndarray, x2: np.ndarray,
              normal_prior: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The physical (R21, t21/d, n1) of a Euclidean homography (see the module docstring).

    Among the solutions that put the points in front of both cameras, the one whose plane
    normal is closest to ``normal_prior`` (camera 1's frame; default: the mean viewing ray,
    for a target that faces the camera) is kept.
    """
    _, rotations, translations, normals = cv2.decomposeHomographyMat(h, np.eye(3))
    mean_ray = unit(x1.mean(axis=0)) if normal_prior is None else unit(normal_prior)
    best, best_score = None, -math.inf
    for r, t, n in zip(rotations, translations, normals, strict=True):
        n1 = n.ravel()
        n2 = r @ n1
        if np.mean(x1 @ n1 > 0) < 0.99 or np.mean(x2 @ n2 > 0) < 0.99:
            continue
        score = float(n1 @ mean_ray)
        if score > best_score:
            best, best_score = (r, t.ravel(), n1), score
    if best is None:
        raise ValueError("no decomposition puts the points in front of both cameras")
    return best


def estimate_motion(x1: np.ndarray, x2: np.ndarray, normal_prior: np.ndarray | None = None
                    ) -> MotionEstimate:
    """Camera 2's rotation and translation direction in camera 1's frame from unit rays.

    ``normal_prior``: the plane normal expected in camera 1's frame (see :func:`decompose`).
    """
    if len(x1) < 8:
        raise ValueError(f"need at least 8 correspondences, got {len(x1)}")
    h0 = homography_dlt(x1, x2)
    if h0 is None:
        raise ValueError("the correspondences do not determine a homography (degenerate rays)")
    h = normalise_homography(refine_homography(h0, x1, x2), x1, x2)
    r_only = fit_rotation(x1, x2)
    e_h = np.concatenate([_point_errors2(x1 @ h.T, x2),
                          _point_errors2(x2 @ np.linalg.inv(h).T, x1)]) / 2
    e_r = np.concatenate([_point_errors2(x1 @ r_only.T, x2),
                          _point_errors2(x2 @ r_only, x1)]) / 2
    n = len(x1)
    sigma2 = max(float(e_h.sum()) / max(2 * n - 8, 1), 1e-24)
    scores = {"homography": gric(e_h[:n] + e_h[n:], sigma2, 8),
              "rotation": gric(e_r[:n] + e_r[n:], sigma2, 3)}
    if scores["rotation"] <= scores["homography"]:
        return MotionEstimate(rotation=r_only.T, translation_direction=None, normal=None,
                              homography=h, pure_rotation=True,
                              centre_over_distance=np.zeros(3),
                              rms_angle_deg=math.degrees(math.sqrt(float(e_r.mean()))),
                              gric=scores)
    r21, t21, n1 = decompose(h, x1, x2, normal_prior)
    t12 = -r21.T @ t21
    return MotionEstimate(rotation=r21.T, translation_direction=t12 / np.linalg.norm(t12),
                          normal=n1, homography=h, pure_rotation=False,
                          centre_over_distance=t12,
                          rms_angle_deg=math.degrees(math.sqrt(float(e_h.mean()))), gric=scores)


def motion_errors(estimate: MotionEstimate, t_cam1_cam2: np.ndarray) -> dict[str, float | None]:
    """Rotation error and translation-direction error (degrees) against the truth."""
    true_t = t_cam1_cam2[:3, 3]
    out: dict[str, float | None] = {
        "rotation_error_deg": rotation_error_deg(t_cam1_cam2[:3, :3], estimate.rotation)}
    if np.linalg.norm(true_t) < 1e-12 or estimate.translation_direction is None:
        out["translation_error_deg"] = None
    else:
        unit = true_t / np.linalg.norm(true_t)
        out["translation_error_deg"] = math.degrees(float(angles_between(
            unit[None], estimate.translation_direction[None])[0]))
    return out


def axis_angle_deg(rotation: np.ndarray) -> np.ndarray:
    """u theta (degrees) of a rotation matrix, as the paper's Table III writes rotations."""
    return np.degrees(rotation_to_rvec(rotation))
