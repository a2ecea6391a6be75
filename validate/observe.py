"""Observed views of a dataset: detected corners (or noisy ground truth) ready to calibrate."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import cv2
import numpy as np

from omnisynth.validate.data import Dataset, TargetView
from omnisynth.validate.detect import detect_view, noisy_truth
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.solver import View


@dataclass
class DetectorStats:
    detector: str
    per_view: dict[str, dict] = field(default_factory=dict)

    def summary(self) -> dict:
        found = [v for v in self.per_view.values() if v["found"]]
        means = [v["error_mean_px"] for v in found]
        maxes = [v["error_max_px"] for v in found]
        return {"found": len(found), "views": len(self.per_view),
                "error_mean_px": float(np.mean(means)) if found else None,
                "error_max_px": float(np.max(maxes)) if found else None}


def _gray(view: TargetView) -> np.ndarray:
    image = cv2.imread(str(view.image), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValidationError(f"{view.image}: missing or not an image")
    return image


def observe(dataset: Dataset, source: str, detectors: tuple[str, ...] = ("classic", "sb"),
            noise_sigma: float = 0.0, seed: int = 0,
            progress: Callable[[str], None] | None = None
            ) -> tuple[list[View], dict[str, DetectorStats]]:
    """Views for calibration from ``source`` ('classic', 'sb' or 'truth'), and the statistics
    of every image detector in ``detectors`` against the analytic corners."""
    if source == "truth" and not noise_sigma >= 0:
        raise ValidationError(f"--noise: must be >= 0 pixels, got {noise_sigma}")
    stats = {d: DetectorStats(d) for d in detectors}
    rng = np.random.default_rng(seed)
    views: list[View] = []
    for tv in dataset.views:
        cols, rows = tv.inner_corners
        gray = _gray(tv) if detectors or source != "truth" else None
        chosen = None
        for name in detectors:
            det = detect_view(gray, tv.corners_px, cols, rows, name)
            stats[name].per_view[tv.view_id] = {
                "found": det.found, "error_mean_px": det.error_mean_px,
                "error_max_px": det.error_max_px}
            if name == source:
                chosen = det
        if source == "truth":
            chosen = noisy_truth(tv.corners_px, noise_sigma, rng)
        elif chosen is None:
            chosen = detect_view(gray, tv.corners_px, cols, rows, source)
        if chosen.found:
            views.append(View(tv.view_id, tv.object_points, chosen.corners))
        if progress:
            progress(tv.view_id)
    return views, stats
