"""What every target shares: the error type, the albedos, the texel rule and the printed sheet.

A target has two frames:

* its **target frame**, in which :meth:`object_points` are given: the frame of the tool that
  numbers its corners (OpenCV's for checkerboards and ChArUco, Kalibr's for the AprilGrid). The
  ground truth's ``T_cam_target`` is the pose of this frame. The board lies in z = 0.
* its **sheet frame**, the printed page as seen from its printed face: origin at the sheet's
  top-left corner, x right, y down, z into the sheet (the face looks towards sheet -z), metres.
  ``T_target_sheet`` maps it into the target frame.

The sheet is a bitmap of square texels of ``texel`` metres, looked up with nearest-neighbour
filtering; every length of the pattern (tag cell, corner square, ChArUco square and marker
cell, border) is a whole number of texels, so every black/white edge lies on a texel boundary
and the rendered pattern is exactly where :meth:`object_points` says.
"""

from __future__ import annotations

import math

import numpy as np

BLACK_ALBEDO = 0.04
WHITE_ALBEDO = 0.80
MAX_TEXELS_PER_FEATURE = 64
"""Most texels the smallest feature may be cut into to put every other length on a texel
boundary (the checkerboard's rule for its border); more means the lengths do not fit."""
MAX_SHEET_TEXELS = 16384
"""Largest sheet bitmap side in texels (Mitsuba holds the bitmap in memory, 4 bytes a texel)."""


class TargetError(ValueError):
    """A target specification is outside its allowed range; the message names the field."""


def whole_multiple(value: float, unit: float) -> bool:
    """True when ``value`` is a whole multiple of ``unit`` (to 1e-9 relative)."""
    ratio = value / unit
    return abs(ratio - round(ratio)) < 1e-9 * max(1.0, abs(ratio))


def texel_division(feature: float, feature_name: str, lengths: dict[str, float], where: str
                   ) -> int:
    """Smallest n <= MAX_TEXELS_PER_FEATURE such that every one of ``lengths`` (field name ->
    metres) is a whole number of texels of feature / n; TargetError naming the first length
    that fits no n. ``feature_name`` says what the feature is (``tag_size / 10``)."""
    for n in range(1, MAX_TEXELS_PER_FEATURE + 1):
        if all(whole_multiple(v, feature / n) for v in lengths.values()):
            return n
    for name, v in lengths.items():
        if not any(whole_multiple(v, feature / n) for n in range(1, MAX_TEXELS_PER_FEATURE + 1)):
            raise TargetError(f"{where}.{name}: {v:g} m is not a whole number of texels of "
                              f"{feature_name} / n = {feature:g} m / n for any n <= "
                              f"{MAX_TEXELS_PER_FEATURE} (every edge of the pattern must lie "
                              "on a texel boundary)")
    raise TargetError(f"{where}: the lengths {', '.join(lengths)} share no texel of "
                      f"{feature_name} / n = {feature:g} m / n for n <= "
                      f"{MAX_TEXELS_PER_FEATURE} (every edge of the pattern must lie on a "
                      "texel boundary)")


def finite_positive(value: float, where: str, unit: str = "metres") -> None:
    if not (math.isfinite(value) and value > 0):
        raise TargetError(f"{where}: must be > 0 {unit}, got {value}")


def finite_nonnegative(value: float, where: str) -> None:
    if not (math.isfinite(value) and value >= 0):
        raise TargetError(f"{where}: must be >= 0 metres, got {value}")


class SheetTarget:
    """Mixin for targets drawn as a sheet image (AprilGrid, ChArUco).

    A subclass provides ``sheet_image()`` (albedo, row 0 at the top of the printed face),
    ``texel`` (metres) and ``T_target_sheet`` (4x4); the rest follows.
    """

    texel: float

    def sheet_image(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def T_target_sheet(self) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def sheet_size(self) -> tuple[float, float]:
        """(width, height) of the printed sheet in metres."""
        rows, cols = self.sheet_shape
        return cols * self.texel, rows * self.texel

    @property
    def sheet_shape(self) -> tuple[int, int]:  # pragma: no cover - abstract
        raise NotImplementedError

    def face_normal(self) -> np.ndarray:
        """The printed face's outward normal in the target frame (sheet -z)."""
        return -self.T_target_sheet[:3, 2]

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the whole printed sheet in the target frame."""
        w, h = self.sheet_size
        corners = np.array([[0, 0, 0, 1], [w, 0, 0, 1], [w, h, 0, 1], [0, h, 0, 1.0]])
        xy = (corners @ self.T_target_sheet.T)[:, :2]
        return (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()),
                float(xy[:, 1].max()))

    def outline(self) -> np.ndarray:
        """The sheet's four corners (4, 3) in the target frame."""
        x0, x1, y0, y1 = self.bounds()
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    def texture(self) -> np.ndarray:
        """Albedo bitmap (rows, cols) laid out for a Mitsuba ``rectangle`` (local_to_target):
        the sheet image upside down."""
        return np.ascontiguousarray(self.sheet_image()[::-1], dtype=np.float32)

    def local_to_target(self) -> np.ndarray:
        """4x4 map from a Mitsuba ``rectangle``'s local frame to the target frame.

        Local (x, y) in [-1, 1]^2 -> sheet ((x + 1) W / 2, (1 - y) H / 2), local z -> sheet -z
        (the face towards local +z is the printed face), then ``T_target_sheet``.
        """
        w, h = self.sheet_size
        local_to_sheet = np.array([[w / 2, 0, 0, w / 2], [0, -h / 2, 0, h / 2], [0, 0, -1, 0],
                                   [0, 0, 0, 1.0]])
        return self.T_target_sheet @ local_to_sheet

    def albedo_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Printed albedo at target-frame points (z = 0): the texel of the sheet image there;
        white outside the sheet."""
        pts = np.stack([np.asarray(x, float), np.asarray(y, float), np.zeros(np.shape(x)),
                        np.ones(np.shape(x))], axis=-1)
        sheet = pts @ np.linalg.inv(self.T_target_sheet).T
        image = self.sheet_image()
        col = np.floor(sheet[..., 0] / self.texel).astype(int)
        row = np.floor(sheet[..., 1] / self.texel).astype(int)
        inside = (row >= 0) & (row < image.shape[0]) & (col >= 0) & (col < image.shape[1])
        return np.where(inside, image[row.clip(0, image.shape[0] - 1),
                                      col.clip(0, image.shape[1] - 1)], WHITE_ALBEDO)


def albedo(black: np.ndarray) -> np.ndarray:
    """Albedo image of a boolean 'black' mask."""
    return np.where(black, BLACK_ALBEDO, WHITE_ALBEDO).astype(np.float32)


def check_sheet_shape(shape: tuple[int, int], where: str) -> None:
    if max(shape) > MAX_SHEET_TEXELS:
        raise TargetError(f"{where}: the printed sheet would be {shape[1]}x{shape[0]} texels, "
                          f"more than {MAX_SHEET_TEXELS} a side (make the border or the "
                          "board smaller, or its lengths share a coarser texel)")
