"""A checkerboard's printed albedo blurred by a Gaussian, in closed form, with its derivatives
with respect to the point and to the blur: the photometric calibrator's model where the blur is
fitted.

The checkerboard of :class:`omnisynth.render.targets.Checkerboard` (squares of ``sq`` metres,
square (i, j) = (floor(x / sq), floor(y / sq)) black where i + j is even, for i in -1 .. cols - 1
and j in -1 .. rows - 1, white elsewhere on the sheet) has the albedo

    a(x, y) = W - (W - K) B(x, y),    B = R(x) R(y) (1 + s(x) s(y)) / 2
            = (R(x) R(y) + (R s)(x) (R s)(y)) / 2

with W, K the white and black albedos, R the indicator of the checker region [X0, X1] along one
axis and s(x) = (-1)^floor(x / sq). Both terms are products of one function of x and one of
y, so a Gaussian blur with standard deviations (sx, sy) along the board's axes (a separable
kernel) blurs each factor by itself:

    R_s(x)   = (erf((x - X0) / (sqrt 2 s)) - erf((x - X1) / (sqrt 2 s))) / 2
    (Rs)_s(x) = sum_m c_m erf((x - m sq) / (sqrt 2 s)),   m = -1 .. cols

with c_m = (-1)^m inside and half that at the two ends (c_-1 = -1/2, c_cols = (-1)^cols / 2).
The derivatives are closed forms too: d/dx erf(u / (sqrt 2 s)) = sqrt(2 / pi) / s
exp(-u^2 / (2 s^2)) and d/ds of it is -(u / s) times that.

Far from every edge (more than :data:`SATURATION_SIGMAS` sigmas along both axes) every erf is
+-1 to 1e-10 and the blurred albedo is the printed one: those points are evaluated sharp. Only
the sheet's interior is modelled (the caller keeps points a margin inside its outer edge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import erf

from omnisynth.render.targets import Checkerboard
from omnisynth.render.targets.base import BLACK_ALBEDO, WHITE_ALBEDO

SATURATION_SIGMAS = 6.5
"""Beyond this many sigmas from every edge erf(u / sqrt 2) is 1 within 8e-11: the point is
evaluated sharp."""


def _blurred_steps(x: np.ndarray, edges: np.ndarray, weights: np.ndarray, s: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(f, df/dx, df/ds) of f(x) = sum_m w_m erf((x - e_m) / (sqrt 2 s)) for points x (N,)
    with their own s (N,) metres."""
    u = (x[:, None] - edges[None, :]) / s[:, None]
    gauss = math.sqrt(2.0 / math.pi) * np.exp(-0.5 * u * u)
    f = erf(u / math.sqrt(2.0)) @ weights
    dfdx = (gauss @ weights) / s
    dfds = -((gauss * u) @ weights) / s
    return f, dfdx, dfds


@dataclass(frozen=True)
class CheckerAlbedo:
    """The blurred checkerboard albedo (module docstring) of one target."""

    square: float  # metres
    cols: int  # inner corners along x
    rows: int  # inner corners along y
    bounds: tuple[float, float, float, float]  # the sheet's (x_min, x_max, y_min, y_max)
    white: float = WHITE_ALBEDO
    black: float = BLACK_ALBEDO

    @classmethod
    def of(cls, target: object) -> CheckerAlbedo | None:
        """The model of ``target`` where it is a checkerboard, None for any other target."""
        if not isinstance(target, Checkerboard):
            return None
        cols, rows = target.inner_corners
        return cls(square=float(target.square_size), cols=int(cols), rows=int(rows),
                   bounds=tuple(float(b) for b in target.bounds()))

    def _axis(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(edges m sq for m = -1 .. n, the weights c_m of (R s), region ends (X0, X1))."""
        m = np.arange(-1, n + 1)
        c = np.where(m % 2 == 0, 1.0, -1.0)
        c[0] *= 0.5
        c[-1] *= 0.5
        return m * self.square, c, np.array([-self.square, n * self.square])

    def edge_distance(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (metres) along x and along y to the nearest printed edge line (multiples of
        the square between the region's ends)."""
        def one(v: np.ndarray, n: int) -> np.ndarray:
            k = np.clip(np.round(v / self.square), -1, n)
            return np.abs(v - k * self.square)

        return one(np.asarray(x, dtype=float), self.cols), one(np.asarray(y, dtype=float),
                                                               self.rows)

    def sharp(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The printed albedo (the target's own rule, module docstring)."""
        i, j = np.floor(x / self.square), np.floor(y / self.square)
        inside = (i >= -1) & (i <= self.cols - 1) & (j >= -1) & (j <= self.rows - 1)
        return np.where(inside & ((i + j) % 2 == 0), self.black, self.white)

    def evaluate(self, x: np.ndarray, y: np.ndarray, sx: np.ndarray, sy: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(a, da/dx, da/dy, da/dsx, da/dsy) at target-frame points (x, y) (N,) blurred by
        (sx, sy) (N,) metres along the board's axes; derivatives per metre."""
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        n = len(x)
        sx = np.broadcast_to(np.asarray(sx, dtype=float), (n,))
        sy = np.broadcast_to(np.asarray(sy, dtype=float), (n,))
        a = self.sharp(x, y)
        zero = np.zeros(n)
        ax, ay, asx, asy = zero.copy(), zero.copy(), zero.copy(), zero.copy()
        dx, dy = self.edge_distance(x, y)
        near = (dx < SATURATION_SIGMAS * sx) | (dy < SATURATION_SIGMAS * sy)
        if not near.any():
            return a, ax, ay, asx, asy
        xs, ys, sxs, sys_ = x[near], y[near], sx[near], sy[near]
        ex, cx, rx = self._axis(self.cols)
        ey, cy, ry = self._axis(self.rows)
        half = np.array([0.5, -0.5])
        r_x, r_xd, r_xs = _blurred_steps(xs, rx, half, sxs)
        r_y, r_yd, r_ys = _blurred_steps(ys, ry, half, sys_)
        q_x, q_xd, q_xs = _blurred_steps(xs, ex, cx, sxs)
        q_y, q_yd, q_ys = _blurred_steps(ys, ey, cy, sys_)
        contrast = 0.5 * (self.white - self.black)
        a[near] = self.white - contrast * (r_x * r_y + q_x * q_y)
        ax[near] = -contrast * (r_xd * r_y + q_xd * q_y)
        ay[near] = -contrast * (r_x * r_yd + q_x * q_yd)
        asx[near] = -contrast * (r_xs * r_y + q_xs * q_y)
        asy[near] = -contrast * (r_x * r_ys + q_x * q_ys)
        return a, ax, ay, asx, asy
