"""Kalibr's AprilGrid: tag_rows x tag_cols AprilTags (36h11) with black corner squares.

Everything here follows Kalibr's own files (ethz-asl/kalibr; see docs/DESIGN.md, "Targets"):

* ``aslam_cv/aslam_cameras_april/src/GridCalibrationTargetAprilgrid.cpp`` (createGridPoints,
  computeObservation): the **target frame** has its origin at the outer bottom-left corner of
  tag 0, x to the right along a row of tags, y *up* the columns, as the printed sheet is seen
  from its face; z = x cross y points out of the printed face, towards the viewer. The printed
  face therefore looks towards **+z** here (unlike OpenCV's boards); ``T_cam_target`` is the
  pose of this frame, so a Kalibr user's target pose is ours.
* Points form a (2 tag_rows) x (2 tag_cols) grid, numbered row-major from the bottom-left:
  point id = r * (2 tag_cols) + c, at
  x = (c // 2)(1 + tag_spacing) tag_size + (c % 2) tag_size,
  y = (r // 2)(1 + tag_spacing) tag_size + (r % 2) tag_size, z = 0.
* Tag id = tag_cols * tag_row + tag_col, tag row 0 at the bottom. A tag's detector corners
  j = 0..3 are its bottom-left, bottom-right, top-right and top-left corners (target frame),
  point ids base, base + 1, base + 2 tag_cols + 1, base + 2 tag_cols with
  base = (tag // tag_cols) * 4 tag_cols + (tag % tag_cols) * 2.
* basalt (VladyslavUsenko/basalt ``src/calibration/aprilgrid.cpp``) uses the same geometry and
  corner order but numbers a point 4 * tag_id + j (:meth:`AprilGrid.basalt_ids`).
* ``aslam_offline_calibration/kalibr/python/kalibr_create_target_pdf`` (generateAprilTag): a
  tag is tag_size wide and 10 x 10 cells: the 6 x 6 code inside a black border of **2** cells
  (``borderBits=2``); cell (i, j) of the code is black where bit 6 i + j of the code is 0, and
  the code matrix is turned by 180 degrees (``np.rot90(codeMatrix, 2)``) before it is drawn,
  row 0 at the top. Black squares of side tag_spacing * tag_size touch every tag's four outer
  corners diagonally (``symmCorners``).

The codes come from OpenCV's own dictionary, never a table of ours:
``cv2.aruco.generateImageMarker(DICT_APRILTAG_36h11, id, 10 n, borderBits=2)`` turned by 180
degrees is Kalibr's printed tag (checked against Kalibr's t36h11 codes in
tests/render/targets/test_fiducial.py). OpenCV's detector (markerBorderBits = 2) returns a tag's
corners in its own order, OpenCV corner k = Kalibr corner ``OPENCV_TO_KALIBR[k]``.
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

FAMILIES = ("t36h11",)
"""Tag families of an AprilGrid: Kalibr's and basalt's detectors are fixed to 36h11."""
CELLS = 10
"""Cells along a tag's side: 6 code cells inside a 2-cell black border (Kalibr's blackBorder)."""
BORDER_BITS = 2
OPENCV_TO_KALIBR = (1, 0, 3, 2)
"""Kalibr corner index of OpenCV's detected corner k (the tag is printed turned by 180
degrees: OpenCV's first corner, its marker's top-left, is Kalibr's bottom-right). The map is
its own inverse."""


def tag_dictionary() -> cv2.aruco.Dictionary:
    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def kalibr_tag_image(tag_id: int, texels_per_cell: int) -> np.ndarray:
    """Kalibr's printed tag (black = True), row 0 at the top: OpenCV's 36h11 marker with a
    2-cell border, turned by 180 degrees."""
    side = CELLS * texels_per_cell
    marker = cv2.aruco.generateImageMarker(tag_dictionary(), tag_id, side,
                                           borderBits=BORDER_BITS)
    return np.rot90(marker == 0, 2)


@dataclass(frozen=True)
class AprilGrid(SheetTarget):
    """A printed Kalibr AprilGrid (Kalibr's and basalt's ``aprilgrid`` target).

    ==================  =====================================================================
    ``id``              name used in the ground truth
    ``tag_cols``        tags along x (Kalibr ``tagCols``, >= 3 as Kalibr requires)
    ``tag_rows``        tags along y (Kalibr ``tagRows``, >= 3)
    ``tag_size``        edge of a tag's outer black square, metres (``tagSize``)
    ``tag_spacing``     gap between tags as a fraction of tag_size, in (0, 1] (``tagSpacing``)
    ``border``          white margin beyond the corner squares, metres
    ``family``          ``"t36h11"`` (the only family Kalibr's detector reads)
    ==================  =====================================================================
    """

    id: str
    tag_cols: int
    tag_rows: int
    tag_size: float
    tag_spacing: float
    border: float = 0.0
    family: str = "t36h11"

    TYPE = "aprilgrid"
    CORNER_NUMBERING = (
        "Kalibr GridCalibrationTargetAprilgrid: point id = r * 2 tag_cols + c on the "
        "(2 tag_rows) x (2 tag_cols) grid of tag corners, r = 0 the bottom row, c = 0 the left "
        "column; tag id = tag_cols * tag_row + tag_col from the bottom-left; a tag's corners "
        "bottom-left, bottom-right, top-right, top-left; basalt_corner_ids[k] = 4 * tag_id + "
        "corner is basalt's id of point k")

    def __post_init__(self) -> None:
        where = f"targets.{self.id}"
        for name in ("tag_cols", "tag_rows"):
            if getattr(self, name) < 3:
                raise TargetError(f"{where}.{name}: must be an integer >= 3 (Kalibr's rule), "
                                  f"got {getattr(self, name)}")
        codes = tag_dictionary().bytesList.shape[0]
        if self.tag_count > codes:
            raise TargetError(f"{where}.tag_cols x tag_rows: {self.tag_cols} x {self.tag_rows} "
                              f"= {self.tag_count} tags, the t36h11 family has {codes} codes")
        if self.family not in FAMILIES:
            raise TargetError(f"{where}.family: must be one of {', '.join(FAMILIES)} (Kalibr's "
                              f"and basalt's detectors read 36h11 only), got {self.family!r}")
        finite_positive(self.tag_size, f"{where}.tag_size")
        if not (0.0 < self.tag_spacing <= 1.0):
            raise TargetError(f"{where}.tag_spacing: must be a ratio in (0, 1] of tag_size "
                              f"(Kalibr's tagSpacing), got {self.tag_spacing}")
        finite_nonnegative(self.border, f"{where}.border")
        self.texels_per_cell  # noqa: B018 (validates the lengths)
        check_sheet_shape(self.sheet_shape, where)

    # -- sizes ------------------------------------------------------------------------------

    @property
    def tag_count(self) -> int:
        return self.tag_cols * self.tag_rows

    @property
    def spacing(self) -> float:
        """The gap between tags and the corner squares' side, metres."""
        return self.tag_spacing * self.tag_size

    @property
    def cell(self) -> float:
        return self.tag_size / CELLS

    @property
    def texels_per_cell(self) -> int:
        """Smallest n with the gap and the border whole numbers of texels of cell / n."""
        return texel_division(self.cell, "a tag cell, tag_size / 10",
                              {"tag_spacing": self.spacing, "border": self.border},
                              f"targets.{self.id}")

    @property
    def texel(self) -> float:
        return self.cell / self.texels_per_cell

    def _texels(self, length: float) -> int:
        return round(length / self.texel)

    @property
    def margin(self) -> float:
        """From the sheet's edge to the tag grid: the border and a corner square."""
        return self.border + self.spacing

    @property
    def grid_size(self) -> tuple[float, float]:
        """(width, height) of the tags alone, metres."""
        return (self.tag_cols * self.tag_size + (self.tag_cols - 1) * self.spacing,
                self.tag_rows * self.tag_size + (self.tag_rows - 1) * self.spacing)

    @property
    def sheet_shape(self) -> tuple[int, int]:
        gw, gh = self.grid_size
        m = self._texels(self.margin)
        return self._texels(gh) + 2 * m, self._texels(gw) + 2 * m

    @property
    def T_target_sheet(self) -> np.ndarray:
        """Sheet (top-left, y down, z into the sheet) -> Kalibr's frame (bottom-left of tag 0,
        y up, z out of the face): x_k = x_s - m, y_k = H - m - y_s, z_k = -z_s."""
        m = self.margin
        h = self.sheet_shape[0] * self.texel
        return np.array([[1.0, 0, 0, -m], [0, -1.0, 0, h - m], [0, 0, -1.0, 0], [0, 0, 0, 1.0]])

    # -- corners ----------------------------------------------------------------------------

    @property
    def corner_count(self) -> int:
        return 4 * self.tag_count

    def object_points(self) -> np.ndarray:
        """Kalibr's points (N, 3), metres, in Kalibr's target frame, row i = point id i
        (createGridPoints in GridCalibrationTargetAprilgrid.cpp)."""
        cols = 2 * self.tag_cols
        ids = np.arange(self.corner_count)
        r, c = ids // cols, ids % cols
        size, spacing = self.tag_size, self.tag_spacing
        # Kalibr's expression, in its order: (c / 2) * (1 + tagSpacing) * tagSize + ...
        x = (c // 2) * (1.0 + spacing) * size + (c % 2) * size
        y = (r // 2) * (1.0 + spacing) * size + (r % 2) * size
        return np.stack([x, y, np.zeros_like(x)], axis=1).astype(np.float64)

    def tag_corner_ids(self, tag_id: int) -> np.ndarray:
        """Point ids of tag ``tag_id``'s corners in Kalibr's order j = 0..3 (bottom-left,
        bottom-right, top-right, top-left; computeObservation's pIdx)."""
        cols = 2 * self.tag_cols
        base = (tag_id // self.tag_cols) * cols * 2 + (tag_id % self.tag_cols) * 2
        return np.array([base, base + 1, base + cols + 1, base + cols])

    def basalt_ids(self) -> np.ndarray:
        """basalt's corner id of each point (N,): 4 * tag_id + j, j the corner in Kalibr's
        order (basalt's aprilgrid.cpp: corner_id = (tag_id << 2) + i)."""
        out = np.empty(self.corner_count, dtype=int)
        for tag in range(self.tag_count):
            out[self.tag_corner_ids(tag)] = 4 * tag + np.arange(4)
        return out

    def record(self) -> dict:
        """The target's fields as dataset.json's ``targets`` entry lists them."""
        return {"type": self.TYPE, "tag_cols": self.tag_cols, "tag_rows": self.tag_rows,
                "tag_size": self.tag_size, "tag_spacing": self.tag_spacing,
                "border": self.border, "family": self.family,
                "corner_numbering": self.CORNER_NUMBERING,
                "basalt_corner_ids": self.basalt_ids().tolist()}

    # -- pattern ----------------------------------------------------------------------------

    def pattern_bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the tags and corner squares (border left out)."""
        gw, gh = self.grid_size
        s = self.spacing
        return -s, gw + s, -s, gh + s

    def tag_origins_texels(self) -> dict[int, tuple[int, int]]:
        """Sheet texel (row, col) of each tag's top-left texel."""
        m = self._texels(self.margin)
        rows = self.sheet_shape[0]
        step = self._texels(self.tag_size + self.spacing)
        side = self._texels(self.tag_size)
        out = {}
        for tag in range(self.tag_count):
            row, col = divmod(tag, self.tag_cols)
            bottom = rows - m - row * step  # texel row just below the tag
            out[tag] = (bottom - side, m + col * step)
        return out

    def sheet_image(self) -> np.ndarray:
        """Albedo (rows, cols), row 0 at the top of the printed face, as Kalibr prints it."""
        black = np.zeros(self.sheet_shape, dtype=bool)
        n = self.texels_per_cell
        side = self._texels(self.tag_size)
        s = self._texels(self.spacing)
        for tag, (r0, c0) in self.tag_origins_texels().items():
            black[r0:r0 + side, c0:c0 + side] = kalibr_tag_image(tag, n)
            for dr, dc in ((-s, -s), (-s, side), (side, side), (side, -s)):
                black[r0 + dr:r0 + dr + s, c0 + dc:c0 + dc + s] = True
        return albedo(black)
