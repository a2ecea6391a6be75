"""Model equivalence (Courbon et al. 2007, Section IV-B): the unified model fitted to other
fisheye mappings.

Captured-rays (T2) mappings r(theta), f = 1 (Table II):

    equidistant   r = theta                   stereographic  r = 2 tan(theta / 2)
    orthographic  r = sin(theta)              equisolid      r = 2 sin(theta / 2)
    polynomial    r = k1 theta + k2 theta^3 + k3 theta^5

(the paper's Table II prints the equisolid law as f sin(theta/2); the usual 2 f sin(theta/2) is
used here, the factor 2 being absorbed by f.) The unified model's T2 form is eq. (9),
r = f sin(theta) / (cos(theta) + xi), equal to f tan(theta) / (1 + xi sqrt(tan^2 theta + 1))
below 90 degrees and defined beyond it.

Pinhole-based (T1) mappings r_f(r_p) (Table I), r_p the perspective radius (f_p = 1):

    polynomial     r_f = r_p (1 + k1 r_p^2 + k2 r_p^4)
    division       r_f = r_p / (1 + k1 r_p^2 + k2 r_p^4)
    division-1     r_f = r_p / (1 + k1 r_p^2)
    fitzgibbon     r_p = r_f / (1 + lambda r_f^2)         (Fitzgibbon's original form)
    rational       r_f = r_p (1 + a1 r_p^2) / (1 + b1 r_p^2)
    logarithmic    r_f = s log(1 + lambda r_p)

fitted by the unified model's T1 form, eq. (7): r_f = (f_f / f_p) r_p / (1 + xi sqrt(r_p^2 / f_p^2
+ 1)).

Cost as in the paper: C = sum_j |r_unified(x_j) - r_i(x_j)| over sample points (an L1 fit: a
least-squares start, then Nelder-Mead on C). Residuals are reported in pixels for a stated image
scale (``PIXELS_PER_UNIT`` pixels per unit of normalised radius).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares, minimize

PIXELS_PER_UNIT = 300.0
"""Image scale of the pixel residuals: a unit normalised radius is 300 px (f = 300 px)."""

T2_MAPPINGS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "equidistant": lambda t: t,
    "stereographic": lambda t: 2.0 * np.tan(t / 2.0),
    "orthographic": np.sin,
    "equisolid": lambda t: 2.0 * np.sin(t / 2.0),
    "polynomial": lambda t: 1.0 * t - 0.08 * t**3 + 0.004 * t**5,
    "perspective": np.tan,
}
"""r(theta) with f = 1. The polynomial's coefficients are ours (the paper's are not given)."""

_FITZGIBBON_LAMBDA = -0.1


def _fitzgibbon_rf(rp: np.ndarray) -> np.ndarray:
    """r_f solving r_p = r_f / (1 + lambda r_f^2) (the root through the origin)."""
    lam = _FITZGIBBON_LAMBDA
    rp = np.asarray(rp, dtype=float)
    safe = np.where(rp > 0, rp, 1.0)
    root = (1.0 - np.sqrt(1.0 - 4.0 * lam * safe**2)) / (2.0 * lam * safe)
    return np.where(rp > 0, root, 0.0)


T1_MAPPINGS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "polynomial": lambda r: r * (1 - 0.05 * r**2 + 0.001 * r**4),
    "division": lambda r: r / (1 + 0.05 * r**2 + 0.001 * r**4),
    "division-1": lambda r: r / (1 + 0.08 * r**2),
    "fitzgibbon": _fitzgibbon_rf,
    "rational": lambda r: r * (1 + 0.02 * r**2) / (1 + 0.12 * r**2),
    "logarithmic": lambda r: 1.25 * np.log1p(0.8 * r),
}
"""r_f(r_p) with f_p = 1; every one monotonic on the sampled range (Constraint 2)."""


def unified_t2(theta: np.ndarray, xi: float, f: float) -> np.ndarray:
    """Eq. (9) in its sin/cos form: r = f sin(theta) / (cos(theta) + xi)."""
    return f * np.sin(theta) / (np.cos(theta) + xi)


def unified_t1(rp: np.ndarray, xi: float, ff: float, fp: float) -> np.ndarray:
    """Eq. (7): r_f = (f_f / f_p) r_p / (1 + xi sqrt(r_p^2 / f_p^2 + 1))."""
    return (ff / fp) * rp / (1.0 + xi * np.sqrt(rp**2 / fp**2 + 1.0))


@dataclass
class Fit:
    mapping: str
    family: str  # "T2" (r of theta) or "T1" (r_f of r_p)
    params: dict[str, float]
    samples: np.ndarray  # theta (radians) or r_p
    target: np.ndarray
    fitted: np.ndarray
    range_label: str

    @property
    def residual(self) -> np.ndarray:
        return self.fitted - self.target

    def summary(self) -> dict[str, float | str]:
        res = self.residual * PIXELS_PER_UNIT
        return {"mapping": self.mapping, "family": self.family, **self.params,
                "max_residual_px": float(np.abs(res).max()),
                "rms_residual_px": float(np.sqrt(np.mean(res**2))),
                "l1_cost": float(np.abs(self.residual).sum()), "range": self.range_label}


def _l1_fit(model: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, lower: np.ndarray,
            upper: np.ndarray) -> np.ndarray:
    """Least squares from x0 (bounded), then Nelder-Mead on the L1 cost."""
    start = least_squares(model, x0, bounds=(lower, upper), xtol=1e-15, ftol=1e-15, gtol=1e-15)

    def l1(p: np.ndarray) -> float:
        if np.any(p < lower) or np.any(p > upper):
            return math.inf
        r = model(p)
        return float(np.abs(r).sum()) if np.all(np.isfinite(r)) else math.inf

    best = minimize(l1, start.x, method="Nelder-Mead",
                    options={"xatol": 1e-13, "fatol": 1e-15, "maxiter": 40000, "maxfev": 80000})
    return best.x if best.fun <= l1(start.x) else start.x


def fit_t2(name: str, max_deg: float = 90.0, samples: int = 181) -> Fit:
    """Fit (xi, f) of eq. (9) to a T2 mapping over theta in [0, max_deg]."""
    theta = np.radians(np.linspace(0.0, max_deg, samples))
    target = T2_MAPPINGS[name](theta)
    # xi must keep cos(theta) + xi > 0 over the range
    xi_min = 0.0 if math.cos(theta[-1]) >= 0 else -math.cos(theta[-1]) + 1e-9

    def residual(p: np.ndarray) -> np.ndarray:
        return unified_t2(theta, p[0], p[1]) - target

    starts = [np.array([xi, 1.0 + xi]) for xi in (max(xi_min, 0.0), 1.0, 3.0)]
    fits = [_l1_fit(residual, s, np.array([xi_min, 1e-6]), np.array([1e4, 1e5]))
            for s in starts]
    p = min(fits, key=lambda q: np.abs(residual(q)).sum())
    return Fit(name, "T2", {"xi": float(p[0]), "f": float(p[1])}, theta, target,
               unified_t2(theta, *p), f"theta in [0, {max_deg:g}] deg")


def fit_t1(name: str, max_rp: float = 3.0, samples: int = 151) -> Fit:
    """Fit (xi, f_f, f_p) of eq. (7) to a T1 mapping over r_p in [0, max_rp] (f_p = 1 units)."""
    rp = np.linspace(0.0, max_rp, samples)
    target = T1_MAPPINGS[name](rp)

    def residual(p: np.ndarray) -> np.ndarray:
        return unified_t1(rp, p[0], p[1], p[2]) - target

    starts = [np.array([xi, 1.0 + xi, 1.0]) for xi in (0.0, 0.5, 2.0)]
    fits = [_l1_fit(residual, s, np.array([0.0, 1e-6, 1e-6]), np.array([1e4, 1e5, 1e5]))
            for s in starts]
    p = min(fits, key=lambda q: np.abs(residual(q)).sum())
    return Fit(name, "T1", {"xi": float(p[0]), "f_f": float(p[1]), "f_p": float(p[2])}, rp,
               target, unified_t1(rp, *p), f"r_p in [0, {max_rp:g}] (theta up to "
               f"{math.degrees(math.atan(max_rp)):.1f} deg)")
