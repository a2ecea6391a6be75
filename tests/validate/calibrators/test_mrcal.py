"""mrcal as calibrator (validate/calibrators/mrcal.py, validate/models/mrcal_bridge.py and
mrcal_tool.py).

The tests that run mrcal skip where Debian's /usr/bin/python3 lacks it (``apt-get install -y
mrcal python3-mrcal``; scripts/setup.sh installs it as root, so CI has it). The grid layout, the
focal seed and the "unavailable" path need no mrcal.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.targets import AprilGrid, Charuco, Checkerboard
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.calibrators.mrcal import (
    SPLINED_LENSMODEL,
    board_layout,
    focal_estimate,
)
from omnisynth.validate.metrics.compare import pose_errors, projection_difference
from omnisynth.validate.metrics.entry import seen_difference
from omnisynth.validate.models import mrcal_bridge
from omnisynth.validate.models.mrcal_bridge import INSTALL_COMMAND, MrcalCamera
from omnisynth.validate.records import View
from tests.synthetic import synthetic_views

needs_mrcal = pytest.mark.skipif(
    mrcal_bridge.unavailable_reason() is not None,
    reason=f"{mrcal_bridge.unavailable_reason()}")

PINHOLE = UnifiedCamera(width=640, height=480, fu=300.0, fv=302.0, u0=321.5, v0=238.2, xi=0.0,
                        k1=-0.05, k2=0.01, p1=2e-4, p2=-1e-4)
"""A pinhole with OpenCV's radial-tangential distortion: exactly an OPENCV8 model (k3..k6 = 0)."""
STEREOGRAPHIC = UnifiedCamera(width=640, height=480, fu=400.0, fv=400.0, u0=321.5, v0=238.5,
                              xi=1.0)
"""The unified model with xi = 1 is the stereographic projection r = fu tan(theta / 2), i.e.
mrcal's LENSMODEL_STEREOGRAPHIC with f = fu / 2 and no spline correction."""


def _views_of(points: np.ndarray, keep: slice = slice(None)) -> list[View]:
    return [View("v0", points[keep], np.zeros((len(points[keep]), 2)))]


def test_a_checkerboard_is_one_grid_of_its_square():
    board = Checkerboard(id="b", inner_corners=(8, 6), square_size=0.05, border=0.05)
    layout = board_layout(_views_of(board.object_points()))
    assert (layout.width_n, layout.height_n, len(layout.origins)) == (8, 6, 1)
    assert layout.spacing == pytest.approx(0.05, abs=1e-9)
    sub, rows, cols = layout.cell(board.object_points())
    assert np.all(sub == 0)
    assert np.array_equal(rows * 8 + cols, np.arange(48))  # mrcal's row-major order is ours


def test_an_aprilgrid_is_four_interleaved_grids_of_its_pitch():
    grid = AprilGrid(id="g", tag_cols=6, tag_rows=5, tag_size=0.04, tag_spacing=0.3)
    points = grid.object_points()
    layout = board_layout(_views_of(points))
    assert (layout.width_n, layout.height_n, len(layout.origins)) == (6, 5, 4)
    assert layout.spacing == pytest.approx(0.04 * 1.3, abs=1e-9)
    sub, rows, cols = layout.cell(points)
    assert np.all(sub >= 0) and np.bincount(sub).tolist() == [30, 30, 30, 30]
    # each point sits at its sub-grid's origin plus (col, row) times the pitch
    origins = np.array(layout.origins)[sub]
    expected = origins + np.column_stack([cols, rows]) * layout.spacing
    assert np.allclose(points[:, :2], expected, atol=1e-9)


def test_a_charuco_board_is_one_grid_offset_by_a_square():
    board = Charuco(id="c", squares=(7, 5), square_size=0.06, marker_size=0.04,
                    dictionary="DICT_4X4_50", border=0.03)
    points = board.object_points()
    layout = board_layout(_views_of(points, slice(3, None)))  # a subset still names the lines
    assert (layout.width_n, layout.height_n, len(layout.origins)) == (6, 4, 1)
    assert layout.origins[0] == pytest.approx((0.06, 0.06), abs=1e-9)


def test_irregular_object_points_are_refused_by_name():
    points = np.array([[0, 0, 0], [0.1, 0, 0], [0.25, 0, 0], [0, 0.1, 0]], dtype=float)
    with pytest.raises(ValueError, match="x values are not evenly spaced"):
        board_layout(_views_of(points))
    views = [View(f"v{k}", points, np.zeros((4, 2))) for k in range(3)]
    result = backends.run("mrcal-splined", CalibrationInput(views, 640, 480))
    assert result.status == "failed" and "regular grid" in result.reason


def test_the_focal_seed_finds_a_stereographic_lens():
    views, _ = synthetic_views(12, camera=STEREOGRAPHIC)
    # the truth's stereographic focal is fu / 2 = 200 px; the scan's grid steps by
    # 60 ** (1 / 63) - 1 = 6.7 %, so the estimate is within one step of it
    assert focal_estimate(views, 640, 480) == pytest.approx(200.0, rel=0.067)


def test_without_mrcal_the_calibrator_fails_with_the_install_command(monkeypatch):
    # the venv's interpreter has no mrcal (include-system-site-packages = false)
    monkeypatch.setenv("OMNISYNTH_MRCAL_PYTHON", sys.executable)
    views, _ = synthetic_views(4, camera=PINHOLE)
    for name in ("mrcal-opencv8", "mrcal-splined"):
        result = backends.run(name, CalibrationInput(views, 640, 480))
        assert result.status == "failed"
        assert "mrcal is unavailable" in result.reason and INSTALL_COMMAND in result.reason


@needs_mrcal
@pytest.mark.slow
def test_mrcal_opencv8_recovers_a_pinhole_from_exact_corners():
    views, truth_poses = synthetic_views(12, camera=PINHOLE)
    result = backends.run("mrcal-opencv8", CalibrationInput(views, 640, 480))
    assert result.status == "ok", result.reason
    diff = projection_difference(result.camera, PINHOLE)
    # measured 1.3e-4 px where corners were seen (2.9e-3 over the whole image, extrapolated):
    # the limit leaves a factor of 8 for mrcal's solver tolerance and regularisation
    assert seen_difference(result, diff, views)["mean"] < 1e-3
    assert diff["uncovered_fraction"] == 0.0
    rotations = [p["rotation_deg"] for p in pose_errors(result.poses, truth_poses).values()]
    assert len(rotations) == len(views) and max(rotations) < 1e-3
    sigma = result.uncertainty.sigma_px()
    assert result.uncertainty.covariance.shape == (len(sigma), 2, 2)
    assert np.all(np.isfinite(sigma)) and np.all(sigma >= 0) and sigma.max() < 0.01


@needs_mrcal
@pytest.mark.slow
def test_mrcal_splined_recovers_a_stereographic_lens_and_lifts_through_mrcal():
    views, truth_poses = synthetic_views(15, camera=STEREOGRAPHIC)
    result = backends.run("mrcal-splined", CalibrationInput(views, 640, 480))
    assert result.status == "ok", result.reason
    camera = result.camera
    assert isinstance(camera, MrcalCamera) and camera.lensmodel == SPLINED_LENSMODEL
    assert "fov_x_deg=240" in camera.lensmodel  # wide enough for 220 degrees and more
    # the stereographic core is exact (f = fu / 2) and the spline stays at zero: measured
    # 4.5e-5 px over the seen pixels; the limit leaves a factor of 20
    assert camera.core["fx"] == pytest.approx(200.0, rel=1e-4)
    diff = projection_difference(camera, STEREOGRAPHIC)
    assert seen_difference(result, diff, views)["mean"] < 1e-3
    rotations = [p["rotation_deg"] for p in pose_errors(result.poses, truth_poses).values()]
    assert max(rotations) < 1e-3
    # lift then project through mrcal returns the pixel (the helper's 0.01 px round trip)
    pixels = diff["_pixels"][::50]
    rays, lifted = camera.unproject(pixels)
    back, projected = camera.project(rays)
    assert lifted.all() and projected.all()
    assert np.max(np.linalg.norm(back - pixels, axis=1)) < 0.01
    assert np.allclose(np.linalg.norm(rays, axis=1), 1.0)


@needs_mrcal
@pytest.mark.slow
def test_a_focal_seed_too_short_is_tried_again_on_a_real_200_degree_lens(monkeypatch):
    """BoofCV's photographs, corners as ``omnisynth calibrate`` finds them (classic, in the
    printed board's order). Whether mrcal-calibrate-cameras solves LENSMODEL_OPENCV8 from the
    stereographic focal estimate (152 px) depends on the corners' last hundredths of a pixel
    (with the refinement of commit 561979d: RMS 218 px from it, 3.01 px from 1.3 x, solved
    from 1.7 x; with today's, corners within 3e-4 px of it on renders: solved from the
    estimate). So a seed known to be too short, 0.3 x (46 px: RMS 6.7 px), is tried first:
    the calibrator must refuse that solve and go on to the next seed."""
    from omnisynth.validate.calibrators import mrcal as mrcal_calibrator
    from omnisynth.validate.calibrators import registry
    from omnisynth.validate.photos.detect import detect_photos
    from omnisynth.validate.photos.image_circle import find_image_circle
    from omnisynth.validate.photos.images import read_photo
    from omnisynth.validate.photos.target_file import read_target
    from tests.validate.detection import boofcv_photos as photos

    read = [read_photo(p) for p in photos.images()]
    board = read_target(photos.ROOT / "tests" / "data" / "real" / "boofcv_chessboard"
                        / "target.yaml")
    views, _ = detect_photos(read, board, "classic", find_image_circle([p.gray for p in read]))
    monkeypatch.setattr(mrcal_calibrator, "FOCAL_SEED_FACTORS",
                        (0.3, *mrcal_calibrator.FOCAL_SEED_FACTORS))
    result = registry.run("mrcal-opencv8", CalibrationInput(views, photos.WIDTH,
                                                             photos.HEIGHT))
    assert result.status == "ok", result.reason
    assert result.rms_px < 1.0  # a calibration of detected corners: under a pixel
    assert any(n.startswith("first tried --focal 45.") for n in result.notes), result.notes


@needs_mrcal
@pytest.mark.slow
def test_a_view_mrcal_rejects_whole_loses_its_pose():
    """mrcal's outlier rejection can drop every corner of a view and keep the view's pose; a
    pose that rests on no corner is left out (and said). BoofCV's photographs plus one view
    whose corners are shuffled: mrcal rejects all 24 of them (measured)."""
    from omnisynth.validate.calibrators import registry
    from omnisynth.validate.records import View
    from tests.validate.detection import boofcv_photos as photos

    views = photos.views("sb")
    shuffled = np.random.default_rng(0).permutation(len(views[3].image_points))
    bad = View("shuffled", views[3].object_points, views[3].image_points[shuffled])
    result = registry.run("mrcal-splined", CalibrationInput([*views, bad], photos.WIDTH,
                                                             photos.HEIGHT))
    assert result.status == "ok", result.reason
    assert "shuffled" not in result.poses and "shuffled" in result.dropped_views
    assert any("outlier rejection left view(s) shuffled" in n for n in result.notes)
