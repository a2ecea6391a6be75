"""The corner detectors by name: what ``--detector`` takes, what a benchmark suite's
``detector`` may be, and what :mod:`omnisynth.validate.detection.observe` runs.

============  ==============  ======================================================================
name          target          what it runs
============  ==============  ======================================================================
``classic``   checkerboard    ``cv2.findChessboardCorners``, then ``cv2.cornerSubPix`` in a locally
                              rectified patch (:func:`~.checkerboard.find_classic`)
``sb``        checkerboard    ``cv2.findChessboardCornersSB``, exhaustive, accuracy flags
``aprilgrid`` aprilgrid       Kalibr AprilGrid tags, corners by Kalibr's ids
``charuco``   charuco         OpenCV ChArUco board, corners by OpenCV's ids
============  ==============  ======================================================================

A checkerboard detector is chosen by the user; a fiducial target is always found by the
detector of its type. ``truth`` (:data:`TRUTH`) is not a detector but a source of corners: the
analytic ones plus seeded noise. Adding a detector is adding its function and one
:class:`Detector` line to :data:`DETECTORS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from omnisynth.validate.detection.checkerboard import (
    Detection,
    checked_grid,
    compare_with_truth,
    find_classic,
    find_classic_partial,
    find_sb,
)
from omnisynth.validate.detection.fiducial import IdDetection, detect_aprilgrid, detect_charuco

CHECKERBOARD = "checkerboard"
TRUTH = "truth"
"""The source of corners that is not a detector: the truth plus noise."""


@dataclass(frozen=True)
class Detector:
    """``name``; ``target``, the target type it finds; ``find``: for a checkerboard
    ``(gray, cols, rows) -> corners (N, 2) in its own order | None``, for a fiducial target
    ``(gray, target) -> IdDetection``."""

    name: str
    target: str
    find: Callable[..., np.ndarray | None] | Callable[..., IdDetection]
    find_partial: Callable[..., np.ndarray | None] | None = None
    """A checkerboard detector's corners with NaN where it lost some (None: ``find``)."""


DETECTORS: dict[str, Detector] = {d.name: d for d in (
    Detector("classic", CHECKERBOARD, find_classic, find_classic_partial),
    Detector("sb", CHECKERBOARD, find_sb),
    Detector("aprilgrid", "aprilgrid", detect_aprilgrid),
    Detector("charuco", "charuco", detect_charuco),
)}


def checkerboard_detectors() -> tuple[str, ...]:
    """The names a user may choose (``--detector``, a suite's ``detector``)."""
    return tuple(n for n, d in DETECTORS.items() if d.target == CHECKERBOARD)


def corner_sources() -> tuple[str, ...]:
    """The checkerboard detectors and :data:`TRUTH`."""
    return (*checkerboard_detectors(), TRUTH)


def fiducial_detector(target_type: str) -> Detector | None:
    """The detector of a fiducial target type, or None (a checkerboard, or unknown)."""
    return next((d for d in DETECTORS.values()
                 if d.target == target_type and d.target != CHECKERBOARD), None)


def checkerboard_detector(name: str) -> Detector:
    """The checkerboard detector ``name``, or ValueError naming the known ones."""
    detector = DETECTORS.get(name)
    if detector is None or detector.target != CHECKERBOARD:
        raise ValueError(f"detector: must be one of {', '.join(checkerboard_detectors())}, "
                         f"got {name!r}")
    return detector


def find_corners(gray: np.ndarray, cols: int, rows: int, detector: str,
                 drop_inconsistent: bool = False) -> np.ndarray | None:
    """Checkerboard ``detector`` on an 8-bit image: corners (N, 2) in its own order, or None
    where it finds none or their grid is not consistent
    (:func:`~omnisynth.validate.detection.checkerboard.checked_grid`); with
    ``drop_inconsistent`` a corner the detector lost or the grid check refuses is NaN and the
    others are kept (a tracker's board)."""
    chosen = checkerboard_detector(detector)
    finder = chosen.find_partial if drop_inconsistent and chosen.find_partial else chosen.find
    return checked_grid(finder(gray, cols, rows), cols, rows, drop_inconsistent)


def detect_view(gray: np.ndarray, truth_px: np.ndarray, cols: int, rows: int, detector: str
                ) -> Detection:
    """Detect one board and compare with the analytic corners (N, 2; NaN where unseen)."""
    return compare_with_truth(find_corners(gray, cols, rows, detector), truth_px, cols, rows)
