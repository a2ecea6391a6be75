"""The photometric refinement beside its start: report.json's ``photometric`` section
(:func:`comparison`) and its part of report.md (:func:`markdown_section`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from omnisynth.core.reporting import fmt, markdown_table
from omnisynth.validate.calibrators.photometric.run import NAME, start_of


def summarise(entries: dict[str, Any], options: Mapping[str, Any]) -> dict[str, Any] | None:
    """:func:`comparison` with the start ``options`` name."""
    return comparison(entries, start_of(options))


def comparison(entries: dict[str, Any], start: str) -> dict[str, Any] | None:
    """The photometric entry beside its start's: (start, photometric) for every figure."""
    end, first = entries.get(NAME), entries.get(start)
    if not end or not first or end.get("status") != "ok" or first.get("status") != "ok":
        return None

    def pair(get: Callable[[dict], float | None]) -> list[float | None]:
        return [get(first), get(end)]

    return {
        "start": start,
        "xi_error": pair(lambda e: e["errors"]["xi"]),
        "fu_error_relative": pair(lambda e: e["errors"]["fu_relative"]),
        "projection_diff_mean_px": pair(lambda e: e["projection_diff_px"]["mean"]),
        "projection_diff_max_px": pair(lambda e: e["projection_diff_px"]["max"]),
        "rotation_error_mean_deg": pair(lambda e: e["pose_error_summary"]["rotation_deg_mean"]),
        "translation_error_mean_m": pair(
            lambda e: e["pose_error_summary"]["translation_m_mean"]),
        "seconds": pair(lambda e: e["seconds"]),
        "lens": lens_summary((end.get("photometric") or {}).get("lens")),
    }


def lens_summary(lens: dict[str, Any] | None) -> dict[str, Any] | None:
    """The lens estimates beside the truth (run.lens_entry): the vignetting coefficients with
    their standard deviations and true values, the per-view blur's median estimate and median
    truth and the RMS of their differences (pixels); None without a lens entry."""
    if not lens:
        return None
    truth = lens.get("truth") or {}
    blur, true_blur = lens.get("blur_px", {}), truth.get("blur_px", {})
    diffs = [blur[k] - true_blur[k] for k in blur if true_blur.get(k) is not None]
    med = sorted(blur.values())
    med_true = sorted(true_blur[k] for k in blur if true_blur.get(k) is not None)
    return {"vignetting": lens.get("vignetting_coefficients"),
            "vignetting_std": lens.get("vignetting_std"),
            "vignetting_truth": truth.get("vignetting_coefficients") if truth else None,
            "blur_fitted": lens.get("blur_fitted"),
            "blur_median_px": med[len(med) // 2] if med else None,
            "blur_truth_median_px": med_true[len(med_true) // 2] if med_true else None,
            "blur_rms_difference_px": math.sqrt(sum(d * d for d in diffs) / len(diffs))
            if diffs else None}


def markdown_section(report: dict[str, Any]) -> list[str]:
    """The report's photometric section; empty when it did not run."""
    cmp = report.get("photometric")
    if not cmp:
        return []
    rows = []
    for label, key, digits, scale in (
            ("xi error", "xi_error", 5, 1.0), ("fu error %", "fu_error_relative", 4, 100.0),
            ("proj. diff mean px", "projection_diff_mean_px", 4, 1.0),
            ("proj. diff max px", "projection_diff_max_px", 4, 1.0),
            ("rot. err mean deg", "rotation_error_mean_deg", 4, 1.0),
            ("trans. err mean mm", "translation_error_mean_m", 4, 1000.0),
            ("time s", "seconds", 2, 1.0)):
        a, b = cmp[key]
        ratio = (abs(b) / abs(a)) if a not in (None, 0) and b is not None else math.nan
        rows.append([label, fmt(None if a is None else scale * a, digits),
                     fmt(None if b is None else scale * b, digits), fmt(ratio, 3)])
    return ["## Photometric refinement", "",
            f"`{NAME}` started from `{cmp['start']}` and matched rendered boards to the images "
            "(ratio: |photometric| / |start|; below 1 is better).", "",
            *markdown_table(["figure", cmp["start"], NAME, "ratio"], rows), "",
            *_lens_lines(cmp.get("lens"))]


def _lens_lines(lens: dict[str, Any] | None) -> list[str]:
    """The lens estimates' table (vignetting a_k, the views' blur) beside the truth."""
    if not lens:
        return []
    rows = []
    truth = lens.get("vignetting_truth")
    for k, a in enumerate(lens.get("vignetting") or []):
        std = (lens.get("vignetting_std") or [None] * (k + 1))[k]
        true = (truth[k] if k < len(truth) else 0.0) if truth is not None else None
        rows.append([f"vignetting a{k + 1}", fmt(a, 5), fmt(std, 5), fmt(true, 5)])
    rows.append(["blur sigma px (median of views)", fmt(lens.get("blur_median_px"), 4),
                 "fitted" if lens.get("blur_fitted") else "fixed",
                 fmt(lens.get("blur_truth_median_px"), 4)])
    rows.append(["blur RMS difference px", fmt(lens.get("blur_rms_difference_px"), 4), "", ""])
    return ["Lens estimates (truth: dataset.json's lens; blur truth sqrt(1/12 + psf^2 + "
            "(coc / 2)^2) px per view):", "",
            *markdown_table(["lens", "estimate", "std", "truth"], rows), ""]
