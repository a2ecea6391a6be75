"""Fiducial targets' corners by id with OpenCV: Kalibr AprilGrids (:func:`detect_aprilgrid`)
and OpenCV ChArUco boards (:func:`detect_charuco`).

Each returns an :class:`IdDetection`, every corner with the id its tool gives it, to be matched
to the truth by id (:mod:`omnisynth.validate.detection.observe`), never by position in a list.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from omnisynth.render.targets.aprilgrid import BORDER_BITS, CELLS, OPENCV_TO_KALIBR, tag_dictionary


@dataclass(frozen=True)
class IdDetection:
    """Corners found in one view, by id: ``ids`` (M,) the tool's corner ids (Kalibr's for an
    AprilGrid, OpenCV's ChArUco ids), ``corners`` (M, 2) OpenCV pixels; ``unknown_markers``
    counts markers whose id the target does not hold (a misread; their corners are left out)."""

    ids: np.ndarray
    corners: np.ndarray
    unknown_markers: int = 0

    @property
    def found(self) -> bool:
        return len(self.ids) > 0


def _empty(unknown: int = 0) -> IdDetection:
    return IdDetection(ids=np.zeros(0, dtype=int), corners=np.zeros((0, 2)),
                       unknown_markers=unknown)


# -- AprilGrid (Kalibr) -------------------------------------------------------------------------

TAG_CANDIDATE_DILATIONS = (0, 2)
"""Candidate passes of cv2.aruco.ArucoDetector: the image as it is, then grey-dilated by a 2x2
square. Kalibr's corner squares touch each tag diagonally, and the blur of a rendered (or
real) image joins them into one black network that ArucoDetector's contour stage cannot cut
into quads; shrinking the black by a pixel separates them. Measured on 12 views of a 6x6 grid
(4 cm tags, 18-37 px): corners found 62 % with ArucoDetector's own markers, 78 % reading its
rejected candidates again, 91 % adding the dilated pass; no false ids."""
TAG_WINDOWS = (0.2, 0.15)
"""cornerSubPix half-windows, fractions of a tag's side in its rectified patch, coarse then
fine. A tag corner is an X junction with its corner square, clean for 2 cells (0.2 of the
side) around it; the coarse pass catches candidates up to ~3 px off (the dilated pass's
quads are a pixel small), the fine one stays clear of the code cells. Measured: mean error
0.12 px, worst 0.41 px over 1588 corners, against 0.11 px and 2.3 px with 0.15 twice."""
RECTIFIED_TAG_PX = 40
"""Side of a tag in the rectified patch where its corners are refined (pixels; a larger tag
keeps its own size)."""
TAG_READ_CELL_PX = 6
TAG_MAX_WHITE_BORDER_CELLS = 2
"""A candidate is read as a tag only when at most this many of its 64 border cells read
white (Kalibr's border is 2 cells wide and black)."""
TAG_MAX_CORNER_SHIFT = 0.25
"""A candidate whose refined corner moved by more than this fraction of its side is not a
tag corner (cornerSubPix ran off to another feature)."""


def _tag_detector() -> cv2.aruco.ArucoDetector:

    params = cv2.aruco.DetectorParameters()
    params.markerBorderBits = BORDER_BITS
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
    return cv2.aruco.ArucoDetector(tag_dictionary(), params)


def tag_candidates(gray: np.ndarray) -> list[np.ndarray]:
    """Quads (4, 2) that may be tags: every marker and rejected candidate of ArucoDetector in
    each pass of TAG_CANDIDATE_DILATIONS (their ids are read again from refined corners)."""
    detector = _tag_detector()
    quads = []
    for size in TAG_CANDIDATE_DILATIONS:
        image = cv2.dilate(gray, np.ones((size, size), np.uint8)) if size else gray
        corners, _ids, rejected = detector.detectMarkers(image)
        quads += [np.asarray(q, np.float64).reshape(4, 2) for q in (*corners, *rejected)]
    return quads


def refine_tag_corners(gray: np.ndarray, quad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A tag's four corners refined by ``cv2.cornerSubPix`` in patches rectified by the tag's
    homography (a fisheye squeezes and shears tags; a fixed window would not fit them),
    half-windows TAG_WINDOWS in turn, each pass re-fitting the homography; and a mask (4,) of
    the corners that converged (cornerSubPix hands back its starting point when the corner
    ran out of its window: such a corner keeps its candidate position and is not used)."""
    image = gray.astype(np.float32)
    quad = np.asarray(quad, np.float64).copy()
    # at least the tag's own size: a patch smaller than the tag would alias its edges
    longest = np.linalg.norm(quad - np.roll(quad, 1, axis=0), axis=1).max()
    side = max(RECTIFIED_TAG_PX, int(np.ceil(longest)) if np.isfinite(longest) else 0)
    canon = np.array([[0, 0], [side, 0], [side, side], [0, side]], np.float64)
    size = int(round(0.8 * side))
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    converged = np.ones(4, bool)
    for fraction in TAG_WINDOWS:
        half = int(round(fraction * side))
        homography = cv2.getPerspectiveTransform(quad.astype(np.float32),
                                                 canon.astype(np.float32)).astype(np.float64)
        out = quad.copy()
        for k in range(4):
            shift = np.array([[1.0, 0, size / 2 - canon[k, 0]], [0, 1.0, size / 2 - canon[k, 1]],
                              [0, 0, 1]])
            h = shift @ homography
            patch = cv2.warpPerspective(image, h, (size, size), flags=cv2.INTER_CUBIC)
            start = np.array([[[size / 2, size / 2]]], np.float32)
            # cornerSubPix writes into its input: compare with a copy
            refined = cv2.cornerSubPix(patch, start.copy(), (half, half), (-1, -1), criteria)
            if np.array_equal(refined, start):
                converged[k] = False
                continue
            out[k] = cv2.perspectiveTransform(refined.astype(np.float64).reshape(1, 1, 2),
                                              np.linalg.inv(h)).reshape(2)
        quad = out
    return quad, converged


def read_tag(gray: np.ndarray, quad: np.ndarray) -> tuple[int, int] | None:
    """(id, rotation) of the 36h11 tag with a 2-cell border inside ``quad``, None if none.

    The 10 x 10 cells are sampled through the quad's homography (the middle half of each
    cell), thresholded half-way between the darkest and brightest cells, the border must be
    black (TAG_MAX_WHITE_BORDER_CELLS) and the 6 x 6 code is identified by OpenCV's
    dictionary (``Dictionary.identify``, the detector's default error correction rate).
    ``rotation`` is OpenCV's: the corners in OpenCV's order are ``np.roll(quad, rotation)``.
    """

    ppc = TAG_READ_CELL_PX
    side = CELLS * ppc
    canon = np.float32([[0, 0], [side, 0], [side, side], [0, side]])
    if not np.isfinite(quad).all() or cv2.contourArea(quad.astype(np.float32)) < CELLS**2:
        return None
    homography = cv2.getPerspectiveTransform(quad.astype(np.float32), canon)
    patch = cv2.warpPerspective(gray, homography, (side, side), flags=cv2.INTER_LINEAR)
    m = ppc // 4
    cells = patch.astype(np.float64).reshape(CELLS, ppc, CELLS, ppc)[
        :, m:ppc - m, :, m:ppc - m].mean(axis=(1, 3))
    lo, hi = np.percentile(cells, 5), np.percentile(cells, 95)
    if hi - lo < 10.0:  # no contrast: not a tag
        return None
    white = cells > (lo + hi) / 2
    b = BORDER_BITS
    border = np.ones((CELLS, CELLS), bool)
    border[b:-b, b:-b] = False
    if white[border].sum() > TAG_MAX_WHITE_BORDER_CELLS:
        return None
    ok, tag_id, rotation = tag_dictionary().identify(
        white[b:-b, b:-b].astype(np.uint8), cv2.aruco.DetectorParameters().errorCorrectionRate)
    return (int(tag_id), int(rotation)) if ok else None


def detect_tags(gray: np.ndarray) -> dict[int, np.ndarray]:
    """Kalibr-style 36h11 tags in an 8-bit image: id -> corners (4, 2) in OpenCV's order
    (its marker's top-left, top-right, bottom-right, bottom-left). A tag read from several
    candidates is kept when they agree to 0.5 px, dropped when they do not (ambiguous)."""
    found: dict[int, list[np.ndarray]] = {}
    for quad in tag_candidates(gray):
        refined, converged = refine_tag_corners(gray, quad)
        side = np.linalg.norm(refined - np.roll(refined, 1, axis=0), axis=1).mean()
        if not np.isfinite(refined).all() or (
                np.linalg.norm(refined - quad, axis=1).max() > TAG_MAX_CORNER_SHIFT * side):
            continue
        read = read_tag(gray, refined)
        if read is None:
            continue
        tag_id, rotation = read
        refined[~converged] = np.nan
        found.setdefault(tag_id, []).append(np.roll(refined, rotation, axis=0))
    out = {}
    for tag_id, quads in found.items():
        # one tag from several candidates: each corner from those that converged, kept when
        # they agree to 0.5 px; candidates that disagree make the tag ambiguous: dropped
        stack = np.stack(quads)  # (candidates, 4, 2), NaN where a corner did not converge
        merged = np.full((4, 2), np.nan)
        for k in range(4):
            points = stack[:, k][np.isfinite(stack[:, k]).all(axis=1)]
            if len(points):
                merged[k] = np.median(points, axis=0)
                if np.linalg.norm(points - merged[k], axis=1).max() > 0.5:
                    break
        else:
            out[tag_id] = merged
    return out


def detect_aprilgrid(gray: np.ndarray, grid: Any) -> IdDetection:
    """An AprilGrid's corners by Kalibr's point id (``grid``: render.targets.AprilGrid).

    Each tag's OpenCV corner k is Kalibr's corner OPENCV_TO_KALIBR[k] of that tag
    (render/targets/aprilgrid.py); a tag id the grid does not hold is a misread, counted in
    ``unknown_markers``."""

    ids, corners, unknown = [], [], 0
    for tag_id, quad in sorted(detect_tags(gray).items()):
        if tag_id >= grid.tag_count:
            unknown += 1
            continue
        ids.append(grid.tag_corner_ids(tag_id)[list(OPENCV_TO_KALIBR)])
        corners.append(quad)
    if not ids:
        return _empty(unknown)
    ids_all, pts = np.concatenate(ids), np.concatenate(corners)
    keep = np.isfinite(pts).all(axis=1)  # corners whose refinement did not converge
    ids_all, pts = ids_all[keep], pts[keep]
    order = np.argsort(ids_all)
    return IdDetection(ids=ids_all[order], corners=pts[order], unknown_markers=unknown)


# -- ChArUco (OpenCV) ---------------------------------------------------------------------------


CHARUCO_TRY_REFINE_MARKERS = True
"""CharucoParameters.tryRefineMarkers: look again for the markers the board's layout predicts
(OpenCV's refineDetectedMarkers). Measured on 12 views of scenes/charuco_calib.toml's board:
ChArUco corners found 68 % -> 90 %, mean error 0.098 -> 0.104 px, worst 0.44 -> 0.55 px.
OpenCV's own corner refinement is kept: refining again in patches rectified by the local
homography (as the checkerboard's classic detector does) changed the mean error by under
0.01 px there."""


def detect_charuco(gray: np.ndarray, board: Any) -> IdDetection:
    """A ChArUco board's corners by OpenCV's ChArUco id (``board``: render.targets.Charuco),
    from ``cv2.aruco.CharucoDetector`` (OpenCV's default detector parameters,
    CHARUCO_TRY_REFINE_MARKERS): its ``charucoIds`` are the ids; markers whose id the board
    does not hold are counted in ``unknown_markers``."""
    params = cv2.aruco.CharucoParameters()
    params.tryRefineMarkers = CHARUCO_TRY_REFINE_MARKERS
    opencv_board = board.opencv_board()
    detector = cv2.aruco.CharucoDetector(opencv_board, params)
    corners, ids, _marker_corners, marker_ids = detector.detectBoard(gray)
    known = set(opencv_board.getIds().ravel().tolist())
    unknown = 0 if marker_ids is None else sum(
        int(m) not in known for m in np.ravel(marker_ids))
    if ids is None or corners is None or len(ids) == 0:
        return _empty(unknown)
    ids = np.ravel(ids).astype(int)
    corners = np.asarray(corners, np.float64).reshape(-1, 2)
    order = np.argsort(ids)
    return IdDetection(ids=ids[order], corners=corners[order], unknown_markers=unknown)
