"""Checkerboard corners with OpenCV, ordered against the ground truth (fiducial targets:
:mod:`omnisynth.validate.detection.fiducial`; the detectors by name:
:mod:`omnisynth.validate.detection.registry`).

Two checkerboard detectors are offered:

* ``sb``: ``cv2.findChessboardCornersSB`` (exhaustive, accuracy flags);
* ``classic``: ``cv2.findChessboardCorners``, then ``cv2.cornerSubPix`` in a locally rectified
  patch around each corner, in the image where that fails, the corner dropped where both do
  (:func:`refine_corners_with_status`; :func:`detect_classic` says which happened).

A detection whose grid is not consistent (a corner away from where its neighbours put it,
:func:`grid_is_consistent`) is reported as not found rather than passed on.

OpenCV's detectors disagree on where a board's corner list starts (DESIGN.md §3): the order
is never assumed. Among the four orderings a grid allows without mirroring the image (as
listed, reversed, rows reversed, columns reversed) the one closest to the predicted corners
is kept. A third mode, ``truth``, returns the ground-truth corners plus seeded Gaussian noise
of a chosen sigma (pixels), so that calibration can be studied apart from detection.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Detection:
    """Corners found in one view, in the ground truth's order (N, 2), OpenCV pixels."""

    found: bool
    corners: np.ndarray | None
    error_mean_px: float | None = None
    error_max_px: float | None = None


def grid_orderings(cols: int, rows: int) -> list[np.ndarray]:
    """Index permutations of a row-major cols x rows grid that a detector may return."""
    idx = np.arange(cols * rows).reshape(rows, cols)
    return [idx.ravel(), idx[::-1, ::-1].ravel(), idx[::-1, :].ravel(), idx[:, ::-1].ravel()]


def order_against_truth(corners: np.ndarray, truth: np.ndarray, cols: int, rows: int
                        ) -> np.ndarray:
    """Reorder detected corners (N, 2) to the truth's order (N, 2; NaN rows are ignored)."""
    best, best_err = corners, np.inf
    for perm in grid_orderings(cols, rows):
        candidate = np.empty_like(corners)
        candidate[perm] = corners  # detected corner k is grid corner perm[k]
        known = np.isfinite(truth).all(axis=1) & np.isfinite(candidate).all(axis=1)
        err = np.linalg.norm(candidate[known] - truth[known], axis=1).mean()
        if err < best_err:
            best, best_err = candidate, err
    return best


RECTIFIED_SPACING_PX = 24
"""Smallest square size (pixels) of the locally rectified patch in which corners are refined
(:func:`refine_corners_with_status`): squares the fisheye squeezes below it are enlarged to it;
larger ones are resampled at their own size, never shrunk."""

REFINED_IN_PATCH = 0
"""Corner status: refined by cornerSubPix in the locally rectified patch."""
REFINED_IN_IMAGE = 1
"""Corner status: the patch refinement failed; refined by cornerSubPix in the image."""
DROPPED = 2
"""Corner status: neither refinement converged; the corner is NaN."""
REFINEMENT_NAMES = ("patch", "image", "dropped")
"""The statuses' names by code (:meth:`Refinement.counts`)."""

_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-5)


@dataclass(frozen=True)
class Refinement:
    """Refined corners (N, 2; NaN where dropped) and each one's status (N,):
    :data:`REFINED_IN_PATCH`, :data:`REFINED_IN_IMAGE` or :data:`DROPPED`."""

    corners: np.ndarray
    status: np.ndarray

    def counts(self) -> dict[str, int]:
        """How many corners each status has, by name (:data:`REFINEMENT_NAMES`)."""
        return {name: int(np.sum(self.status == code))
                for code, name in enumerate(REFINEMENT_NAMES)}

    @property
    def complete(self) -> bool:
        """True when no corner was dropped."""
        return not bool(np.any(self.status == DROPPED))


def _subpix(image: np.ndarray, start: np.ndarray, half_window: int) -> np.ndarray | None:
    """``cv2.cornerSubPix`` from ``start`` (2,), or None where it did not converge. OpenCV
    returns the start unchanged in two cases (modules/imgproc/src/cornersubpix.cpp): a
    singular gradient matrix (a flat window), and "if new point is too far from initial, it
    means poor convergence. leave initial point as the result" (farther than the half-window).
    A result equal to its start is therefore a failure, never a refined corner."""
    begin = start.reshape(1, 1, 2).astype(np.float32)
    refined = cv2.cornerSubPix(image, begin.copy(), (half_window, half_window), (-1, -1),
                               _SUBPIX_CRITERIA)
    if np.array_equal(refined, begin) or not np.isfinite(refined).all():
        return None
    return refined.reshape(2).astype(np.float64)


def _neighbour_distances(grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(smallest, largest) distance (rows, cols) of each corner to its 4-neighbours."""
    rows, cols = grid.shape[:2]
    small, large = np.full((rows, cols), np.inf), np.zeros((rows, cols))
    for axis in (0, 1):
        if grid.shape[axis] < 2:
            continue
        step = np.linalg.norm(np.diff(grid, axis=axis), axis=-1)
        for pad in ((1, 0), (0, 1)):  # the step before and the step after each corner
            widths = [(0, 0), (0, 0)]
            widths[axis] = pad
            small = np.fmin(small, np.pad(step, widths, constant_values=np.nan))
            large = np.fmax(large, np.pad(step, widths, constant_values=np.nan))
    return small, large


def _refine_in_patch(image: np.ndarray, grid: np.ndarray, j: int, i: int, spacing: int,
                     iterations: int) -> np.ndarray | None:
    """Corner (j, i) refined in its rectified patch of ``spacing`` pixels a square, or None
    where the homography or any pass's cornerSubPix fails."""
    rows, cols = grid.shape[:2]
    size = 3 * spacing
    half_window = int(round(0.4 * spacing))
    src, dst = [], []
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            if 0 <= j + dj < rows and 0 <= i + di < cols:
                src.append(grid[j + dj, i + di])
                dst.append((spacing * (di + 1.5), spacing * (dj + 1.5)))
    homography, _ = cv2.findHomography(np.array(src), np.array(dst), 0)
    if homography is None or not np.isfinite(homography).all():
        return None
    point = grid[j, i]
    centre = np.array([size / 2, size / 2])
    for _ in range(iterations):
        q = cv2.perspectiveTransform(point.reshape(1, 1, 2), homography).reshape(2)
        shift = np.array([[1.0, 0, size / 2 - q[0]], [0, 1.0, size / 2 - q[1]], [0, 0, 1]])
        h = shift @ homography
        patch = cv2.warpPerspective(image, h, (size, size), flags=cv2.INTER_CUBIC)
        refined = _subpix(patch, centre, half_window)
        if refined is None:
            return None
        point = cv2.perspectiveTransform(refined.reshape(1, 1, 2), np.linalg.inv(h)).reshape(2)
    return point if np.isfinite(point).all() else None


def refine_corners_with_status(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int,
                               spacing: int = RECTIFIED_SPACING_PX, iterations: int = 2
                               ) -> Refinement:
    """Sub-pixel corners by ``cv2.cornerSubPix`` in a locally rectified patch, each with how
    it was refined.

    A fisheye squeezes and shears the squares near the image circle to a few pixels; a fixed
    window then reaches the neighbouring corners or sees mostly one edge. For each corner the
    homography H that maps its (up to 3x3) grid neighbourhood onto a regular grid of s pixels
    is fitted, the image is resampled through H (bicubic) into a patch centred on the corner,
    cornerSubPix runs there with a half-window of 0.4 x s, and the result is mapped back by
    H^-1. Two passes re-centre the patch on the refined corner. s is ``spacing``, or the
    corner's largest distance to its 4-neighbours where that is larger: a patch that shrank a
    large square would refine at its coarser sampling (on BoofCV's 200-degree photographs,
    at the 419 corners where the sb detector and OpenCV's own corner agree within 0.3 px,
    squares of up to 85 px in a 24-px patch left 13 corners 1-3.3 px from them; never
    shrunk, 2, at most 1.07 px; on the rendered paper's lens the error against the truth
    went from mean 0.089 / max 0.299 px to 0.086 / 0.299).

    No corner is kept unrefined. Where the patch refinement fails (no homography, or a pass
    whose cornerSubPix does not converge, :func:`_subpix`), the corner is refined in the image
    from OpenCV's corner with a half-window of 0.4 x its smallest distance to a 4-neighbour
    (it cannot reach a neighbouring corner) and marked :data:`REFINED_IN_IMAGE`; where that
    fails too it is NaN and marked :data:`DROPPED`.
    """
    grid = corners.reshape(rows, cols, 2).astype(np.float64)
    image = gray.astype(np.float32)
    smallest, largest = _neighbour_distances(grid)
    out = np.full_like(grid, np.nan)
    status = np.full((rows, cols), DROPPED)
    for j in range(rows):
        for i in range(cols):
            size = max(spacing, int(np.ceil(largest[j, i])))
            point = _refine_in_patch(image, grid, j, i, size, iterations)
            if point is not None:
                out[j, i], status[j, i] = point, REFINED_IN_PATCH
                continue
            half_window = max(2, int(round(0.4 * smallest[j, i])))
            point = _subpix(image, grid[j, i], half_window)
            if point is not None:
                out[j, i], status[j, i] = point, REFINED_IN_IMAGE
    return Refinement(out.reshape(-1, 2), status.ravel())


def refine_corners(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int,
                   spacing: int = RECTIFIED_SPACING_PX, iterations: int = 2) -> np.ndarray:
    """The corners (N, 2) of :func:`refine_corners_with_status`: NaN where dropped."""
    return refine_corners_with_status(gray, corners, cols, rows, spacing, iterations).corners


GRID_TOLERANCE = 0.4
"""Largest distance of a corner from where its grid neighbours put it, in local square
spacings (:func:`inconsistent_corners`). What a correct detection leaves is the lens's
curvature over two squares: at most 0.30 on BoofCV's 200-degree photographs (26 boards
found by sb and classic, boards up to the image circle's rim); a detector's slip onto
another feature is a sizeable fraction of a square or more."""


def _predicted(pixels: np.ndarray, ii: np.ndarray, jj: np.ndarray, k: int, usable: np.ndarray
               ) -> tuple[np.ndarray, float] | None:
    """Where corner k lies by the homography (grid -> image) of its usable neighbours
    within one square (two where one gives fewer than 6), and the local spacing (the median
    distance from there to its 4-neighbours); None where fewer than 4 neighbours remain."""
    for reach in (1, 2):
        near = (np.abs(ii - ii[k]) <= reach) & (np.abs(jj - jj[k]) <= reach) & usable
        near[k] = False
        if near.sum() >= 6:
            break
    if near.sum() < 4:
        return None
    grid = np.stack([ii[near], jj[near]], axis=1).astype(np.float64)
    homography, _ = cv2.findHomography(grid, pixels[near], 0)
    if homography is None:
        return None
    q = homography @ np.array([ii[k], jj[k], 1.0])
    predicted = q[:2] / q[2]
    adjacent = near & (np.abs(ii - ii[k]) + np.abs(jj - jj[k]) == 1)
    # from where the corner should be: a slipped corner must not stretch its own yardstick
    steps = np.linalg.norm(pixels[adjacent] - predicted, axis=1)
    spacing = float(np.median(steps)) if len(steps) else float("inf")
    return predicted, spacing


def inconsistent_corners(corners: np.ndarray, cols: int, rows: int,
                         tolerance: float = GRID_TOLERANCE) -> np.ndarray:
    """Mask (N,) of corners away from where their grid neighbours put them.

    For each corner, the homography H that maps its neighbours' grid coordinates (i, j) to
    their pixels (least squares over the neighbours within one square, or two) predicts the
    corner at H (i, j); the corner is off when its distance from there exceeds ``tolerance``
    local spacings. A homography follows a board's perspective (squares shrinking along a
    row of a tilted board), which a second difference of the positions reads as an error.
    The worst offending corner is flagged and left out of its neighbours' fits, and the test
    runs again until none exceeds the tolerance: one slip does not drag its neighbours in.
    A missing corner (NaN, one the refinement dropped) is flagged and fits no neighbour.
    """
    pixels = corners.reshape(-1, 2).astype(np.float64)
    jj, ii = np.divmod(np.arange(cols * rows), cols)
    bad = ~np.isfinite(pixels).all(axis=1)
    while not bad.all():
        error = np.zeros(cols * rows)
        for k in np.flatnonzero(~bad):
            found = _predicted(pixels, ii, jj, k, ~bad)
            if found is not None:
                error[k] = np.linalg.norm(found[0] - pixels[k]) / found[1]
        worst = int(np.argmax(error))
        if not error[worst] > tolerance:
            break
        bad[worst] = True
    return bad


def grid_is_consistent(corners: np.ndarray, cols: int, rows: int,
                       tolerance: float = GRID_TOLERANCE) -> bool:
    """True when no corner is off its grid line (:func:`inconsistent_corners`)."""
    return not inconsistent_corners(corners, cols, rows, tolerance).any()


def find_sb(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """``cv2.findChessboardCornersSB`` (exhaustive, accuracy flags): corners (N, 2) in
    OpenCV's order, or None."""
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=flags)
    return corners if found else None


def detect_classic(gray: np.ndarray, cols: int, rows: int) -> Refinement | None:
    """``cv2.findChessboardCorners``, then :func:`refine_corners_with_status`: the corners in
    OpenCV's order with each one's status, or None where OpenCV finds no board."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if not found:
        return None
    return refine_corners_with_status(gray, corners.reshape(-1, 2), cols, rows)


def find_classic_partial(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """The corners (N, 2) of :func:`detect_classic`, NaN where the refinement dropped one (a
    tracker can do with fewer corners), or None where OpenCV finds no board."""
    detection = detect_classic(gray, cols, rows)
    return None if detection is None else detection.corners


def find_classic(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """The corners (N, 2) of :func:`detect_classic` in OpenCV's order, or None where it finds
    no board or drops a corner (a calibration wants every corner refined, the grid check
    every corner present; :func:`detect_classic` gives the others and the statuses)."""
    detection = detect_classic(gray, cols, rows)
    if detection is None or not detection.complete:
        return None
    return detection.corners


def checked_grid(corners: np.ndarray | None, cols: int, rows: int,
                 drop_inconsistent: bool = False) -> np.ndarray | None:
    """A finder's corners as float64 (N, 2) if their grid is consistent, else None; with
    ``drop_inconsistent`` only the offending corners are set to NaN (a tracker can do with
    fewer corners; a calibration wants none wrong)."""
    if corners is None:
        return None
    corners = corners.reshape(-1, 2).astype(np.float64)
    bad = inconsistent_corners(corners, cols, rows)
    if not bad.any():
        return corners
    if not drop_inconsistent or bad.all():
        return None
    corners[bad] = np.nan
    return corners


def compare_with_truth(corners: np.ndarray | None, truth_px: np.ndarray, cols: int, rows: int
                       ) -> Detection:
    """A checked grid (or None) ordered against the analytic corners (N, 2; NaN where unseen),
    with its error."""
    if corners is None:
        return Detection(found=False, corners=None)
    ordered = order_against_truth(corners, truth_px, cols, rows)
    known = np.isfinite(truth_px).all(axis=1)
    err = np.linalg.norm(ordered[known] - truth_px[known], axis=1)
    return Detection(found=True, corners=ordered, error_mean_px=float(err.mean()),
                     error_max_px=float(err.max()))


def noisy_truth(truth_px: np.ndarray, sigma_px: float, rng: np.random.Generator) -> Detection:
    """Ground-truth corners plus N(0, sigma^2) noise per coordinate; only fully seen boards."""
    if not np.isfinite(truth_px).all():
        return Detection(found=False, corners=None)
    corners = truth_px + rng.normal(0.0, sigma_px, size=truth_px.shape)
    err = np.linalg.norm(corners - truth_px, axis=1)
    return Detection(found=True, corners=corners, error_mean_px=float(err.mean()),
                     error_max_px=float(err.max()))
