"""OpenCV's ChArUco board: a chessboard whose white squares hold ArUco markers.

Everything follows OpenCV's own code (opencv/opencv ``modules/objdetect/src/aruco/
aruco_board.cpp``, CharucoBoardImpl; docs/DESIGN.md, "Targets"), and the board is built from
an OpenCV ``cv2.aruco.CharucoBoard`` so that marker ids and placement are OpenCV's:

* **target frame** = OpenCV's board frame: origin at the outer top-left corner of square
  (0, 0), x to the right along a row of squares, y *down* the columns, as the printed board is
  seen from its face, z = 0 on the board and z = x cross y into the board: the printed face
  looks towards **-z** (as for the checkerboard).
* ChArUco corner id = y (squares_x - 1) + x for the inner chessboard corner at
  ((x + 1) square_size, (y + 1) square_size, 0), row-major from the top-left: OpenCV's
  ``getChessboardCorners()``, whose index is the ``charucoIds`` of ``CharucoDetector``.
* Markers sit on the squares OpenCV gives them (``getObjPoints()``, ids ``getIds()``): by
  default square (0, 0) is black; ``legacy`` (``setLegacyPattern(True)``, OpenCV before
  4.6.0) puts a marker there when squares_y is even. A marker is marker_size wide, centred in
  its square, and drawn with a 1-cell black border (``generateImage``'s borderBits = 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from omnisynth.render.targets.base import (
    SheetTarget,
    TargetError,
    albedo,
    check_sheet_shape,
    finite_nonnegative,
    finite_positive,
    texel_division,
)

MARKER_BORDER_BITS = 1
"""Border of a ChArUco marker in cells (CharucoBoard.generateImage's default, and the default
markerBorderBits of OpenCV's detector)."""


def dictionary_names() -> list[str]:
    """The predefined dictionaries of cv2.aruco by name (DICT_4X4_50, DICT_APRILTAG_36h11...)."""
    return sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_")
                  and isinstance(getattr(cv2.aruco, n), int))


def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


@dataclass(frozen=True)
class Charuco(SheetTarget):
    """A printed ChArUco board (OpenCV's ``cv2.aruco.CharucoBoard``).

    ==================  =====================================================================
    ``id``              name used in the ground truth
    ``squares``         (squares_x, squares_y) of the chessboard, each >= 2
    ``square_size``     edge of a chessboard square, metres (OpenCV squareLength)
    ``marker_size``     edge of a marker including its black border, metres, < square_size
                        (OpenCV markerLength)
    ``dictionary``      a cv2.aruco predefined dictionary name ("DICT_4X4_50", ...)
    ``legacy``          OpenCV's legacy pattern (a marker on square (0, 0) for even squares_y)
    ``border``          white margin around the squares, metres
    ==================  =====================================================================
    """

    id: str
    squares: tuple[int, int]
    square_size: float
    marker_size: float
    dictionary: str
    legacy: bool = False
    border: float = 0.0

    TYPE = "charuco"
    CORNER_NUMBERING = (
        "OpenCV CharucoBoard: corner id = y * (squares_x - 1) + x for the inner chessboard "
        "corner ((x + 1) square_size, (y + 1) square_size), row by row from the top-left "
        "(getChessboardCorners; CharucoDetector's charucoIds)")

    def __post_init__(self) -> None:
        where = f"targets.{self.id}"
        sx, sy = self.squares
        if sx < 2 or sy < 2:
            raise TargetError(f"{where}.squares: each count must be >= 2, got "
                              f"{list(self.squares)}")
        finite_positive(self.square_size, f"{where}.square_size")
        finite_positive(self.marker_size, f"{where}.marker_size")
        if not self.marker_size < self.square_size:
            raise TargetError(f"{where}.marker_size: must be < square_size "
                              f"({self.square_size} m), got {self.marker_size}")
        if self.dictionary not in dictionary_names():
            raise TargetError(f"{where}.dictionary: {self.dictionary!r} is not a cv2.aruco "
                              f"predefined dictionary; known: {', '.join(dictionary_names())}")
        codes = get_dictionary(self.dictionary).bytesList.shape[0]
        if self.marker_count > codes:
            raise TargetError(f"{where}.squares: a {sx} x {sy} board holds "
                              f"{self.marker_count} markers, {self.dictionary} has {codes}")
        finite_nonnegative(self.border, f"{where}.border")
        self.texels_per_cell  # noqa: B018 (validates the lengths)
        check_sheet_shape(self.sheet_shape, where)

    # -- OpenCV's board ---------------------------------------------------------------------

    @property
    def marker_count(self) -> int:
        """Markers on the board: every other square, floor(squares_x squares_y / 2)."""
        return self.squares[0] * self.squares[1] // 2

    def opencv_board(self) -> cv2.aruco.CharucoBoard:
        board = cv2.aruco.CharucoBoard(tuple(self.squares), self.square_size, self.marker_size,
                                       get_dictionary(self.dictionary))
        board.setLegacyPattern(bool(self.legacy))
        return board

    @property
    def marker_cells(self) -> int:
        """Cells along a marker's side: the code and a 1-cell border on each side."""
        return get_dictionary(self.dictionary).markerSize + 2 * MARKER_BORDER_BITS

    @property
    def cell(self) -> float:
        return self.marker_size / self.marker_cells

    @property
    def texels_per_cell(self) -> int:
        """Smallest n with the square, the margin around a marker and the border whole
        numbers of texels of cell / n."""
        return texel_division(
            self.cell, f"a marker cell, marker_size / {self.marker_cells}",
            {"square_size": self.square_size,
                        "marker_size (through the margin (square_size - marker_size) / 2)":
                            (self.square_size - self.marker_size) / 2,
                        "border": self.border}, f"targets.{self.id}")

    @property
    def texel(self) -> float:
        return self.cell / self.texels_per_cell

    def _texels(self, length: float) -> int:
        return round(length / self.texel)

    @property
    def sheet_shape(self) -> tuple[int, int]:
        sx, sy = self.squares
        b, sq = self._texels(self.border), self._texels(self.square_size)
        return sy * sq + 2 * b, sx * sq + 2 * b

    @property
    def T_target_sheet(self) -> np.ndarray:
        """Sheet -> OpenCV's board frame: the same axes, shifted by the border."""
        out = np.eye(4)
        out[:2, 3] = -self.border
        return out

    # -- corners ----------------------------------------------------------------------------

    @property
    def corner_count(self) -> int:
        return (self.squares[0] - 1) * (self.squares[1] - 1)

    def object_points(self) -> np.ndarray:
        """OpenCV's chessboard corners (N, 3), metres, row i = ChArUco id i (float64; OpenCV
        keeps them as float32)."""
        sx, sy = self.squares
        yy, xx = np.divmod(np.arange(self.corner_count), sx - 1)
        return np.stack([(xx + 1) * self.square_size, (yy + 1) * self.square_size,
                         np.zeros(self.corner_count)], axis=1)

    def record(self) -> dict:
        """The target's fields as dataset.json's ``targets`` entry lists them."""
        return {"type": self.TYPE, "squares": list(self.squares),
                "square_size": self.square_size, "marker_size": self.marker_size,
                "dictionary": self.dictionary, "legacy": bool(self.legacy),
                "border": self.border, "corner_numbering": self.CORNER_NUMBERING}

    # -- pattern ----------------------------------------------------------------------------

    def pattern_bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the squares (the border left out)."""
        sx, sy = self.squares
        return 0.0, sx * self.square_size, 0.0, sy * self.square_size

    def markers(self) -> list[tuple[int, int, int]]:
        """(marker id, square column, square row) of every marker, from OpenCV's board."""
        board = self.opencv_board()
        out = []
        for marker_id, corners in zip(board.getIds().ravel(), board.getObjPoints(),
                                      strict=True):
            top_left = np.asarray(corners, dtype=np.float64).reshape(-1, 3)[0]
            col, row = (int(np.floor(v / self.square_size)) for v in top_left[:2])
            out.append((int(marker_id), col, row))
        return out

    def sheet_image(self) -> np.ndarray:
        """Albedo (rows, cols), row 0 at the top of the printed face: black squares where
        OpenCV puts no marker, OpenCV's markers centred in the others."""
        sx, sy = self.squares
        b, sq = self._texels(self.border), self._texels(self.square_size)
        margin = self._texels((self.square_size - self.marker_size) / 2)
        side = self.marker_cells * self.texels_per_cell
        black = np.zeros(self.sheet_shape, dtype=bool)
        holds = np.zeros((sy, sx), dtype=bool)
        dictionary = get_dictionary(self.dictionary)
        for marker_id, col, row in self.markers():
            holds[row, col] = True
            r0, c0 = b + row * sq + margin, b + col * sq + margin
            marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side,
                                                   borderBits=MARKER_BORDER_BITS)
            black[r0:r0 + side, c0:c0 + side] = marker == 0
        for row in range(sy):
            for col in range(sx):
                if not holds[row, col]:
                    black[b + row * sq:b + (row + 1) * sq, b + col * sq:b + (col + 1) * sq] = True
        return albedo(black)
