"""Kannala-Brandt equidistant-polynomial model, as OpenCV's ``cv2.fisheye`` writes it.

    theta = atan2(sqrt(x^2 + y^2), z)           (atan2: also beyond 90 degrees, as basalt's kb4;
                                                  cv2.fisheye itself uses atan(r / z), z > 0)
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    u = fx theta_d x / r + cx,   v = fy theta_d y / r + cy      (pixels, OpenCV convention)

Valid where the distortion polynomial is increasing: d theta_d / d theta > 0.
"""

from __future__ import annotations

import numpy as np

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) -> pixels (N, 2) and validity (N,)."""
    fx, fy, cx, cy, k1, k2, k3, k4 = params
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)
    t2 = theta * theta
    theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    slope = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
    scale = np.where(r > 1e-15, theta_d / np.where(r > 1e-15, r, 1.0), 1.0 / np.maximum(z, 1e-15))
    uv = np.stack([fx * scale * x + cx, fy * scale * y + cy], axis=1)
    return uv, (slope > 0) & (np.linalg.norm(points, axis=1) > 0)
