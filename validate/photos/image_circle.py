"""The image circle of a fisheye: the disc of the sensor the lens lights.

Found from the images themselves (:func:`find_image_circle`): the per-pixel maximum M over the
images (the disc is lit in some image everywhere; outside it the sensor sees nothing in any),
thresholded at 10 % of the way from the dark level (the median of M in the four corner
patches) to the lit level (the median of M in the central quarter); the largest connected lit
region's outer contour's pixels, those not on the image's own border, are fitted with a circle
by linear least squares (Kasa: x^2 + y^2 + a x + b y + c = 0, centre (-a/2, -b/2), radius
sqrt(a^2/4 + b^2/4 - c)). An image lit to its corners (a lens whose circle covers the sensor)
has no circle: the mask is the whole image.

Or read from a mask image (``--mask FILE``): non-zero pixels are inside.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from omnisynth.validate.errors import ValidationError

CORNER_PATCH = 0.05
"""Side of the corner patches that give the dark level, as a fraction of the image's."""
MIN_CONTRAST = 20
"""Lit minus dark level (8-bit) below which no circle is looked for (a uniformly lit image)."""
LIT_TO_CORNERS = 0.97
"""Share of lit pixels above which the image has no dark rim: no circle."""
LIT_THRESHOLD = 0.1
"""Where between the dark and the lit level the rim is put. A lens's fall-off at the rim is
soft and need not be even: on BoofCV's 200-degree images the circle fitted at 0.1 is
(321.9, 318.8) px, radius 319.2, at 0.5 (331.9, 316.5), radius 303.5, because one side's rim
is dim; the circle is where the lens lights the sensor at all, so the low level."""
INSET_PX = 2.0
"""The mask ends this far inside the fitted circle (the rim's JPEG ringing and fall-off)."""


@dataclass(frozen=True)
class ImageCircle:
    """``mask`` (H, W) bool, the pixels inside; ``centre`` (x, y) and ``radius`` in OpenCV
    pixels (None without a circle); ``method`` says how it was found."""

    mask: np.ndarray
    centre: tuple[float, float] | None
    radius: float | None
    method: str

    def record(self) -> dict:
        """The circle as report.json gives it."""
        return {"method": self.method,
                "centre_px": None if self.centre is None else list(self.centre),
                "radius_px": self.radius, "inside_fraction": float(self.mask.mean())}

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) True for OpenCV pixels (N, 2) inside the mask (nearest pixel)."""
        h, w = self.mask.shape
        ij = np.rint(points).astype(int)
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        out = np.zeros(len(points), bool)
        out[ok] = self.mask[ij[ok, 1], ij[ok, 0]]
        return out


def whole_image(width: int, height: int, method: str) -> ImageCircle:
    return ImageCircle(np.ones((height, width), bool), None, None, method)


def fit_circle(points: np.ndarray) -> tuple[float, float, float]:
    """Kasa's least-squares circle (centre x, centre y, radius) through points (N, 2)."""
    x, y = points[:, 0], points[:, 1]
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    coef, *_ = np.linalg.lstsq(a, -(x * x + y * y), rcond=None)
    cx, cy = -coef[0] / 2, -coef[1] / 2
    return float(cx), float(cy), float(np.sqrt(max(cx * cx + cy * cy - coef[2], 0.0)))


def find_image_circle(grays: list[np.ndarray]) -> ImageCircle:
    """The image circle found from 8-bit grey images of one size (module docstring)."""
    peak = np.max(np.stack(grays), axis=0)
    h, w = peak.shape
    ph, pw = max(1, int(CORNER_PATCH * h)), max(1, int(CORNER_PATCH * w))
    corners = np.concatenate([peak[:ph, :pw].ravel(), peak[:ph, -pw:].ravel(),
                              peak[-ph:, :pw].ravel(), peak[-ph:, -pw:].ravel()])
    dark = float(np.median(corners))
    lit = float(np.median(peak[h // 4: 3 * h // 4, w // 4: 3 * w // 4]))
    if lit - dark < MIN_CONTRAST:
        return whole_image(w, h, "none: the images are lit to their corners")
    binary = (peak > dark + LIT_THRESHOLD * (lit - dark)).astype(np.uint8)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if count < 2:
        return whole_image(w, h, "none: no lit region")
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = (labels == largest).astype(np.uint8)
    if region.mean() > LIT_TO_CORNERS:
        return whole_image(w, h, "none: the images are lit to their corners")
    # the region's outer contour only: the outlines of dark holes inside the disc (a black
    # square, a shadow) are not its rim
    contours, _ = cv2.findContours(region, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    rim = max(contours, key=len).reshape(-1, 2)
    xs, ys = rim[:, 0], rim[:, 1]
    inner = (xs > 1) & (xs < w - 2) & (ys > 1) & (ys < h - 2)
    if inner.sum() < 20:
        return whole_image(w, h, "none: no dark rim to fit a circle to")
    cx, cy, r = fit_circle(np.stack([xs[inner], ys[inner]], axis=1).astype(float))
    yy, xx = np.mgrid[0:h, 0:w]
    mask = (xx - cx) ** 2 + (yy - cy) ** 2 <= (r - INSET_PX) ** 2
    return ImageCircle(mask, (cx, cy), r, f"found from {len(grays)} images (rim fitted by a "
                                          f"circle, {INSET_PX:g} px inset)")


def read_mask(path: Path, width: int, height: int) -> ImageCircle:
    """A mask image (non-zero inside) of the images' size, or ValidationError."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) if path.is_file() else None
    if image is None:
        raise ValidationError(f"--mask {path}: not a readable image")
    if image.shape != (height, width):
        raise ValidationError(f"--mask {path}: {image.shape[1]}x{image.shape[0]}, the images "
                              f"are {width}x{height}")
    mask = image > 0
    if not mask.any():
        raise ValidationError(f"--mask {path}: no pixel is inside (all zero)")
    return ImageCircle(mask, None, None, f"from {path.name}")
