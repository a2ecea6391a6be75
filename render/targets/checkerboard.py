"""The checkerboard: OpenCV's chessboard of inner corners.

A planar checkerboard in its own *target frame* (OpenCV's calibration convention): the origin
is the first inner corner, +x runs along a row of corners, +y down the columns, the board lies
in z = 0 and its printed face looks towards -z (a camera sees it from the -z side). Inner
corner (i, j) sits at (i * square, j * square, 0) metres and corners are listed row by row
(i fastest), as OpenCV's detectors list them.

The printed pattern is a bitmap with a whole number of texels per square and per border
width, looked up with nearest-neighbour filtering: every black/white edge lies exactly on a
texel boundary, so the rendered corners are where :meth:`Checkerboard.object_points` says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnisynth.render.targets.base import (
    BLACK_ALBEDO,
    MAX_TEXELS_PER_FEATURE,
    WHITE_ALBEDO,
    TargetError,
)

_MAX_TEXELS_PER_SQUARE = MAX_TEXELS_PER_FEATURE


@dataclass(frozen=True)
class Checkerboard:
    """A printed checkerboard.

    ==================  =====================================================================
    ``id``              name used in the ground truth
    ``inner_corners``   (columns, rows) of inner corners, each >= 2
    ``square_size``     edge of one square in metres (> 0)
    ``border``          white margin around the squares in metres (>= 0, a multiple of
                        square_size / n for some whole n <= 64)
    ==================  =====================================================================
    """

    id: str
    inner_corners: tuple[int, int]
    square_size: float
    border: float

    TYPE = "checkerboard"
    CORNER_NUMBERING = ("OpenCV findChessboardCorners: inner corner (i, j) is id j * columns + i, "
                        "row by row from the first inner corner")

    def __post_init__(self) -> None:
        where = f"targets.{self.id}"
        cols, rows = self.inner_corners
        if cols < 2 or rows < 2:
            raise TargetError(f"{where}.inner_corners: each count must be >= 2, got "
                              f"{list(self.inner_corners)}")
        if not (math.isfinite(self.square_size) and self.square_size > 0):
            raise TargetError(f"{where}.square_size: must be > 0 metres, got {self.square_size}")
        if not (math.isfinite(self.border) and self.border >= 0):
            raise TargetError(f"{where}.border: must be >= 0 metres, got {self.border}")
        self.texels_per_square  # noqa: B018 (validates the border)

    @property
    def texels_per_square(self) -> int:
        """Smallest n with the border a whole number of texels of size square_size / n."""
        ratio = self.border / self.square_size
        for n in range(1, _MAX_TEXELS_PER_SQUARE + 1):
            if abs(ratio * n - round(ratio * n)) < 1e-9:
                return n
        raise TargetError(
            f"targets.{self.id}.border: {self.border} m is not a multiple of square_size/n "
            f"for any n <= {_MAX_TEXELS_PER_SQUARE}"
        )

    @property
    def corner_count(self) -> int:
        return self.inner_corners[0] * self.inner_corners[1]

    def object_points(self) -> np.ndarray:
        """Inner corners (N, 3) in metres in the target frame, row by row."""
        cols, rows = self.inner_corners
        ii, jj = np.meshgrid(np.arange(cols), np.arange(rows))
        pts = np.stack([ii.ravel(), jj.ravel(), np.zeros(ii.size)], axis=-1)
        return pts * self.square_size

    def record(self) -> dict:
        """The target's fields as dataset.json's ``targets`` entry lists them."""
        return {"type": self.TYPE, "inner_corners": list(self.inner_corners),
                "square_size": self.square_size, "border": self.border}

    def face_normal(self) -> np.ndarray:
        """The printed face's outward normal in the target frame."""
        return np.array([0.0, 0.0, -1.0])

    def pattern_bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the squares (the border left out)."""
        cols, rows = self.inner_corners
        sq = self.square_size
        return -sq, cols * sq, -sq, rows * sq

    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the whole printed sheet in metres."""
        cols, rows = self.inner_corners
        sq, b = self.square_size, self.border
        return -sq - b, cols * sq + b, -sq - b, rows * sq + b

    def outline(self) -> np.ndarray:
        """The sheet's four corners (4, 3) in the target frame."""
        x0, x1, y0, y1 = self.bounds()
        return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])

    def albedo_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Printed albedo at target-frame points: square (i, j) = floor(x/sq), floor(y/sq) is
        black where i + j is even, white elsewhere and in the border."""
        cols, rows = self.inner_corners
        i = np.floor(np.asarray(x) / self.square_size)
        j = np.floor(np.asarray(y) / self.square_size)
        inside = (i >= -1) & (i <= cols - 1) & (j >= -1) & (j <= rows - 1)
        black = inside & ((i + j) % 2 == 0)
        return np.where(black, BLACK_ALBEDO, WHITE_ALBEDO)

    def texture(self) -> np.ndarray:
        """Albedo bitmap (rows, cols) laid out for a Mitsuba ``rectangle`` (see local_to_target).

        Texel row r, column c has its centre at x = x_min + (c + 1/2) t, y = y_max - (r + 1/2) t,
        t = square_size / texels_per_square.
        """
        x0, x1, y0, y1 = self.bounds()
        t = self.square_size / self.texels_per_square
        n_cols, n_rows = round((x1 - x0) / t), round((y1 - y0) / t)
        xc = x0 + (np.arange(n_cols) + 0.5) * t
        yc = y1 - (np.arange(n_rows) + 0.5) * t
        xx, yy = np.meshgrid(xc, yc)
        return self.albedo_at(xx, yy).astype(np.float32)

    def local_to_target(self) -> np.ndarray:
        """4x4 map from a Mitsuba ``rectangle``'s local frame to the target frame.

        The rectangle spans local [-1, 1]^2 at z = 0 with its (one-sided) face towards local +z,
        and puts texel (0, 0) at local (-1, -1). Local x -> target x, local y -> target -y,
        local z -> target -z: the face looks towards target -z, texel row 0 lies at y_max.
        """
        x0, x1, y0, y1 = self.bounds()
        hx, hy = (x1 - x0) / 2, (y1 - y0) / 2
        cx, cy = (x1 + x0) / 2, (y1 + y0) / 2
        return np.array([[hx, 0, 0, cx], [0, -hy, 0, cy], [0, 0, -1, 0], [0, 0, 0, 1.0]])
