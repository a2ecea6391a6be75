"""Checkerboard corners with OpenCV, ordered against the ground truth (fiducial targets:
:mod:`omnisynth.validate.detection.fiducial`; the detectors by name:
:mod:`omnisynth.validate.detection.registry`).

Two checkerboard detectors are offered:

* ``sb``: ``cv2.findChessboardCornersSB`` (exhaustive, accuracy flags);
* ``classic``: ``cv2.findChessboardCorners``, then ``cv2.cornerSubPix`` in a locally rectified
  patch around each corner (:func:`refine_corners`).

A detection whose grid is not consistent (a corner off its row or column,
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
"""Square size (pixels) of the locally rectified patch in which corners are refined."""


def refine_corners(gray: np.ndarray, corners: np.ndarray, cols: int, rows: int,
                   spacing: int = RECTIFIED_SPACING_PX, iterations: int = 2) -> np.ndarray:
    """Sub-pixel corners by ``cv2.cornerSubPix`` in a locally rectified patch.

    A fisheye squeezes and shears the squares near the image circle to a few pixels; a fixed
    window then reaches the neighbouring corners or sees mostly one edge. For each corner the
    homography H that maps its (up to 3x3) grid neighbourhood onto a regular grid of
    ``spacing`` pixels is fitted, the image is resampled through H (bicubic) into a patch
    centred on the corner, cornerSubPix runs there with a half-window of 0.4 x spacing, and the
    result is mapped back by H^-1. Two passes re-centre the patch on the refined corner.
    """
    grid = corners.reshape(rows, cols, 2).astype(np.float64)
    image = gray.astype(np.float32)
    size = 3 * spacing
    half_window = int(round(0.4 * spacing))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-5)
    out = np.empty_like(grid)
    for j in range(rows):
        for i in range(cols):
            src, dst = [], []
            for dj in (-1, 0, 1):
                for di in (-1, 0, 1):
                    if 0 <= j + dj < rows and 0 <= i + di < cols:
                        src.append(grid[j + dj, i + di])
                        dst.append((spacing * (di + 1.5), spacing * (dj + 1.5)))
            homography, _ = cv2.findHomography(np.array(src), np.array(dst), 0)
            point = grid[j, i]
            for _ in range(iterations):
                q = cv2.perspectiveTransform(point.reshape(1, 1, 2), homography).reshape(2)
                shift = np.array([[1.0, 0, size / 2 - q[0]], [0, 1.0, size / 2 - q[1]], [0, 0, 1]])
                h = shift @ homography
                patch = cv2.warpPerspective(image, h, (size, size), flags=cv2.INTER_CUBIC)
                start = np.array([[[size / 2, size / 2]]], np.float32)
                refined = cv2.cornerSubPix(patch, start, (half_window, half_window), (-1, -1),
                                           criteria)
                point = cv2.perspectiveTransform(refined.astype(np.float64).reshape(1, 1, 2),
                                                 np.linalg.inv(h)).reshape(2)
            out[j, i] = point
    return out.reshape(-1, 2)


def inconsistent_corners(corners: np.ndarray, cols: int, rows: int, tolerance: float = 0.35
                         ) -> np.ndarray:
    """Mask (N,) of corners off their grid line: every corner of a row or column triple whose
    second difference exceeds ``tolerance`` x the local spacing (a detector's misplaced corner;
    fisheye curvature gives far less, about spacing / radius of curvature)."""
    grid = corners.reshape(rows, cols, 2)
    bad = np.zeros((rows, cols), bool)
    for axis in (0, 1):
        if grid.shape[axis] < 3:
            continue
        d1 = np.diff(grid, axis=axis)
        d2 = np.linalg.norm(np.diff(d1, axis=axis), axis=-1)
        step = np.linalg.norm(d1, axis=-1)
        local = np.minimum(np.delete(step, -1, axis=axis), np.delete(step, 0, axis=axis))
        fail = d2 > tolerance * local  # centred on the middle corner of each triple
        for shift in (0, 1, 2):
            pad = [(0, 0), (0, 0)]
            pad[axis] = (shift, 2 - shift)
            bad |= np.pad(fail, pad)
    return bad.ravel()


def grid_is_consistent(corners: np.ndarray, cols: int, rows: int, tolerance: float = 0.35
                       ) -> bool:
    """True when no corner is off its grid line (:func:`inconsistent_corners`)."""
    return not inconsistent_corners(corners, cols, rows, tolerance).any()


def find_sb(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """``cv2.findChessboardCornersSB`` (exhaustive, accuracy flags): corners (N, 2) in
    OpenCV's order, or None."""
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCornersSB(gray, (cols, rows), flags=flags)
    return corners if found else None


def find_classic(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    """``cv2.findChessboardCorners``, then :func:`refine_corners`: corners (N, 2) in OpenCV's
    order, or None."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    return refine_corners(gray, corners.reshape(-1, 2), cols, rows) if found else None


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
