"""Checkerboard corners with OpenCV, ordered against the ground truth (fiducial targets:
:mod:`omnisynth.validate.detection.fiducial`; the detectors by name:
:mod:`omnisynth.validate.detection.registry`).

Two checkerboard detectors are offered:

* ``sb``: ``cv2.findChessboardCornersSB`` (exhaustive, accuracy flags; the image
  histogram-equalised only where that finds no board, :func:`find_sb`);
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

import threading
from dataclasses import dataclass

import cv2
import numpy as np

from omnisynth.validate.detection.homographies import fit_homographies, transform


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


MAX_MOSAIC_ROWS = 30000
"""Rows of one resampled mosaic of patches: ``cv2.remap`` takes maps below SHRT_MAX (32767)
rows (modules/imgproc/src/imgwarp.cpp)."""


def _neighbourhood_homographies(grid: np.ndarray, spacing: np.ndarray
                                ) -> tuple[np.ndarray, np.ndarray]:
    """For each corner (j, i) of ``grid`` (rows, cols, 2), the homography (rows * cols, 3, 3)
    taking its up to 3 x 3 grid neighbourhood onto a regular grid of ``spacing[j, i]``
    pixels, corner (j + dj, i + di) at (s (di + 1.5), s (dj + 1.5)); and where it exists."""
    rows, cols = grid.shape[:2]
    src = np.full((rows, cols, 9, 2), np.nan)
    dst = np.zeros((rows, cols, 9, 2))
    offsets = [(dj, di) for dj in (-1, 0, 1) for di in (-1, 0, 1)]
    padded = np.full((rows + 2, cols + 2, 2), np.nan)
    padded[1:-1, 1:-1] = grid
    for k, (dj, di) in enumerate(offsets):
        src[:, :, k] = padded[1 + dj:rows + 1 + dj, 1 + di:cols + 1 + di]
        dst[:, :, k, 0] = spacing * (di + 1.5)
        dst[:, :, k, 1] = spacing * (dj + 1.5)
    src, dst = src.reshape(-1, 9, 2), dst.reshape(-1, 9, 2)
    return fit_homographies(src, dst, np.isfinite(src).all(axis=2))


def _window_margin(half_window: np.ndarray) -> np.ndarray:
    """Pixels around a patch's centre that cornerSubPix can read: a start moves at most a
    half-window before it counts as not converged, and the window around it reaches another
    half-window plus the one-pixel border of its gradients; one more for the interpolation."""
    return 2 * half_window + 3


CELL_STEP = 8
"""Cell sizes of the mosaic are rounded up to a multiple of this (pixels): patches of many
sizes share a few mosaics, each wasting at most this many rows and columns per cell (16 left
cells of 80 px where 71 were read: on the default dataset 8 resamples fewer pixels, 1.5 ms of
about 13 ms a view less, corners within 1.7e-4 px of 16's)."""


def _refine_cells(image: np.ndarray, inverse: np.ndarray, size: np.ndarray,
                  half_window: np.ndarray, cell: int) -> tuple[np.ndarray, np.ndarray]:
    """cornerSubPix in the central ``cell`` x ``cell`` pixels of n patches (patch size
    ``size``, patch-to-image homographies ``inverse`` (n, 3, 3)), resampled into one mosaic of
    n cells stacked in rows; returns the refined points in the image and where cornerSubPix
    converged."""
    n = len(inverse)
    offset = (size // 2 - cell // 2).astype(np.float32)  # cell pixel x is patch x + offset
    # the homography from cell pixels: patch x = cell x + offset, then ``inverse``
    to_cell = np.tile(np.eye(3), (n, 1, 1))
    to_cell[:, :2, 2] = offset[:, None]
    h = (inverse @ to_cell).astype(np.float32)  # maps in float32, as remap takes them
    yy, xx = np.divmod(np.arange(cell * cell, dtype=np.float32), np.float32(cell))
    mapped = h @ np.stack([xx, yy, np.ones_like(xx)])  # (n, 3, cell^2), x fastest
    with np.errstate(divide="ignore", invalid="ignore"):
        map_x = (mapped[:, 0] / mapped[:, 2]).reshape(-1, cell)
        map_y = (mapped[:, 1] / mapped[:, 2]).reshape(-1, cell)
    mosaic = cv2.remap(image, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=0)
    stack = cell * np.arange(n)
    centre = size / 2 - offset  # the patch centre in its cell
    begin = np.stack([centre, centre + stack], axis=1).astype(np.float32)
    moved = np.full_like(begin, np.nan)
    for hw in np.unique(half_window):
        these = half_window == hw
        moved[these] = cv2.cornerSubPix(mosaic, begin[these].reshape(-1, 1, 2).copy(),
                                        (int(hw), int(hw)), (-1, -1),
                                        _SUBPIX_CRITERIA).reshape(-1, 2)
    ok = ~(moved == begin).all(axis=1) & np.isfinite(moved).all(axis=1)
    local = moved.astype(np.float64) + np.stack([offset, offset - stack], axis=1)
    refined = transform(inverse, local)
    return refined, ok & np.isfinite(refined).all(axis=1)


def _refine_in_patches(image: np.ndarray, points: np.ndarray, homographies: np.ndarray,
                       spacing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One pass of cornerSubPix in each corner's rectified patch, all corners at once.

    Corner k's patch (3 s_k pixels a side, s_k = ``spacing[k]``) is the image resampled
    (bicubic, black outside the image) through its homography shifted to put the corner at
    the patch centre, exactly as ``cv2.warpPerspective`` would write it; cornerSubPix runs
    there from the centre with a half-window of 0.4 s_k. Only the part of each patch that
    cornerSubPix can read (:func:`_window_margin` around the centre) is resampled, into one
    cell of a mosaic (one ``cv2.remap`` for all corners, cells on the patches' own integer
    pixels), and cornerSubPix runs once per half-window over the mosaic. Returns the
    refined points mapped back (N, 2) and where cornerSubPix converged (:func:`_subpix`'s
    rule)."""
    size = 3 * spacing
    half_window = np.rint(0.4 * spacing).astype(int)
    margin = _window_margin(half_window)
    q = transform(homographies, points)
    shifted = homographies.copy()
    shifted[:, :2] += (size[:, None] / 2 - q)[:, :, None] * homographies[:, 2:3, :]
    inverse = np.linalg.inv(shifted)
    refined = np.full_like(points, np.nan)
    converged = np.zeros(len(points), dtype=bool)
    cells = CELL_STEP * -(-(2 * margin + 1) // CELL_STEP)  # a few cell sizes, not one each
    for cell in np.unique(cells):
        members = np.flatnonzero(cells == cell)
        for first in range(0, len(members), max(1, MAX_MOSAIC_ROWS // int(cell))):
            chosen = members[first:first + MAX_MOSAIC_ROWS // int(cell)]
            refined[chosen], converged[chosen] = _refine_cells(
                image, inverse[chosen], size[chosen], half_window[chosen], int(cell))
    return refined, converged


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

    The homographies are fitted as one batch (:mod:`.homographies`) and the patches of one
    size resampled and refined as one mosaic (:func:`_refine_in_patches`): the same
    operations as one OpenCV call per corner, without the calls' cost.

    No corner is kept unrefined. Where the patch refinement fails (no homography, or a pass
    whose cornerSubPix does not converge, :func:`_subpix`), the corner is refined in the image
    from OpenCV's corner with a half-window of 0.4 x its smallest distance to a 4-neighbour
    (it cannot reach a neighbouring corner) and marked :data:`REFINED_IN_IMAGE`; where that
    fails too it is NaN and marked :data:`DROPPED`.
    """
    grid = corners.reshape(rows, cols, 2).astype(np.float64)
    image = gray.astype(np.float32)
    smallest, largest = _neighbour_distances(grid)
    sizes = np.maximum(spacing, np.ceil(largest)).astype(int)
    homographies, in_patch = _neighbourhood_homographies(grid, sizes)
    sizes, points = sizes.ravel(), grid.reshape(-1, 2).copy()
    for _ in range(iterations):
        chosen = np.flatnonzero(in_patch)
        refined, converged = _refine_in_patches(image, points[chosen], homographies[chosen],
                                                sizes[chosen])
        points[chosen] = refined
        in_patch[chosen[~converged]] = False
    out = np.where(in_patch[:, None], points, np.nan)
    status = np.where(in_patch, REFINED_IN_PATCH, DROPPED)
    for k in np.flatnonzero(~in_patch):
        if not np.isfinite(smallest.ravel()[k]):  # no neighbour to size a window by
            continue
        half_window = max(2, int(round(0.4 * smallest.ravel()[k])))
        point = _subpix(image, grid.reshape(-1, 2)[k], half_window)
        if point is not None:
            out[k], status[k] = point, REFINED_IN_IMAGE
    return Refinement(out, status)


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


def _neighbour_sets(ii: np.ndarray, jj: np.ndarray, usable: np.ndarray, reach: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """For every corner, the indices (N, (2 reach + 1)^2 - 1) of its grid neighbours within
    ``reach`` squares (-1 outside the grid) and which of them are usable."""
    cols, rows = int(ii.max()) + 1, int(jj.max()) + 1
    offsets = [(dj, di) for dj in range(-reach, reach + 1) for di in range(-reach, reach + 1)
               if (dj, di) != (0, 0)]
    index = np.full((len(ii), len(offsets)), -1)
    for k, (dj, di) in enumerate(offsets):
        j, i = jj + dj, ii + di
        inside = (j >= 0) & (j < rows) & (i >= 0) & (i < cols)
        index[inside, k] = (j * cols + i)[inside]
    return index, (index >= 0) & usable[np.maximum(index, 0)]


def _row_nanmedian(values: np.ndarray) -> np.ndarray:
    """``np.nanmedian(values, axis=1)`` (NaN where a row has no finite value), by one sort:
    NumPy's own goes through masked arrays for small rows, a few hundred microseconds a call
    for the grid check's (N, 8) or (N, 24) distances."""
    ordered = np.sort(values, axis=1)  # NaN sorts last
    count = np.isfinite(values).sum(axis=1)
    rows = np.arange(len(values))
    low = ordered[rows, np.maximum(count - 1, 0) // 2]
    high = ordered[rows, np.minimum(count // 2, values.shape[1] - 1)]
    return np.where(count > 0, (low + high) / 2, np.nan)


def _predicted_all(pixels: np.ndarray, ii: np.ndarray, jj: np.ndarray, usable: np.ndarray,
                   targets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Where each corner of ``targets`` (default: the usable ones) lies by the homography
    (grid -> image) of its usable neighbours within one square (two where one gives fewer
    than 6), and the local spacing (the median distance from there to its usable
    4-neighbours); NaN where fewer than 4 neighbours remain (the homographies fitted as one
    batch, :mod:`.homographies`)."""
    targets = usable if targets is None else targets
    predicted = np.full_like(pixels, np.nan)
    spacing = np.full(len(pixels), np.nan)
    corners = np.flatnonzero(targets)
    if not len(corners):
        return predicted, spacing
    grid = np.stack([ii, jj], axis=1).astype(np.float64)
    near, use = _neighbour_sets(ii, jj, usable, 2)
    near, use = np.maximum(near[corners], 0), use[corners]
    di, dj = ii[near] - ii[corners, None], jj[near] - jj[corners, None]
    within_1 = use & (np.abs(di) <= 1) & (np.abs(dj) <= 1)
    wide = within_1.sum(axis=1) < 6  # one square gives fewer than 6: two squares
    use = np.where(wide[:, None], use, within_1)  # one fit for both reaches
    homography, ok = fit_homographies(grid[near], pixels[near], use)
    ok &= use.sum(axis=1) >= 4
    where = transform(homography, grid[corners])
    predicted[corners[ok]] = where[ok]
    adjacent = use & (np.abs(di) + np.abs(dj) == 1)
    distance = np.linalg.norm(pixels[near] - where[:, None, :], axis=2)
    distance[~adjacent] = np.nan
    median = _row_nanmedian(distance)
    spacing[corners[ok]] = np.where(np.isfinite(median), median, np.inf)[ok]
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

    The answer for the last board a thread checked is remembered (keyed by the corners'
    float64 bytes): the classic detector checks its board in :func:`reseed_slipped_corners`
    and the registry's :func:`checked_grid` then checks the same corners again (4 ms a view
    of the 13-16 ms after OpenCV's search). Only the one board: a benchmark that detects the
    same views again computes every check again.
    """
    pixels = corners.reshape(-1, 2).astype(np.float64)
    key = (pixels.tobytes(), cols, rows, float(tolerance))
    last = getattr(_last_check, "board", None)
    if last is not None and last[0] == key:
        return last[1].copy()
    bad = _inconsistent(pixels, cols, rows, tolerance)
    _last_check.board = (key, bad.copy())
    return bad


_last_check = threading.local()
"""The last board :func:`inconsistent_corners` checked in this thread, with its answer."""


def _inconsistent(pixels: np.ndarray, cols: int, rows: int, tolerance: float) -> np.ndarray:
    """:func:`inconsistent_corners` itself, on float64 corners (N, 2)."""
    jj, ii = np.divmod(np.arange(cols * rows), cols)
    bad = ~np.isfinite(pixels).all(axis=1)
    while not bad.all():
        predicted, spacing = _predicted_all(pixels, ii, jj, ~bad)
        error = np.linalg.norm(predicted - pixels, axis=1) / spacing
        error = np.where(np.isfinite(error), error, 0.0)
        worst = int(np.argmax(error))
        if not error[worst] > tolerance:
            break
        bad[worst] = True
    return bad


def grid_is_consistent(corners: np.ndarray, cols: int, rows: int,
                       tolerance: float = GRID_TOLERANCE) -> bool:
    """True when no corner is off its grid line (:func:`inconsistent_corners`)."""
    return not inconsistent_corners(corners, cols, rows, tolerance).any()


SB_FLAGS = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
"""The sb detector's flags (:func:`find_sb`): every seed tried (EXHAUSTIVE) and the corners
at super-resolution (ACCURACY), on the image as it is."""
SB_FALLBACK_FLAGS = SB_FLAGS | cv2.CALIB_CB_NORMALIZE_IMAGE
"""Its second try, on the histogram-equalised image, where the first finds no consistent
board."""


def find_sb(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """``cv2.findChessboardCornersSB`` with :data:`SB_FLAGS`, again with
    :data:`SB_FALLBACK_FLAGS` where that finds no board or one whose grid is not consistent
    (:func:`inconsistent_corners`): corners (N, 2) in OpenCV's order, or None.

    CALIB_CB_NORMALIZE_IMAGE is not the first try: for the SB detector it is
    ``cv2.equalizeHist`` of the whole image (modules/calib3d/src/chessboard.cpp,
    ``findChessboardCornersSB``), a lookup table whose step at a grey level is 255 x that
    level's share of the pixels. The large flat areas (paper, squares, a fisheye's unlit rim)
    get steps of many levels, their noise stretched; the edges' mid-greys, a small share,
    collapse (a rendered view: 159 distinct levels within 3 px of the corners, 34 after).
    Blur spreads the edges over more of those rare levels. Measured on the default dataset
    (25 views, ORIFL190-3): with it 22 / 6 / 0 boards found at Gaussian blur 0 / 1 / 2 px,
    mean error 0.28 px sharp; without it 24 / 24 / 24, 0.10 px sharp, 0.25 px at 2 px.
    It stays as the fallback: of BoofCV's 200-degree photographs it finds 21.jpg, which the
    first try does not (24 boards without it, 25 with the fallback, as before)."""
    inconsistent = None  # the first board found, should neither be consistent
    for flags in (SB_FLAGS, SB_FALLBACK_FLAGS):
        found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=flags)
        if not found:
            continue
        if not inconsistent_corners(corners.reshape(-1, 2), cols, rows).any():
            return corners
        inconsistent = corners if inconsistent is None else inconsistent
    return inconsistent


def detect_classic(gray: np.ndarray, cols: int, rows: int) -> Refinement | None:
    """``cv2.findChessboardCorners``, then :func:`refine_corners_with_status` (and
    :func:`reseed_slipped_corners` where a corner slipped): the corners in OpenCV's order with
    each one's status, or None where OpenCV finds no board."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if not found:
        return None
    refinement = refine_corners_with_status(gray, corners.reshape(-1, 2), cols, rows)
    return reseed_slipped_corners(gray, refinement, cols, rows) or refinement


MAX_RESEEDED_FRACTION = 0.05
"""Largest share of a board's corners :func:`reseed_slipped_corners` starts again (at least
one): a slip of OpenCV's corner search is one corner or two; more is a wrong grid, which the
grid check must refuse."""


def reseed_slipped_corners(gray: np.ndarray, refinement: Refinement, cols: int, rows: int
                           ) -> Refinement | None:
    """The board refined again with its slipped corners started where their neighbours put
    them, or None where nothing slipped or that does not give a consistent, complete grid.

    ``cv2.findChessboardCorners`` now and then returns one corner on another feature of the
    image (on a rendered fisheye board: 13.7 px off, on the outer corner of an edge square, in
    2 of 300 noise draws), and cornerSubPix then refines it there or drops it; the grid check
    rightly refuses the board, and the view is lost. Where at most
    :data:`MAX_RESEEDED_FRACTION` of the corners are off their grid
    (:func:`inconsistent_corners`) or dropped, each is started again at the position the
    homography of its good neighbours predicts, the others at their refined positions, and
    the whole board refined once more. The result is kept only if it is complete and passes
    the grid check: a board this cannot mend is refused as before."""
    corners = refinement.corners
    bad = inconsistent_corners(corners, cols, rows)
    if not bad.any() or bad.sum() > max(1, int(MAX_RESEEDED_FRACTION * len(corners))):
        return None
    jj, ii = np.divmod(np.arange(cols * rows), cols)
    predicted, _ = _predicted_all(np.where(bad[:, None], np.nan, corners), ii, jj, ~bad,
                                  targets=bad)
    if not np.isfinite(predicted[bad]).all():
        return None
    start = corners.copy()
    start[bad] = predicted[bad]
    again = refine_corners_with_status(gray, start, cols, rows)
    if not again.complete or inconsistent_corners(again.corners, cols, rows).any():
        return None
    return again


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
