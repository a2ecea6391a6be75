"""Observed views of a dataset: detected corners (or noisy ground truth) ready to calibrate.

Checkerboards are found by the grid detectors (``classic``, ``sb``) and put in the truth's
order (:mod:`omnisynth.validate.detection.checkerboard`). Fiducial targets are found by their
own detector, by id: ``aprilgrid`` (Kalibr's ids, :func:`~.fiducial.detect_aprilgrid`) and
``charuco`` (OpenCV's ChArUco ids, :func:`~.fiducial.detect_charuco`); a
detected corner is matched to the truth by its id, never by its place in a list, and a view
calibrates with the object points of the ids found.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from omnisynth.core.workers import usable_cores
from omnisynth.validate.dataset.load import Dataset, TargetView
from omnisynth.validate.detection.checkerboard import Detection, noisy_truth
from omnisynth.validate.detection.fiducial import IdDetection
from omnisynth.validate.detection.registry import (
    checkerboard_detectors,
    detect_view,
    fiducial_detector,
)
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.records import View

ANGLE_BIN_DEG = 15.0
"""Width of the off-axis angle bins of the detection error (report.json, report.md)."""
MIN_VIEW_CORNERS = 8
"""Fewest corners, not all on one line, for a fiducial view to calibrate with (a plane's pose
from rays needs 4; 8 leaves the solver's initialisation, which lifts them, some margin)."""


@dataclass
class DetectorStats:
    """A detector's results against the truth: ``per_view`` (report.json), and for fiducial
    detectors each matched corner's off-axis angle and pixel error (``corners``)."""

    detector: str
    per_view: dict[str, dict] = field(default_factory=dict)
    corners: list[tuple[float, float]] = field(default_factory=list)  # (angle deg, error px)

    @property
    def fiducial(self) -> bool:
        return fiducial_detector(self.detector) is not None

    def summary(self) -> dict:
        found = [v for v in self.per_view.values() if v["found"]]
        means = [v["error_mean_px"] for v in found]
        maxes = [v["error_max_px"] for v in found]
        out = {"found": len(found), "views": len(self.per_view),
               "error_mean_px": float(np.mean(means)) if found else None,
               "error_max_px": float(np.max(maxes)) if found else None}
        if self.fiducial:
            out.update(self._id_summary())
        return out

    def _id_summary(self) -> dict:
        """Found rate (ids found / ids valid in the truth), false ids and the error against
        the off-axis angle, over every corner of every view."""
        valid = sum(v["ids_valid"] for v in self.per_view.values())
        matched = sum(v["ids_found"] for v in self.per_view.values())
        errors = np.array([e for _, e in self.corners])
        angles = np.array([a for a, _ in self.corners])
        bins = []
        if len(angles):
            for k in range(int(np.floor(angles.max() / ANGLE_BIN_DEG)) + 1):
                lo, hi = k * ANGLE_BIN_DEG, (k + 1) * ANGLE_BIN_DEG
                inside = (angles >= lo) & (angles < hi)
                if inside.any():
                    bins.append({"angle_deg": [lo, hi], "corners": int(inside.sum()),
                                 "error_mean_px": float(errors[inside].mean()),
                                 "error_max_px": float(errors[inside].max())})
        return {"target_type": self.detector, "ids_valid": int(valid),
                "ids_found": int(matched),
                "found_rate": matched / valid if valid else None,
                "false_ids": int(sum(v["false_ids"] for v in self.per_view.values())),
                "corner_error_mean_px": float(errors.mean()) if len(errors) else None,
                "corner_error_max_px": float(errors.max()) if len(errors) else None,
                "error_by_angle": bins}


def _gray(view: TargetView) -> np.ndarray:
    image = cv2.imread(str(view.image), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValidationError(f"{view.image}: missing or not an image")
    return image


def off_axis_deg(view: TargetView) -> np.ndarray:
    """Angle (N,) between each true corner's ray and the optical axis, degrees."""
    points = view.object_points @ view.T_cam_target[:3, :3].T + view.T_cam_target[:3, 3]
    cos = points[:, 2] / np.linalg.norm(points, axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def match_by_id(view: TargetView, detection: IdDetection) -> dict:
    """A fiducial detection against the truth, by id: the per-view entry of report.json and,
    under ``_matched``, the rows of the truth found (valid) with their pixel errors.

    A found id is *false* when the truth has no such id or says the corner is not visible
    (outside the image or the valid region, behind the board); each marker whose id the
    target does not hold counts as 4 false ids (AprilGrid tags; one per ChArUco marker, whose
    corners are not its ids)."""
    row_of = {int(i): k for k, i in enumerate(view.ids)}
    rows = np.array([row_of.get(int(i), -1) for i in detection.ids], dtype=int)
    known = rows >= 0
    good = known.copy()
    good[known] = view.corners_valid[rows[known]]
    per_marker = 4 if view.target_type == "aprilgrid" else 1
    false = int((~good).sum()) + per_marker * detection.unknown_markers
    errors = np.linalg.norm(detection.corners[good] - view.corners_px[rows[good]], axis=1)
    return {"found": bool(good.any()), "ids_found": int(good.sum()),
            "ids_valid": int(view.corners_valid.sum()), "false_ids": false,
            "error_mean_px": float(errors.mean()) if len(errors) else None,
            "error_max_px": float(errors.max()) if len(errors) else None,
            "_matched": (rows[good], errors, good)}


def usable(object_points: np.ndarray) -> bool:
    """Enough corners, not all on one line, to calibrate with."""
    if len(object_points) < MIN_VIEW_CORNERS:
        return False
    xy = object_points[:, :2] - object_points[:, :2].mean(axis=0)
    s = np.linalg.svd(xy, compute_uv=False)
    return bool(s[-1] > 1e-6 * s[0])


def _fiducial_view(tv: TargetView, detection: IdDetection | None, source: str,
                   noise_sigma: float, rng: np.random.Generator) -> View | None:
    """The calibration view of a fiducial target: the ids found (object points, pixels), or
    with ``truth`` every valid corner plus noise."""
    if source == "truth":
        keep = tv.corners_valid
        pixels = tv.corners_px[keep] + rng.normal(0.0, noise_sigma, size=(int(keep.sum()), 2))
        rows = np.flatnonzero(keep)
    else:
        row_of = {int(i): k for k, i in enumerate(tv.ids)}
        pairs = [(row_of[int(i)], p) for i, p in zip(detection.ids, detection.corners,
                                                     strict=True) if int(i) in row_of]
        rows = np.array([r for r, _ in pairs], dtype=int)
        pixels = np.array([p for _, p in pairs], dtype=float).reshape(-1, 2)
    if not usable(tv.object_points[rows]):
        return None
    return View(tv.view_id, tv.object_points[rows], pixels, corner_ids=tv.ids[rows])


def detection_workers() -> int:
    """Threads that detect views side by side: the cores this process may use."""
    return usable_cores()


def observe(dataset: Dataset, source: str, detectors: tuple[str, ...] | None = None,
            noise_sigma: float = 0.0, seed: int = 0,
            progress: Callable[[str], None] | None = None, workers: int | None = None
            ) -> tuple[list[View], dict[str, DetectorStats]]:
    """Views for calibration from ``source`` ('classic', 'sb' or 'truth'), and the statistics
    of every image detector in ``detectors`` against the analytic corners.

    ``source`` and ``detectors`` name the checkerboard detectors; a fiducial target is always
    found by its own detector (its type's name in the statistics), which runs whenever the
    views come from the images or ``detectors`` asks for statistics.

    The images are read and searched in ``workers`` threads (default: one per core,
    :func:`detection_workers`), views in any order; the results are then taken in the
    dataset's order, so views, statistics, progress and the noise drawn for ``truth`` are
    those of one thread. Threads, not processes: OpenCV releases the GIL in its calls (the
    PNG decoding, the corner search, the resampling and cornerSubPix, most of a view's time),
    and a forked process hangs in OpenCV's first parallel call once the parent has used
    OpenCV's thread pool (measured here with OpenCV 5.1, pthreads back end), while a spawned
    one pays Python's and OpenCV's imports again (about 0.5 s, a view costs about 10 ms).
    """
    if detectors is None:
        detectors = checkerboard_detectors()
    if source == "truth" and not noise_sigma >= 0:
        raise ValidationError(f"--noise: must be >= 0 pixels, got {noise_sigma}")
    stats = {d: DetectorStats(d) for d in detectors}
    rng = np.random.default_rng(seed)
    views: list[View] = []

    def found(tv: TargetView) -> Any:
        return _find(tv, source, detectors)

    workers = workers or detection_workers()
    with ThreadPoolExecutor(max(1, min(workers, len(dataset.views))),
                            thread_name_prefix="omnisynth-detect") as pool:
        for tv, raw in zip(dataset.views, pool.map(found, dataset.views), strict=True):
            if fiducial_detector(tv.target_type) is not None:
                view = _observe_fiducial(tv, raw, source, detectors, noise_sigma, rng, stats)
            else:
                view = _observe_checkerboard(tv, raw, source, detectors, noise_sigma, rng,
                                             stats)
            if view is not None:
                views.append(view)
            if progress:
                progress(tv.view_id)
    if all(fiducial_detector(tv.target_type) is not None for tv in dataset.views):
        stats = {k: v for k, v in stats.items() if v.fiducial}  # no checkerboard to report
    return views, stats


def _find(tv: TargetView, source: str, detectors: tuple[str, ...]) -> Any:
    """The image work of one view (thread-safe: it reads only the view): a fiducial
    target's IdDetection, or a checkerboard's Detection by detector name (the ones of
    ``detectors``, and ``source`` unless it is the truth); None where no image is needed."""
    if fiducial_detector(tv.target_type) is not None:
        if not detectors and source == "truth":
            return None
        return fiducial_detector(tv.target_type).find(_gray(tv), tv.target)
    names = list(detectors) + ([source] if source != "truth" and source not in detectors
                               else [])
    if not names:
        return None
    gray = _gray(tv)
    cols, rows = tv.inner_corners
    return {name: detect_view(gray, tv.corners_px, cols, rows, name) for name in names}


def _observe_checkerboard(tv: TargetView, detected: dict[str, Detection] | None, source: str,
                          detectors: tuple[str, ...], noise_sigma: float,
                          rng: np.random.Generator, stats: dict[str, DetectorStats]
                          ) -> View | None:
    for name in detectors:
        det = detected[name]
        stats[name].per_view[tv.view_id] = {
            "found": det.found, "error_mean_px": det.error_mean_px,
            "error_max_px": det.error_max_px}
    if source == "truth":
        chosen = noisy_truth(tv.corners_px, noise_sigma, rng)
    else:
        chosen = detected[source]
    return View(tv.view_id, tv.object_points, chosen.corners) if chosen.found else None


def _observe_fiducial(tv: TargetView, detection: IdDetection | None, source: str,
                      detectors: tuple[str, ...], noise_sigma: float,
                      rng: np.random.Generator, stats: dict[str, DetectorStats]
                      ) -> View | None:
    name = tv.target_type
    if detection is not None:
        entry = match_by_id(tv, detection)
        rows, errors, _ = entry.pop("_matched")
        if detectors:
            s = stats.setdefault(name, DetectorStats(name))
            s.per_view[tv.view_id] = entry
            s.corners += list(zip(off_axis_deg(tv)[rows].tolist(), errors.tolist(),
                                  strict=True))
    return _fiducial_view(tv, detection, source, noise_sigma, rng)
