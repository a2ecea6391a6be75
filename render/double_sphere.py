"""Double sphere model (Usenko, Demmel, Cremers 2018).

    d1 = |X|,  d2 = sqrt(x^2 + y^2 + (xi d1 + z)^2),  m = alpha d2 + (1 - alpha) (xi d1 + z)
    u = fx x / m + cx,   v = fy y / m + cy                          (pixels)

Valid where z > -w2 d1 with w2 = (w1 + xi) / sqrt(2 w1 xi + xi^2 + 1),
w1 = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha.
"""

from __future__ import annotations

import numpy as np

PARAMETER_NAMES = ("fx", "fy", "cx", "cy", "xi", "alpha")


def project(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (N, 3) -> pixels (N, 2) and validity (N,)."""
    fx, fy, cx, cy, xi, alpha = params
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    d1 = np.linalg.norm(points, axis=1)
    k = xi * d1 + z
    d2 = np.sqrt(x * x + y * y + k * k)
    m = alpha * d2 + (1 - alpha) * k
    w1 = alpha / (1 - alpha) if alpha <= 0.5 else (1 - alpha) / alpha
    w2 = (w1 + xi) / np.sqrt(2 * w1 * xi + xi * xi + 1)
    valid = (z > -w2 * d1) & (m > 0)
    safe = np.where(valid, m, 1.0)
    return np.stack([fx * x / safe + cx, fy * y / safe + cy], axis=1), valid
