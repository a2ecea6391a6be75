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
    }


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
            *markdown_table(["figure", cmp["start"], NAME, "ratio"], rows), ""]
