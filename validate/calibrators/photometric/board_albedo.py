"""A target's printed albedo, Gaussian-blurred, as a smooth function of the target frame.

The photometric calibrator differentiates the image of a board with respect to where each
pixel's ray meets the board; the printed pattern is a step function (black 0.04, white 0.80,
:mod:`omnisynth.render.targets.base`), whose derivative is zero almost everywhere. The model
therefore uses the albedo convolved with an isotropic Gaussian of ``sigma`` metres:

    a_sigma = a * G_sigma,    G_sigma(x, y) = exp(-(x^2 + y^2) / (2 sigma^2)) / (2 pi sigma^2)

sampled on a grid of ``sigma / SAMPLES_PER_SIGMA`` metres from the target's own sharp
``albedo_at`` (averaged over ``SUPERSAMPLE``^2 points per grid cell, so no edge is aliased)
and interpolated by Keys' cubic convolution (a = -1/2; a C1 interpolant),

    a(x, y) = sum_j sum_k W(fx - j) W(fy - k) A[ix + j, iy + k],   j, k in -1..2
    W(s) = (a + 2)|s|^3 - (a + 3)|s|^2 + 1            |s| <= 1
           a|s|^3 - 5a|s|^2 + 8a|s| - 4a              1 < |s| < 2

whose derivatives d a / dx and d a / dy (per metre) are the exact derivatives of the
interpolant (W' in place of W along the axis). Blurring in the board's frame leaves every
edge where it is (the blurred step crosses the mid-level exactly on the printed edge), so a
fit of the blurred model to the sharp image is unbiased for straight edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SAMPLES_PER_SIGMA = 6.0
SUPERSAMPLE = 4
PAD_SIGMAS = 4.0
"""The grid extends this many sigmas beyond the board (white there: albedo_at's outside)."""
MAX_GRID_SIDE = 6000
KEYS_A = -0.5


def keys_weights(f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """W(f - k) and W'(f - k) for k = -1, 0, 1, 2: (N, 4) each, f in [0, 1)."""
    a = KEYS_A
    s = f[:, None] - np.array([-1.0, 0.0, 1.0, 2.0])[None, :]
    t = np.abs(s)
    sign = np.sign(s)
    near = t <= 1.0
    w = np.where(near, (a + 2) * t**3 - (a + 3) * t**2 + 1,
                 a * t**3 - 5 * a * t**2 + 8 * a * t - 4 * a)
    dw = sign * np.where(near, 3 * (a + 2) * t**2 - 2 * (a + 3) * t,
                         3 * a * t**2 - 10 * a * t + 8 * a)
    return w, dw


@dataclass
class BlurredAlbedo:
    """The blurred albedo a_sigma over the target frame (module docstring)."""

    grid: np.ndarray  # (nx, ny) blurred albedo at (x_origin + i step, y_origin + j step)
    origin: tuple[float, float]  # metres
    step: float  # metres
    sigma: float  # metres
    bounds: tuple[float, float, float, float]  # the target's (x_min, x_max, y_min, y_max)

    @classmethod
    def of(cls, target: object, sigma: float) -> BlurredAlbedo:
        """Sample ``target.albedo_at`` over its ``bounds()`` padded by PAD_SIGMAS sigmas."""
        if not (np.isfinite(sigma) and sigma > 0):
            raise ValueError(f"blur sigma: must be > 0 metres, got {sigma}")
        x0, x1, y0, y1 = target.bounds()
        pad = PAD_SIGMAS * sigma
        step = max(sigma / SAMPLES_PER_SIGMA,
                   (max(x1 - x0, y1 - y0) + 2 * pad) / MAX_GRID_SIDE)
        xs = np.arange(x0 - pad, x1 + pad + step, step)
        ys = np.arange(y0 - pad, y1 + pad + step, step)
        offsets = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5
        grid = np.zeros((len(xs), len(ys)))
        for ox in offsets:
            for oy in offsets:
                xx, yy = np.meshgrid(xs + ox * step, ys + oy * step, indexing="ij")
                grid += target.albedo_at(xx, yy)
        grid /= SUPERSAMPLE**2
        # here, not at the top: scipy.ndimage takes 0.2 s to import, and every validate
        # imports this module (the registry), most without running the photometric fit
        from scipy.ndimage import gaussian_filter

        blurred = gaussian_filter(grid, sigma / step, mode="nearest")
        return cls(grid=blurred, origin=(float(xs[0]), float(ys[0])), step=float(step),
                   sigma=sigma, bounds=(x0, x1, y0, y1))

    def evaluate(self, x: np.ndarray, y: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(a, d a / dx, d a / dy) at target-frame points (per metre for the derivatives);
        points beyond the grid take its edge values."""
        nx, ny = self.grid.shape
        tx = np.clip((np.asarray(x) - self.origin[0]) / self.step, 1.0, nx - 3.0)
        ty = np.clip((np.asarray(y) - self.origin[1]) / self.step, 1.0, ny - 3.0)
        ix, iy = np.floor(tx).astype(int), np.floor(ty).astype(int)
        wx, dwx = keys_weights(tx - ix)
        wy, dwy = keys_weights(ty - iy)
        offsets = np.arange(-1, 3)
        patch = self.grid[(ix[:, None] + offsets)[:, :, None], (iy[:, None] + offsets)[:, None, :]]
        along_y = np.einsum("njk,nk->nj", patch, wy)
        value = np.einsum("nj,nj->n", along_y, wx)
        d_x = np.einsum("nj,nj->n", along_y, dwx) / self.step
        d_y = np.einsum("njk,nj,nk->n", patch, wx, dwy) / self.step
        return value, d_x, d_y

    def value(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return self.evaluate(np.ravel(x), np.ravel(y))[0].reshape(np.shape(x))
