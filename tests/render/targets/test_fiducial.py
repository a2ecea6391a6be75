"""Kalibr AprilGrids and OpenCV ChArUco boards: ids and object points as the tools define them,
textures the tools' detectors read as such, spec errors by field, rendered frames detected
where the truth says, matched by id."""

from __future__ import annotations

import dataclasses
import tomllib

import cv2
import numpy as np
import pytest

from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.targets import (
    AprilGrid,
    Charuco,
    Checkerboard,
    TargetError,
    target_from_record,
)
from omnisynth.render.targets.aprilgrid import OPENCV_TO_KALIBR, kalibr_tag_image
from omnisynth.validate.detection.fiducial import IdDetection, detect_aprilgrid, detect_charuco
from tests.conftest import SCENES

SHIPPED = ("aprilgrid_calib", "charuco_calib", "basalt_aprilgrid_6x6")
KALIBR_T36H11_FIRST = (0xD5D628584, 0xD97F18B49, 0xDD280910E, 0xE479E9C98)
"""The first four t36h11 codes of Kalibr's kalibr_create_target_pdf (AprilTagCodes.t36h11)."""
FLAT_TOL_PX = 0.05
"""Corners in a flat, axis-aligned image of the texture (8 px a texel, no blur): OpenCV's
refinements land within a few hundredths of a pixel of the exact texel corner."""


def sheet_pixels(board, points: np.ndarray, scale: int) -> np.ndarray:
    """OpenCV pixels of target-frame points in the sheet image upsampled ``scale`` times."""
    homogeneous = np.c_[points[:, :3], np.ones(len(points))]
    sheet = homogeneous @ np.linalg.inv(board.T_target_sheet).T
    return sheet[:, :2] / board.texel * scale - 0.5


def flat_image(board, scale: int, pad: int = 0) -> np.ndarray:
    """The sheet as an 8-bit image, ``scale`` pixels a texel, nearest-neighbour."""
    black = board.sheet_image() < 0.5
    image = np.where(np.kron(black, np.ones((scale, scale), bool)), 0, 255).astype(np.uint8)
    return cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


# ---------------------------------------------------------------------------------------------
# AprilGrid: Kalibr's numbering and printing
# ---------------------------------------------------------------------------------------------


def kalibr_grid_points(tag_rows, tag_cols, size, spacing):
    """GridCalibrationTargetAprilgrid::createGridPoints, transcribed loop for loop."""
    points = []
    for r in range(2 * tag_rows):
        for c in range(2 * tag_cols):
            points.append(((c // 2) * (1 + spacing) * size + (c % 2) * size,
                           (r // 2) * (1 + spacing) * size + (r % 2) * size, 0.0))
    return np.array(points)


def test_aprilgrid_points_are_kalibrs_and_basalts():
    grid = AprilGrid("g", tag_cols=5, tag_rows=4, tag_size=0.05, tag_spacing=0.3)
    assert np.array_equal(grid.object_points(), kalibr_grid_points(4, 5, 0.05, 0.3))
    assert grid.corner_count == 80
    # tag 0 bottom-left, its corners BL, BR, TR, TL; tag 6 is row 1, column 1
    assert grid.tag_corner_ids(0).tolist() == [0, 1, 11, 10]
    assert grid.tag_corner_ids(6).tolist() == [22, 23, 33, 32]
    # basalt (aprilgrid.cpp): corner 4 * tag + i at offset {0,S,S,0}, {0,0,S,S}
    basalt = grid.basalt_ids()
    assert sorted(basalt.tolist()) == list(range(80))
    s, step = 0.05, 0.05 * 1.3
    for k, b in enumerate(basalt):
        tag, i = divmod(int(b), 4)
        y, x = divmod(tag, 5)
        expect = (x * step + (0, s, s, 0)[i], y * step + (0, 0, s, s)[i])
        assert np.allclose(grid.object_points()[k, :2], expect, atol=1e-15)


def test_kalibr_tags_are_opencvs_36h11_markers_turned_by_180_degrees():
    for tag_id, code in enumerate(KALIBR_T36H11_FIRST):
        # kalibr_create_target_pdf: cell (i, j) black where bit 6 i + j is 0, rot90(., 2),
        # row i drawn from the top, inside a 2-cell black border
        cells = np.ones((10, 10), bool)
        code_matrix = np.array([[not code & (1 << (6 * i + j)) for j in range(6)]
                                for i in range(6)])
        cells[2:8, 2:8] = np.rot90(code_matrix, 2)
        assert np.array_equal(kalibr_tag_image(tag_id, 1), cells), tag_id


def test_aprilgrid_sheet_has_the_corner_squares_and_the_frame():
    grid = AprilGrid("g", tag_cols=3, tag_rows=3, tag_size=0.05, tag_spacing=0.3,
                     border=0.01)
    eps = 0.2 * grid.texel
    for k, (x, y, _) in enumerate(grid.object_points()):
        r, c = divmod(k, 6)
        # the tag lies up-right of a bottom-left corner (r, c even), and so on
        ux, uy = (1 if c % 2 == 0 else -1), (1 if r % 2 == 0 else -1)
        tag, square = grid.albedo_at(x + ux * eps, y + uy * eps), grid.albedo_at(
            x - ux * eps, y - uy * eps)
        side1, side2 = grid.albedo_at(x + ux * eps, y - uy * eps), grid.albedo_at(
            x - ux * eps, y + uy * eps)
        assert tag < 0.5 and square < 0.5 and side1 > 0.5 and side2 > 0.5, k
    assert np.allclose(grid.face_normal(), [0, 0, 1])
    # the Mitsuba rectangle's face (local +z) is the printed face
    assert np.allclose(grid.local_to_target()[:3, 2], grid.face_normal())
    x0, x1, y0, y1 = grid.bounds()
    assert np.allclose([x0, y0], -(0.01 + 0.015)) and np.isclose(x1, 3 * 0.05 + 2 * 0.015
                                                                 + 0.025)


def test_opencv_reads_our_aprilgrid_with_kalibrs_ids_and_corners():
    grid = AprilGrid("g", tag_cols=6, tag_rows=5, tag_size=0.05, tag_spacing=0.3,
                     border=0.02)
    scale = 8
    image = flat_image(grid, scale)
    truth = sheet_pixels(grid, grid.object_points(), scale)
    params = cv2.aruco.DetectorParameters()
    params.markerBorderBits = 2
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params)
    corners, ids, _ = detector.detectMarkers(image)
    assert sorted(ids.ravel().tolist()) == list(range(30))
    for quad, tag_id in zip(corners, ids.ravel(), strict=True):
        kalibr = grid.tag_corner_ids(int(tag_id))[list(OPENCV_TO_KALIBR)]
        assert np.abs(quad.reshape(4, 2) - truth[kalibr]).max() < FLAT_TOL_PX, tag_id
    found = detect_aprilgrid(image, grid)
    assert found.ids.tolist() == list(range(grid.corner_count))
    assert np.abs(found.corners - truth).max() < FLAT_TOL_PX


# ---------------------------------------------------------------------------------------------
# ChArUco: OpenCV's board
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("squares, dictionary, legacy", [
    ((5, 4), "DICT_4X4_50", False), ((5, 4), "DICT_4X4_50", True),
    ((7, 5), "DICT_APRILTAG_36h11", False), ((6, 6), "DICT_5X5_100", True)])
def test_charuco_sheet_is_opencvs_generate_image(squares, dictionary, legacy):
    board = Charuco("c", squares=squares, square_size=0.04, marker_size=0.03,
                    dictionary=dictionary, legacy=legacy, border=0.01)
    opencv = board.opencv_board()
    for scale in (1, 3):
        rows, cols = board.sheet_shape
        margin = round(0.01 / board.texel) * scale
        expect = opencv.generateImage((cols * scale, rows * scale), marginSize=margin,
                                      borderBits=1)
        assert np.array_equal(expect == 0, flat_image(board, scale) == 0), scale
    assert np.abs(np.asarray(opencv.getChessboardCorners()) - board.object_points()).max() \
        < 1e-7  # OpenCV keeps them as float32
    assert len(opencv.getIds()) == board.marker_count
    assert np.allclose(board.face_normal(), [0, 0, -1])


def test_charuco_detector_reads_our_board_with_opencvs_ids_and_corners():
    board = Charuco("c", squares=(7, 5), square_size=0.06, marker_size=0.04,
                    dictionary="DICT_4X4_50", border=0.03)
    scale = 8
    image = flat_image(board, scale)
    found = detect_charuco(image, board)
    assert found.ids.tolist() == list(range(board.corner_count))  # charucoIds: 0..23
    truth = sheet_pixels(board, board.object_points(), scale)
    assert np.abs(found.corners - truth).max() < FLAT_TOL_PX
    # OpenCV maps charucoIds to these object points itself
    objects, _ = board.opencv_board().matchImagePoints(found.corners.astype(np.float32),
                                                       found.ids.astype(np.int32))
    assert np.abs(objects.reshape(-1, 3) - board.object_points()).max() < 1e-7


# ---------------------------------------------------------------------------------------------
# spec fields
# ---------------------------------------------------------------------------------------------


def spec_with(name: str, old: str, new: str):
    text = (SCENES / f"{name}.toml").read_text()
    assert old in text, old
    return parse_spec(tomllib.loads(text.replace(old, new, 1)))


@pytest.mark.parametrize("name, old, new, field", [
    ("aprilgrid_calib", 'type = "aprilgrid"', 'type = "circlegrid"', "targets[0].type"),
    ("aprilgrid_calib", 'family = "t36h11"', 'family = "t25h9"', "targets[0].family"),
    ("aprilgrid_calib", "tag_cols = 6", "tag_cols = 2", "targets[0].tag_cols"),
    ("aprilgrid_calib", "tag_cols = 6", "tag_cols = 6.0", "targets[0].tag_cols"),
    ("aprilgrid_calib", "tag_rows = 6", "tag_rows = 100", "targets[0].tag_cols x tag_rows"),
    ("aprilgrid_calib", "tag_size = 0.04", 'tag_size = "0.04"', "targets[0].tag_size"),
    ("aprilgrid_calib", "tag_size = 0.04", "tag_size = 0", "targets[0].tag_size"),
    ("aprilgrid_calib", "tag_spacing = 0.3", "tag_spacing = true", "targets[0].tag_spacing"),
    ("aprilgrid_calib", "tag_spacing = 0.3", "tag_spacing = 1.5", "targets[0].tag_spacing"),
    ("aprilgrid_calib", "tag_spacing = 0.3", "tag_spacing = 0.333",
     "targets[0].tag_spacing"),
    ("aprilgrid_calib", "border = 0.02", "border = 0.01234", "targets[0].border"),
    ("aprilgrid_calib", "tag_size = 0.04", "tag_size = 0.04\nsquare_size = 0.05",
     "targets[0]: unknown key(s) 'square_size'"),
    ("aprilgrid_calib", "tag_rows = 6\n", "", "targets[0].tag_rows: required"),
    ("charuco_calib", 'dictionary = "DICT_4X4_50"', 'dictionary = "DICT_4X4_51"',
     "targets[0].dictionary"),
    ("charuco_calib", 'dictionary = "DICT_4X4_50"', "dictionary = 50",
     "targets[0].dictionary"),
    ("charuco_calib", "marker_size = 0.04", "marker_size = 0.06", "targets[0].marker_size"),
    # a marker cell (marker_size / 6) that no texel shares with the square: named with it
    ("charuco_calib", "marker_size = 0.04", "marker_size = 0.0401",
     "targets[0].square_size: 0.06 m is not a whole number of texels of a marker cell, "
     "marker_size / 6"),
    ("charuco_calib", "squares = [7, 5]", "squares = [1, 5]", "targets[0].squares"),
    ("charuco_calib", "squares = [7, 5]", "squares = [7]", "targets[0].squares"),
    ("charuco_calib", "squares = [7, 5]", "squares = [12, 10]", "targets[0].squares"),
    ("charuco_calib", "legacy = false", 'legacy = "no"', "targets[0].legacy"),
    ("charuco_calib", "legacy = false", "legacy = 0", "targets[0].legacy"),
    ("charuco_calib", "square_size = 0.06", "square_size = nan", "targets[0].square_size"),
])
def test_spec_errors_name_the_field(name, old, new, field):
    with pytest.raises(SpecError) as err:
        spec_with(name, old, new)
    assert str(err.value).startswith(field), str(err.value)


def test_target_records_round_trip():
    for name in SHIPPED:
        placed = parse_spec(tomllib.loads((SCENES / f"{name}.toml").read_text())).targets[0]
        record = {"id": placed.board.id, **placed.board.record()}
        assert target_from_record(record) == placed.board
    board = Checkerboard("b", (8, 6), 0.05, 0.05)
    assert target_from_record({"id": "b", **board.record()}) == board
    with pytest.raises(TargetError):
        target_from_record({"id": "x", "type": "circlegrid"})


# ---------------------------------------------------------------------------------------------
# matching by id
# ---------------------------------------------------------------------------------------------


def test_detections_are_matched_by_id_not_by_order():
    from omnisynth.validate.dataset.load import TargetView
    from omnisynth.validate.detection.observe import match_by_id

    grid = AprilGrid("g", tag_cols=3, tag_rows=3, tag_size=0.05, tag_spacing=0.3)
    n = grid.corner_count
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 600, size=(n, 2))
    valid = np.ones(n, bool)
    valid[5] = False
    view = TargetView("0000", "g", None, None, grid.object_points(), np.where(
        valid[:, None], truth, np.nan), valid, np.eye(4), target=grid)
    ids = rng.permutation(n)
    found = match_by_id(view, IdDetection(ids=ids, corners=truth[ids] + 0.1,
                                          unknown_markers=1))
    assert found["ids_found"] == n - 1 and found["ids_valid"] == n - 1
    assert found["false_ids"] == 1 + 4  # corner 5 is not visible; one unknown tag
    assert np.isclose(found["error_max_px"], 0.1 * np.sqrt(2))


# ---------------------------------------------------------------------------------------------
# rendered frames of the shipped specs
# ---------------------------------------------------------------------------------------------

RENDER_FRAMES = 2
"""The first two frames of each spec, at its own 640x480 and 32 spp (about 1 s each here): the
detectors need about 3 px a tag cell or marker cell, so the image is not made smaller, and
at 8 spp the render noise doubles the mean error."""
RENDERED_MAX_PX = {"aprilgrid": 0.6, "charuco": 1.2}
"""Worst corner error allowed. Measured over the 25 views of each shipped spec at 32 spp
(docs/DESIGN.md, "Targets"): AprilGrid 0.44 / 0.48 px (aprilgrid_calib /
basalt_aprilgrid_6x6), ChArUco 1.06 px (a corner beyond 75 degrees; ChArUco corners are
refined in the 1 cm white margin around the markers); the bounds keep about 15-25 % margin.
These two frames: 0.31 / 0.35 px and 0.57 px."""
RENDERED_MEAN_PX = 0.25
"""Mean corner error allowed: 0.12 / 0.13 px (AprilGrids) and 0.17 px (ChArUco) on these
frames, near the detectors' 0.1 px floor; 0.25 px leaves room for another CPU's rounding."""
RENDERED_FOUND_RATE = 0.5
"""Share of the truth's visible ids found: 0.65 (ChArUco) to 0.76 on these frames (the tags
and markers at a grazing angle are too thin to read)."""


@pytest.mark.parametrize("name", SHIPPED)
def test_rendered_frames_detect_where_the_truth_says(tmp_path, mitsuba_llvm, name):
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.dataset.verify import verify_dataset
    from omnisynth.validate.detection.observe import observe
    from omnisynth.validate.report.validation import _detection_section

    spec = load_spec(SCENES / f"{name}.toml")
    write_dataset(spec, tmp_path, frame_limit=RENDER_FRAMES)
    assert verify_dataset(tmp_path) == []
    dataset = load_dataset(tmp_path)
    kind = spec.targets[0].board.TYPE
    record = dataset.raw["targets"][0]
    assert record["type"] == kind and "corner_numbering" in record
    if kind == "aprilgrid":
        assert record["basalt_corner_ids"] == spec.targets[0].board.basalt_ids().tolist()
    views, stats = observe(dataset, "classic")
    summary = stats[kind].summary()
    assert set(stats) == {kind}  # no checkerboard detector reports on a fiducial dataset
    assert summary["false_ids"] == 0
    assert summary["found_rate"] >= RENDERED_FOUND_RATE
    assert summary["corner_error_max_px"] < RENDERED_MAX_PX[kind]
    assert summary["corner_error_mean_px"] < RENDERED_MEAN_PX
    assert len(views) == RENDER_FRAMES
    for view, tv in zip(views, dataset.views, strict=True):
        assert np.array_equal(view.object_points, tv.object_points[view.corner_ids])
    # the report's section for the type: found rate, false ids, error by 15-degree bins
    lines = "\n".join(_detection_section({kind: {**summary, "per_view": {}}}))
    assert f"### {kind}" in lines and "found rate %" in lines
    for b in summary["error_by_angle"]:
        lo, hi = b["angle_deg"]
        assert hi - lo == 15 and lo % 15 == 0 and f"| {lo:g}-{hi:g} | {b['corners']} |" in lines


# ---------------------------------------------------------------------------------------------
# calibration from subsets of corners
# ---------------------------------------------------------------------------------------------


def test_calibrators_accept_any_subset_of_ids():
    """Views holding random subsets of an AprilGrid's corners (exact projections plus
    0.1 px noise): our solver and cv2.omnidir take per-view object points of any length."""
    from omnisynth.render.scene import build_frames
    from omnisynth.render.spec import load_spec
    from omnisynth.validate.calibrators.base import CalibrationInput
    from omnisynth.validate.calibrators.registry import run
    from omnisynth.validate.records import View

    spec = load_spec(SCENES / "aprilgrid_calib.toml")
    spec = dataclasses.replace(spec, views=dataclasses.replace(spec.views, count=8))
    rng = np.random.default_rng(3)
    views = []
    for frame in build_frames(spec):
        truth = frame.targets[0]
        rows = np.flatnonzero(truth.corners_valid & (rng.uniform(size=len(
            truth.corners_valid)) < 0.4))
        views.append(View(frame.id, truth.object_points[rows], truth.corners_px[rows]
                          + rng.normal(0, 0.1, (len(rows), 2)), corner_ids=rows))
    assert len({len(v.object_points) for v in views}) > 1
    for name in ("omnisynth", "opencv-omnidir-fixed"):
        result = run(name, CalibrationInput(views, spec.camera.width, spec.camera.height))
        assert result.status == "ok", result.reason
        assert abs(result.camera.xi - spec.camera.xi) < 0.05, (name, result.camera.xi)
