"""OpenCV finds the rendered corners where the ground truth says they are."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from omnisynth.render.response import apply_response
from omnisynth.render.scene import build_frames
from omnisynth.render.spec_types import Response
from omnisynth.validate.detection.checkerboard import grid_orderings, order_against_truth
from omnisynth.validate.detection.registry import detect_view
from tests.conftest import with_render

# The bound: 0.25 px on every corner of every view where the detector finds the board.
# At 256 spp and without sensor noise the Monte Carlo noise of a corner is below the detectors'
# floor (DESIGN.md: 0.05-0.1 px); at 32 spp it adds about 0.1 px to the worst corner.
BOUND_PX = 0.25
VIEWS = 10


@pytest.mark.slow
def test_classic_detector_finds_analytic_corners(mitsuba_llvm, calib_spec):
    from omnisynth.render.frame_renderer import FrameRenderer

    spec = with_render(calib_spec, spp=256)
    renderer = FrameRenderer(spec)
    board = spec.targets[0].board
    cols, rows = board.inner_corners
    found = 0
    for frame in build_frames(spec)[:VIEWS]:
        layers = renderer.render(frame)
        rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
        gray = cv2.cvtColor(apply_response(rgb, Response(), np.random.default_rng(0)),
                            cv2.COLOR_RGB2GRAY)
        truth = frame.targets[0].corners_px
        detection = detect_view(gray, truth, cols, rows, "classic")
        if detection.found:
            found += 1
            assert detection.error_max_px < BOUND_PX, frame.id
    assert found >= VIEWS - 2


def test_order_is_resolved_for_every_grid_ordering():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 500, size=(8 * 6, 2))
    for perm in grid_orderings(8, 6):
        detected = truth[perm]  # a detector listing the grid in another order
        assert np.array_equal(order_against_truth(detected, truth, 8, 6), truth)


def test_a_misplaced_corner_is_flagged_with_its_triples():
    from omnisynth.validate.detection.checkerboard import grid_is_consistent, inconsistent_corners

    ii, jj = np.meshgrid(np.arange(6), np.arange(4))
    grid = np.stack([20.0 * ii.ravel() + 100, 20.0 * jj.ravel() + 50], axis=1)
    assert grid_is_consistent(grid, 6, 4)
    grid[23] += [-8.0, 3.0]  # the last corner, 0.4 of a square off (a detector's slip)
    bad = inconsistent_corners(grid, 6, 4)
    assert bad[23] and not grid_is_consistent(grid, 6, 4)
    assert bad.sum() <= 5 and not bad[0]  # its row and column triples only
