"""Corners in real photographs, where no truth orders them.

A checkerboard detector lists a board's corners in one of the four orders of its grid
(:func:`omnisynth.validate.detection.checkerboard.grid_orderings`; eight for a square grid,
whose transposes OpenCV also returns: :func:`orderings`). Without a truth, the order
is made canonical so that the object points describe the board as it is printed
(render/targets/checkerboard.py): +x along a row, +y down a column, the face towards the
camera, which in the image makes the row direction turn clockwise into the column direction,

    (c1 - c0) x (c_cols - c0) > 0     (image axes: x right, y down),

and puts the black square of the board's first corner, square (0, 0) between corners 0, 1,
cols and cols + 1, darker than its neighbour square (1, 0). A calibration does not need
this (a mirrored order is the board seen from behind, which a pose can express), but the twin,
which renders the board with the recovered poses, does. Fiducial targets give ids, which need
no ordering.

A view is kept when the detector finds the whole board (a checkerboard) or at least
:data:`~omnisynth.validate.detection.observe.MIN_VIEW_CORNERS` ids not on one line (a fiducial
target) inside the image circle; every image gets a record saying what was found or why not.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from omnisynth.render.targets import Checkerboard, Target
from omnisynth.validate.detection.checkerboard import checked_grid, grid_orderings
from omnisynth.validate.detection.observe import MIN_VIEW_CORNERS, detection_workers, usable
from omnisynth.validate.detection.registry import (
    checkerboard_detector,
    checkerboard_detectors,
    fiducial_detector,
)
from omnisynth.validate.photos.image_circle import ImageCircle
from omnisynth.validate.photos.images import Photo
from omnisynth.validate.records import View


@dataclass
class ImageRecord:
    """What one detector found in one image: ``corners`` found (0: none), and ``reason``
    where the image gives no view (None: it gives one)."""

    image: str
    detector: str
    corners: int = 0
    reason: str | None = None
    points: np.ndarray | None = field(default=None, repr=False)  # (N, 2) kept corners
    ids: np.ndarray | None = field(default=None, repr=False)  # (N,) their target ids

    @property
    def used(self) -> bool:
        return self.reason is None

    def record(self) -> dict:
        return {"image": self.image, "detector": self.detector, "corners": self.corners,
                "view": self.used, "reason": self.reason}


def _square_value(gray: np.ndarray, quad: np.ndarray) -> float:
    """Mean grey of the four pixels nearest the middle of each half-diagonal of a square
    (N=4 corners): inside the square, clear of its edges."""
    centre = quad.mean(axis=0)
    samples = 0.5 * (quad + centre)
    h, w = gray.shape
    ij = np.clip(np.rint(samples).astype(int), 0, [w - 1, h - 1])
    return float(gray[ij[:, 1], ij[:, 0]].mean())


def orderings(cols: int, rows: int) -> list[np.ndarray]:
    """Every order a detector may list a cols x rows grid in: the four of
    :func:`~omnisynth.validate.detection.checkerboard.grid_orderings`, and for a square grid
    the four transposed ones too (OpenCV returns those when cols == rows)."""
    out = list(grid_orderings(cols, rows))
    if cols == rows:
        transposed = np.arange(cols * rows).reshape(rows, cols).T.ravel()
        out += [transposed[perm] for perm in grid_orderings(cols, rows)]
    return out


def canonical_order(corners: np.ndarray, gray: np.ndarray, cols: int, rows: int
                    ) -> np.ndarray:
    """A full board's corners (N, 2) in the printed board's order (module docstring)."""
    best = None
    for perm in orderings(cols, rows):
        grid = np.empty_like(corners)
        grid[perm] = corners
        g = grid.reshape(rows, cols, 2)
        d_row, d_col = g[0, 1] - g[0, 0], g[1, 0] - g[0, 0]
        if d_row[0] * d_col[1] - d_row[1] * d_col[0] <= 0:
            continue  # the board seen from behind: a mirrored order
        first = _square_value(gray, np.array([g[0, 0], g[0, 1], g[1, 1], g[1, 0]]))
        second = _square_value(gray, np.array([g[0, 1], g[0, 2], g[1, 2], g[1, 1]])
                               ) if cols > 2 else np.inf
        contrast = second - first  # > 0: square (0, 0) is the darker, the black one
        if best is None or contrast > best[0]:
            best = (contrast, grid)
    if best is None:  # no order turns clockwise (a degenerate detection): keep the detector's
        return corners
    return best[1]


def detect_photo(photo: Photo, target: Target, detector: str, circle: ImageCircle
                 ) -> ImageRecord:
    """One image through ``detector`` (a checkerboard detector's name, or the fiducial
    target's type): the record, with the view's corners when it gives one."""
    if isinstance(target, Checkerboard):
        cols, rows = target.inner_corners
        found = checkerboard_detector(detector).find(photo.gray, cols, rows)
        if found is None:
            return ImageRecord(photo.name, detector, reason=f"no board found by {detector}")
        corners = checked_grid(found, cols, rows)
        if corners is None:
            return ImageRecord(photo.name, detector, corners=cols * rows,
                               reason="board found, but a corner is away from where its neighbours "
                                      "put it (the grid check)")
        outside = int((~circle.contains(corners)).sum())
        if outside:
            return ImageRecord(photo.name, detector, corners=cols * rows,
                               reason=f"{outside} corner(s) outside the image circle")
        ordered = canonical_order(corners, photo.gray, cols, rows)
        return ImageRecord(photo.name, detector, corners=cols * rows, points=ordered,
                           ids=np.arange(cols * rows))
    found = fiducial_detector(target.TYPE).find(photo.gray, target)
    if not found.found:
        return ImageRecord(photo.name, detector, reason=f"no {target.TYPE} tag read")
    inside = circle.contains(found.corners)
    ids, points = found.ids[inside], found.corners[inside]
    n = len(found.ids)
    if not usable(target.object_points()[ids]):
        return ImageRecord(photo.name, detector, corners=n,
                           reason=f"{len(ids)} corner(s) inside the image circle: at least "
                                  f"{MIN_VIEW_CORNERS}, not on one line, needed")
    return ImageRecord(photo.name, detector, corners=n, points=points, ids=ids)


def detectors_for(target: Target) -> tuple[str, ...]:
    """Every detector that reads ``target``: the checkerboard detectors, or the fiducial
    target's own."""
    if isinstance(target, Checkerboard):
        return checkerboard_detectors()
    return (target.TYPE,)


def view_of(record: ImageRecord, target: Target) -> View:
    """The calibration view of a record that gives one."""
    return View(record.image, target.object_points()[record.ids], record.points,
                corner_ids=None if isinstance(target, Checkerboard) else record.ids)


def detect_photos(photos: list[Photo], target: Target, detector: str, circle: ImageCircle,
                  compare: tuple[str, ...] = (),
                  progress: Callable[[str, bool], None] | None = None
                  ) -> tuple[list[View], dict[str, list[ImageRecord]]]:
    """Views from ``detector`` and every image's record per detector run (``detector`` and
    those in ``compare``); ``progress(image, gave a view)`` after each image, in the images'
    order. The images are searched in threads, one per core
    (:func:`omnisynth.validate.detection.observe.detection_workers`: OpenCV releases the GIL
    in its calls), their results taken in order, as one thread would give them."""
    names = [detector, *[d for d in compare if d != detector]]
    records: dict[str, list[ImageRecord]] = {d: [] for d in names}
    views = []

    def found(photo: Photo) -> list[ImageRecord]:
        return [detect_photo(photo, target, name, circle) for name in names]

    threads = max(1, min(detection_workers(), len(photos)))
    with ThreadPoolExecutor(threads, thread_name_prefix="omnisynth-detect") as pool:
        for photo, per_detector in zip(photos, pool.map(found, photos), strict=True):
            for name, rec in zip(names, per_detector, strict=True):
                records[name].append(rec)
                if name == detector and rec.used:
                    views.append(view_of(rec, target))
            if progress:
                progress(photo.name, records[detector][-1].used)
    return views, records
