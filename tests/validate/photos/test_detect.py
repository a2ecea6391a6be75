"""Corners without a truth: the printed board's order from any order a detector lists them in,
square boards (whose transposes OpenCV returns) included."""

import cv2
import numpy as np
import pytest

from omnisynth.validate.photos.detect import canonical_order, orderings


def _board_image(cols: int, rows: int, angle_deg: float, square: float = 24.0):
    """A synthetic board (inner corners cols x rows) rotated by angle about the image centre:
    the image and its corners (N, 2) in the printed order (square (0, 0) black)."""
    size = int(square * (max(cols, rows) + 4) * 1.5)
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    rot = np.array([[c, -s], [s, c]])
    centre = np.array([size / 2, size / 2])

    def to_image(ij: np.ndarray) -> np.ndarray:
        return (ij - [(cols - 1) / 2, (rows - 1) / 2]) * square @ rot.T + centre

    image = np.full((size, size), 230, np.uint8)
    for j in range(-1, rows):
        for i in range(-1, cols):
            if (i + j) % 2 == 0:  # render/targets/checkerboard.py: i + j even is black
                quad = to_image(np.array([[i, j], [i + 1, j], [i + 1, j + 1], [i, j + 1]],
                                         float))
                cv2.fillConvexPoly(image, np.rint(quad * 16).astype(np.int32), 25,
                                   lineType=cv2.LINE_AA, shift=4)
    jj, ii = np.mgrid[0:rows, 0:cols]
    return image, to_image(np.stack([ii.ravel(), jj.ravel()], axis=1).astype(float))


@pytest.mark.parametrize("angle", [0, 30, 60, 130, 210, 250, 300])
@pytest.mark.parametrize(("cols", "rows"), [(7, 7), (8, 6), (4, 6)])
def test_every_listed_order_gives_the_printed_one(cols, rows, angle):
    image, printed = _board_image(cols, rows, angle)
    symmetric = (cols + rows) % 2 == 0  # a half turn maps the pattern onto itself
    for perm in orderings(cols, rows):
        listed = printed[perm]
        got = canonical_order(listed, image, cols, rows)
        half_turn = printed[::-1]
        if symmetric:
            assert np.allclose(got, printed) or np.allclose(got, half_turn), perm
        else:
            assert np.allclose(got, printed), perm


def test_a_square_grid_has_eight_orders_a_rectangle_four():
    assert len(orderings(5, 5)) == 8 and len(orderings(6, 4)) == 4
    assert len({tuple(p) for p in orderings(5, 5)}) == 8
