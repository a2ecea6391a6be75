"""OpenCV finds the rendered corners where the ground truth says they are."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from omnisynth.render.response import apply_response
from omnisynth.render.scene import build_frames
from omnisynth.render.spec_types import Response
from omnisynth.validate.detection.checkerboard import grid_orderings, order_against_truth
from omnisynth.validate.detection.registry import detect_view, find_corners
from tests.conftest import with_render

# The issue's bound: 0.25 px on every corner of every view where the detector finds the board.
# At 256 spp and without sensor noise the Monte Carlo noise of a corner is below the detectors'
# floor (DESIGN.md: 0.05-0.1 px); at 32 spp it adds about 0.1 px to the worst corner.
BOUND_PX = 0.25
VIEWS = 10


@pytest.mark.slow
def test_classic_detector_finds_analytic_corners(mitsuba_llvm, calib_spec):
    from omnisynth.render.frame_renderer import FrameRenderer

    # the board alone under the default's sky and light (no furnished room): this is the
    # detectors' accuracy on a clean image; the room's clutter is the benchmark's axis, and
    # 256 spp of the room would cost minutes
    spec = with_render(dataclasses.replace(calib_spec, scene=dataclasses.replace(
        calib_spec.scene, room=None)), spp=256)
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


def _board_image(cols: int, rows: int, square: float = 32.0, origin=(40.3, 30.7),
                 size=(320, 240)) -> tuple[np.ndarray, np.ndarray]:
    """A sharp synthetic checkerboard (4 x 4 samples a pixel, OpenCV's pixel centres) and its
    inner corners (N, 2), row-major."""
    sub = 4
    w, h = size
    offsets = (np.arange(sub) + 0.5) / sub - 0.5
    x = (np.arange(w)[:, None] + offsets[None, :]).ravel()
    y = (np.arange(h)[:, None] + offsets[None, :]).ravel()
    u, v = (x - origin[0]) / square, (y - origin[1]) / square
    inside = ((u >= 0) & (u < cols + 1))[None, :] & ((v >= 0) & (v < rows + 1))[:, None]
    dark = ((np.floor(u)[None, :] + np.floor(v)[:, None]) % 2 == 0) & inside
    value = np.where(dark, 30.0, 220.0).reshape(h, sub, w, sub).mean(axis=(1, 3))
    jj, ii = np.mgrid[0:rows, 0:cols]
    truth = np.stack([origin[0] + square * (ii.ravel() + 1),
                      origin[1] + square * (jj.ravel() + 1)], axis=1)
    return np.clip(value, 0, 255).astype(np.uint8), truth


def test_a_corner_refinement_cannot_move_is_dropped_never_kept_unrefined():
    """OpenCV's cornerSubPix returns its start unchanged where it does not converge (a flat
    window, or a result beyond the window): such a corner used to be passed on as found
    (here 22.7 px from the truth)."""
    from omnisynth.validate.detection import checkerboard

    gray, truth = _board_image(5, 4)
    start = truth + np.random.default_rng(1).normal(0.0, 0.3, truth.shape)
    start[7] += [16.0, 16.0]  # half a square off: in the middle of a flat square
    refined = checkerboard.refine_corners(gray, start, 5, 4)
    assert not np.any(np.all(refined == start, axis=1)), "a corner came back unrefined"
    from omnisynth.validate.detection.checkerboard import DROPPED, REFINED_IN_PATCH

    result = checkerboard.refine_corners_with_status(gray, start, 5, 4)
    assert result.status[7] == DROPPED and np.isnan(result.corners[7]).all()
    others = np.arange(20) != 7
    assert np.all(result.status[others] == REFINED_IN_PATCH)
    # a sharp synthetic board, starts 0.3 px off: within 0.1 px of the truth (measured 0.04;
    # the detectors' floor on rendered boards is 0.05-0.1 px, DESIGN.md)
    err = np.linalg.norm(result.corners[others] - truth[others], axis=1)
    assert err.max() < 0.1
    assert result.counts() == {"patch": 19, "image": 0, "dropped": 1}
    assert not result.complete


def test_where_the_patch_refinement_fails_the_corner_is_refined_in_the_image(monkeypatch):
    from omnisynth.validate.detection import checkerboard

    gray, truth = _board_image(5, 4)
    start = truth + np.random.default_rng(2).normal(0.0, 0.3, truth.shape)
    monkeypatch.setattr(checkerboard, "_refine_in_patches", lambda image, points, *args: (
        np.full_like(points, np.nan), np.zeros(len(points), dtype=bool)))
    result = checkerboard.refine_corners_with_status(gray, start, 5, 4)
    assert np.all(result.status == checkerboard.REFINED_IN_IMAGE)
    # squares seen square-on: cornerSubPix in the image is as good as in the patch (measured
    # 0.03 px)
    assert np.linalg.norm(result.corners - truth, axis=1).max() < 0.1


def test_find_classic_gives_no_board_with_a_dropped_corner(monkeypatch):
    from omnisynth.validate.detection import checkerboard

    gray, _ = _board_image(5, 4)
    found = checkerboard.detect_classic(gray, 5, 4)
    assert found is not None and found.complete
    assert checkerboard.find_classic(gray, 5, 4) is not None
    status = found.status.copy()
    status[3] = checkerboard.DROPPED
    corners = found.corners.copy()
    corners[3] = np.nan
    monkeypatch.setattr(checkerboard, "refine_corners_with_status",
                        lambda *args: checkerboard.Refinement(corners, status))
    assert checkerboard.find_classic(gray, 5, 4) is None
    assert checkerboard.detect_classic(gray, 5, 4).counts()["dropped"] == 1


CONSENSUS_PX = 0.3
"""Where the sb detector and OpenCV's own corner (findChessboardCorners, before our
refinement) agree within this, the corner is taken as known (419 of BoofCV's 600 corners)."""
CONSENSUS_BOUND_PX = 1.5
"""The classic corner's largest distance from sb there: measured 1.07 px; 3.25 px before the
patch stopped shrinking large squares (21.jpg, a square of 68 px refined in a 24-px patch);
the rest is room for another libjpeg's or OpenCV's decoding."""


@pytest.mark.slow
def test_on_real_fisheye_photographs_classic_corners_stay_where_the_detectors_agree():
    import cv2

    from omnisynth.validate.detection.checkerboard import find_classic, find_sb
    from tests.validate.detection import boofcv_photos as photos

    cols, rows = photos.COLS, photos.ROWS
    distances = []
    for path in photos.images():
        gray = photos.gray(path)
        sb = find_sb(gray, cols, rows)
        found, own = cv2.findChessboardCorners(
            gray, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        classic = find_classic(gray, cols, rows)
        if sb is None or not found:
            continue
        assert classic is not None, path.name  # every corner refined (measured: all 624)
        own = own.reshape(-1, 2).astype(np.float64)
        sb = order_against_truth(sb.reshape(-1, 2).astype(np.float64), own, cols, rows)
        agreed = np.linalg.norm(own - sb, axis=1) <= CONSENSUS_PX
        distances.append(np.linalg.norm(classic - sb, axis=1)[agreed])
    distances = np.concatenate(distances)
    assert len(distances) > 300
    assert distances.max() < CONSENSUS_BOUND_PX
    # and on the whole the classic corners moved towards them (mean 0.30 -> 0.22 px)
    assert distances.mean() < 0.26


def test_a_missing_corner_is_flagged_and_fits_no_neighbour():
    """A corner the refinement dropped (NaN) is off the grid by definition; its neighbours
    are still judged (a tracker keeps them) and a slip elsewhere is still found."""
    from omnisynth.validate.detection.checkerboard import checked_grid, inconsistent_corners

    ii, jj = np.meshgrid(np.arange(6), np.arange(4))
    grid = np.stack([20.0 * ii.ravel() + 100, 20.0 * jj.ravel() + 50], axis=1)
    grid[7] = np.nan
    bad = inconsistent_corners(grid, 6, 4)
    assert bad[7] and bad.sum() == 1
    kept = checked_grid(grid.copy(), 6, 4, drop_inconsistent=True)
    assert np.isnan(kept[7]).all() and np.isfinite(np.delete(kept, 7, axis=0)).all()
    assert checked_grid(grid.copy(), 6, 4) is None  # a calibration wants every corner
    grid[20] += [-8.0, 3.0]
    assert inconsistent_corners(grid, 6, 4)[20]


def _refine_one_at_a_time(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int
                          ) -> np.ndarray:
    """The refinement as first written, one OpenCV call per corner: findHomography of the
    3x3 neighbourhood, warpPerspective (bicubic) of the whole 3 s patch, cornerSubPix, twice
    (the reference the batched mosaic must reproduce; NaN where a pass fails)."""
    from omnisynth.validate.detection.checkerboard import (
        RECTIFIED_SPACING_PX,
        _neighbour_distances,
        _subpix,
    )

    grid = corners.reshape(rows, cols, 2).astype(np.float64)
    image = gray.astype(np.float32)
    _, largest = _neighbour_distances(grid)
    out = np.full_like(grid, np.nan)
    for j in range(rows):
        for i in range(cols):
            s = max(RECTIFIED_SPACING_PX, int(np.ceil(largest[j, i])))
            size, hw = 3 * s, int(round(0.4 * s))
            src = [grid[j + dj, i + di] for dj in (-1, 0, 1) for di in (-1, 0, 1)
                   if 0 <= j + dj < rows and 0 <= i + di < cols]
            dst = [(s * (di + 1.5), s * (dj + 1.5)) for dj in (-1, 0, 1) for di in (-1, 0, 1)
                   if 0 <= j + dj < rows and 0 <= i + di < cols]
            h0, _ = cv2.findHomography(np.array(src), np.array(dst), 0)
            point = grid[j, i]
            for _ in range(2):
                q = cv2.perspectiveTransform(point.reshape(1, 1, 2), h0).reshape(2)
                h = np.array([[1.0, 0, size / 2 - q[0]], [0, 1.0, size / 2 - q[1]],
                              [0, 0, 1]]) @ h0
                patch = cv2.warpPerspective(image, h, (size, size), flags=cv2.INTER_CUBIC)
                refined = _subpix(patch, np.array([size / 2, size / 2]), hw)
                if refined is None:
                    point = np.full(2, np.nan)
                    break
                point = cv2.perspectiveTransform(refined.reshape(1, 1, 2),
                                                 np.linalg.inv(h)).reshape(2)
            out[j, i] = point
    return out.reshape(-1, 2)


def test_the_batched_refinement_is_the_one_corner_at_a_time_refinement():
    """One mosaic per pass (only the window cornerSubPix reads resampled) against one
    warpPerspective and one cornerSubPix per corner: the same corners within 1e-3 px (what is
    left is remap's float32 maps against warpPerspective's double ones, both quantised to
    1/32 px; measured 2e-4 px on the rendered paper's lens), on the sharp board and on the
    board seen in perspective, its squares growing from about 60 to 80 px across (several
    patch sizes and half-windows in one pass)."""
    from omnisynth.validate.detection import checkerboard

    gray, truth = _board_image(7, 5)
    tilt = np.array([[1.6, 0.1, 0.0], [0.0, 1.4, 10.0], [-0.8e-3, 0.0, 1.0]])
    seen = cv2.warpPerspective(gray, tilt, (640, 480), flags=cv2.INTER_CUBIC)
    seen_truth = cv2.perspectiveTransform(truth.reshape(-1, 1, 2), tilt).reshape(-1, 2)
    rng = np.random.default_rng(3)
    for image, corners in ((gray, truth), (seen, seen_truth)):
        start = corners + rng.normal(0.0, 0.3, corners.shape)
        batched = checkerboard.refine_corners_with_status(image, start, 7, 5)
        reference = _refine_one_at_a_time(image, start, 7, 5)
        in_patch = batched.status == checkerboard.REFINED_IN_PATCH
        assert in_patch.sum() >= 30
        assert np.array_equal(in_patch, np.isfinite(reference).all(axis=1))
        assert np.abs(batched.corners[in_patch] - reference[in_patch]).max() < 1e-3
    _, largest = checkerboard._neighbour_distances(seen_truth.reshape(5, 7, 2))
    assert len(np.unique(np.rint(0.4 * np.maximum(24, np.ceil(largest))))) >= 3


def test_a_slipped_corner_is_started_again_where_its_neighbours_put_it():
    """OpenCV's corner search now and then puts one corner on another feature; cornerSubPix
    then refines it there (here 48.6 px from the truth, on the next square's corner) and the
    grid check refuses the board. Started again at its neighbours' prediction, the corner
    comes back to the truth (measured: every corner within 0.003 px), and the board is kept;
    a board with more slipped corners than MAX_RESEEDED_FRACTION allows is not mended."""
    from omnisynth.validate.detection import checkerboard

    gray, truth = _board_image(7, 5)
    start = truth + np.random.default_rng(3).normal(0.0, 0.3, truth.shape)
    start[6] += [32.0, 0.0]  # the row's last corner, started on the next square's corner
    slipped = checkerboard.refine_corners_with_status(gray, start, 7, 5)
    assert np.linalg.norm(slipped.corners[6] - truth[6]) > 10
    assert checkerboard.inconsistent_corners(slipped.corners, 7, 5)[6]
    mended = checkerboard.reseed_slipped_corners(gray, slipped, 7, 5)
    assert mended is not None and mended.complete
    assert np.abs(mended.corners - truth).max() < 0.05  # the sharp board's floor: 0.04 px
    many = start.copy()
    many[[6, 13, 20]] += [32.0, 0.0]  # three of 35 corners: more than 5 %
    worse = checkerboard.refine_corners_with_status(gray, many, 7, 5)
    assert checkerboard.reseed_slipped_corners(gray, worse, 7, 5) is None
    # a board that needs no mending is left to its refinement
    clean = checkerboard.refine_corners_with_status(gray, truth + 0.1, 7, 5)
    assert checkerboard.reseed_slipped_corners(gray, clean, 7, 5) is None


def _tilted_board_image(cols: int, rows: int, quad: np.ndarray, sigma_px: float,
                        seed: int = 0, size=(640, 480)) -> tuple[np.ndarray, np.ndarray]:
    """A checkerboard in perspective: its printed outline (the pattern plus one white square
    of margin) at the image corners ``quad`` (4, 2; top-left, top-right, bottom-right,
    bottom-left), on a dark surround (level 10), 4 x 4 samples a pixel (OpenCV's pixel
    centres), blurred by a Gaussian of ``sigma_px``, then sensor-like noise (sigma 2 levels,
    seeded). Returns the 8-bit image and the inner corners (N, 2), row-major."""
    # board units: squares of 1, pattern squares [0, cols + 1] x [0, rows + 1], inner corner
    # (i, j) at (i + 1, j + 1), the white margin out to -1 and cols + 2 / rows + 2
    outline = np.array([[-1, -1], [cols + 2, -1], [cols + 2, rows + 2], [-1, rows + 2]],
                       dtype=np.float32)
    board_to_image = cv2.getPerspectiveTransform(outline, quad.astype(np.float32))
    sub, (w, h) = 4, size
    offsets = (np.arange(sub) + 0.5) / sub - 0.5
    x = (np.arange(w)[:, None] + offsets[None, :]).ravel().astype(np.float32)
    y = (np.arange(h)[:, None] + offsets[None, :]).ravel().astype(np.float32)
    m = np.linalg.inv(board_to_image).astype(np.float32)  # image -> board units
    den = m[2, 0] * x[None, :] + m[2, 1] * y[:, None] + m[2, 2]
    u = np.floor((m[0, 0] * x[None, :] + m[0, 1] * y[:, None] + m[0, 2]) / den).astype(int)
    v = np.floor((m[1, 0] * x[None, :] + m[1, 1] * y[:, None] + m[1, 2]) / den).astype(int)
    on_board = (u >= -1) & (u <= cols + 1) & (v >= -1) & (v <= rows + 1)
    in_pattern = (u >= 0) & (u <= cols) & (v >= 0) & (v <= rows)
    dark = in_pattern & ((u + v) % 2 == 0)
    value = np.where(on_board, np.where(dark, 30.0, 220.0), 10.0)
    value = value.reshape(h, sub, w, sub).mean(axis=(1, 3))
    if sigma_px > 0:
        value = cv2.GaussianBlur(value, (0, 0), sigma_px)
    value += np.random.default_rng(seed).normal(0.0, 2.0, value.shape)
    jj, ii = np.mgrid[0:rows, 0:cols]
    inner = np.stack([ii.ravel() + 1.0, jj.ravel() + 1.0], axis=1)
    truth = cv2.perspectiveTransform(inner.reshape(-1, 1, 2), board_to_image).reshape(-1, 2)
    return np.clip(np.rint(value), 0, 255).astype(np.uint8), truth


TILTED_QUAD = np.array([[120.0, 140.0], [430.0, 60.0], [520.0, 420.0], [100.0, 350.0]])
"""A board filling most of a 640 x 480 frame, tilted (squares of 22-46 px)."""


def test_sb_corners_of_a_blurred_board_are_within_the_issues_bound():
    """Issue 24: findChessboardCornersSB with CALIB_CB_NORMALIZE_IMAGE equalises the image's
    histogram, which merges the edges' rare mid-greys; with it the corners of this board
    blurred by 2 px were up to 0.371 px from the truth (mean 0.163; sharp 0.524 / 0.248),
    without it 0.208 (mean 0.058). Bound: the issue's 0.25 px on every corner (BOUND_PX)."""
    gray, truth = _tilted_board_image(8, 6, TILTED_QUAD, sigma_px=2.0)
    detection = detect_view(gray, truth, 8, 6, "sb")
    assert detection.found
    assert detection.error_max_px < BOUND_PX


def test_sb_finds_a_blurred_board_in_a_dark_surround():
    """Issue 23: the board at 0.6 of that size (squares of 13-27 px), the rest of the frame
    dark (a fisheye's unlit rim): with the image histogram-equalised (the old flags) sb found
    no board here, sharp or blurred (bench/motion_blur.py: none of its sweep's frames); now
    it finds it at 2 px of blur. Bound: sb's own error at this blur on squares this small,
    measured 1.03 px on the worst corner and 0.24 px on the mean (the default dataset's views
    at 2 px: mean 0.25 px), with a half more room (1.7 / 0.35 px) for another OpenCV build."""
    centre = np.array([320.0, 240.0])
    gray, truth = _tilted_board_image(8, 6, (TILTED_QUAD - centre) * 0.6 + centre,
                                      sigma_px=2.0)
    detection = detect_view(gray, truth, 8, 6, "sb")
    assert detection.found
    assert detection.error_max_px < 1.7 and detection.error_mean_px < 0.35


def test_sb_tries_the_equalised_image_where_the_image_as_it_is_gives_no_board(monkeypatch):
    """The fallback (BoofCV's 21.jpg is found only by it): a first try that finds nothing, or
    a grid that is not consistent, is followed by the equalised image's."""
    from omnisynth.validate.detection import checkerboard

    gray, truth = _tilted_board_image(8, 6, TILTED_QUAD, sigma_px=0.5)
    calls = []
    real = cv2.findChessboardCornersSB

    def first_fails(image, size, flags):
        calls.append(flags)
        if flags == checkerboard.SB_FLAGS:
            return False, None
        return real(image, size, flags=flags)

    monkeypatch.setattr(checkerboard.cv2, "findChessboardCornersSB", first_fails)
    assert checkerboard.find_sb(gray, 8, 6) is not None
    assert calls == [checkerboard.SB_FLAGS, checkerboard.SB_FALLBACK_FLAGS]
    slipped = truth.copy().astype(np.float32)
    slipped[10] += [9.0, -6.0]  # a third of a square off: the grid check refuses it
    calls.clear()
    monkeypatch.setattr(checkerboard.cv2, "findChessboardCornersSB",
                        lambda image, size, flags: (calls.append(flags) or True,
                                                    slipped.reshape(-1, 1, 2)))
    kept = checkerboard.find_sb(gray, 8, 6)  # both inconsistent: the first, for a tracker
    assert np.array_equal(kept.reshape(-1, 2), slipped)
    assert calls == [checkerboard.SB_FLAGS, checkerboard.SB_FALLBACK_FLAGS]
    assert find_corners(gray, 8, 6, "sb") is None  # which the grid check then refuses


def test_the_grid_check_remembers_a_board_but_never_an_edited_one():
    """inconsistent_corners remembers the last board it checked (the classic detector's board
    is checked twice in a row): the same corners give the same answer, the same array edited
    in place is checked again."""
    from omnisynth.validate.detection import checkerboard

    ii, jj = np.meshgrid(np.arange(6), np.arange(4))
    grid = np.stack([20.0 * ii.ravel() + 100, 20.0 * jj.ravel() + 50], axis=1)
    assert not checkerboard.inconsistent_corners(grid, 6, 4).any()
    first = checkerboard.inconsistent_corners(grid, 6, 4)
    first[:] = True  # the caller's copy: the remembered answer is not touched
    assert not checkerboard.inconsistent_corners(grid, 6, 4).any()
    grid[23] += [-8.0, 3.0]  # in place: the same object, other corners
    assert checkerboard.inconsistent_corners(grid, 6, 4)[23]
    assert not checkerboard.inconsistent_corners(grid, 6, 4, tolerance=10.0).any()


def test_the_row_median_is_numpys_nanmedian():
    import warnings

    from omnisynth.validate.detection.checkerboard import _row_nanmedian

    rng = np.random.default_rng(4)
    for width in (1, 2, 4, 8, 24):
        values = rng.uniform(0.0, 50.0, (500, width))
        values[rng.uniform(size=values.shape) < 0.4] = np.nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows
            expected = np.nanmedian(values, axis=1)
        np.testing.assert_array_equal(_row_nanmedian(values), expected)
