"""The leaderboard: per scenario and calibrator, aggregated over the suite's seeds.

For each (scenario, calibrator), over its seeds (one dataset each):

* success rate = (calibrations with status ok) / seeds; the failures' distinct reasons;
* projection difference (pixels; lift every 4th pixel of the true image with the recovered
  model, project with the true one): mean over seeds of each calibration's mean, and the
  largest of their maxima; the uncovered share (pixels the recovered model cannot lift); the
  seen mean (over the pixels inside some view's corners, where the data constrained the
  model); the board-aligned mean (after the pose-implied rotation of the camera frame; a
  splined model's frame is free to turn) over the whole image and over the seen pixels;
* xi error |xi - xi_true| (mean over seeds), only for calibrators whose model has xi;
* time (seconds, mean; the calibration's own run, not detection);
* uncertainty honesty, for calibrators that report an uncertainty: the mean over seeds of the
  share of seen pixels whose true error is within 1 and 2 predicted sigmas (Gaussian: 39.3 %
  and 86.5 %), and the mean predicted sigma over the seen pixels.

Means are over the successful seeds; a figure of no successful seed is None ("-").

The realism table (:func:`realism`, when the suite has realism axes): per axis and strength
("none": the scenario the axes vary), each detector's found rate and corner error against the
truth and each calibrator's row as above, so one sees which degrades first.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from omnisynth.core.reporting import fmt, markdown_table
from omnisynth.validate.metrics.uncertainty import GAUSSIAN_WITHIN_1_SIGMA, GAUSSIAN_WITHIN_2_SIGMA


def _mean(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else None


def _max(values: list[float | None]) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.max(finite)) if finite else None


def aggregate(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """One leaderboard row's figures from a calibrator's entries over the seeds."""
    ok = [e for e in entries if e.get("status") == "ok"]
    reasons = sorted({str(e.get("reason")) for e in entries if e.get("status") != "ok"})
    diff = [e.get("projection_diff_px") or {} for e in ok]
    aligned = [e.get("projection_diff_board_aligned_px") or {} for e in ok]
    seen = [e.get("projection_diff_seen_px") or {} for e in ok]
    xi = [abs(e["errors"]["xi"]) for e in ok if "xi" in e.get("errors", {})]
    unc = [e["uncertainty"] for e in ok if e.get("uncertainty")]
    return {
        "seeds": len(entries), "succeeded": len(ok),
        "success_rate": len(ok) / len(entries) if entries else None,
        "projection_diff_mean_px": _mean([d.get("mean") for d in diff]),
        "projection_diff_max_px": _max([d.get("max") for d in diff]),
        "uncovered_fraction": _mean([d.get("uncovered_fraction") for d in diff]),
        "board_aligned_mean_px": _mean([a.get("mean") for a in aligned]),
        "board_aligned_seen_mean_px": _mean([a.get("seen_mean") for a in aligned]),
        "seen_mean_px": _mean([v.get("mean") for v in seen]),
        "xi_error_abs": _mean(xi) if xi else None,
        "seconds": _mean([e.get("seconds") for e in ok]),
        "within_1_sigma": _mean([u["honesty"]["seen"]["within_1_sigma"] for u in unc]),
        "within_2_sigma": _mean([u["honesty"]["seen"]["within_2_sigma"] for u in unc]),
        "sigma_seen_mean_px": _mean([u["sigma_mean_px"]["seen"] for u in unc]),
        "failures": reasons,
    }


def leaderboard(suite_name: str, scenarios: list[dict[str, Any]], calibrators: list[str],
                results: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """leaderboard.json's content. ``scenarios``: name, the conditions and the dataset names
    (one per seed); ``results[dataset][calibrator]``: report entries."""
    rows = []
    for scenario in scenarios:
        for calibrator in calibrators:
            entries = [results.get(d, {}).get(calibrator, {"status": "failed",
                                                           "reason": "not run"})
                       for d in scenario["datasets"]]
            rows.append({"scenario": scenario["name"], "calibrator": calibrator,
                         **aggregate(entries)})
    return {"suite": suite_name, "scenarios": scenarios, "calibrators": calibrators,
            "gaussian_within_1_sigma": GAUSSIAN_WITHIN_1_SIGMA,
            "gaussian_within_2_sigma": GAUSSIAN_WITHIN_2_SIGMA, "rows": rows}


def _percent(value: float | None) -> str:
    return fmt(None if value is None else 100 * value, 1)


def markdown(board: dict[str, Any], wall_seconds: float | None = None,
             plots: list[str] | None = None) -> str:
    """leaderboard.md: the conditions of each scenario, one table of every row, the failures."""
    lines = [f"# omnisynth benchmark: {board['suite']}", ""]
    if wall_seconds is not None:
        lines += [f"Wall time of this run: {wall_seconds:.0f} s.", ""]
    lines += ["## Scenarios", "",
              *markdown_table(["scenario", "lens", "target", "views", "off-axis to deg",
                               "noise", "seeds"],
                              [[s["name"], s["lens"], s["target"], s["views"],
                                fmt(s["off_axis_deg"], 0), "on" if s["noise"] else "off",
                                len(s["datasets"])] for s in board["scenarios"]]), "",
              "## Leaderboard", "",
              "Per scenario and calibrator over the seeds: success rate; projection "
              "difference (lift with the recovered model, project with the true one; mean of "
              "the means and max of the maxima, px); the share of the true image the "
              "recovered model cannot lift; its mean over the pixels inside some view's "
              "corners (seen: where the data constrained the model); the same difference "
              "after the rotation of the camera frame the boards' poses imply "
              "(board-aligned: a splined model's frame is free to turn), over the whole image "
              "and the seen pixels; |xi error| where the model has "
              "xi; calibration time; and for calibrators that predict their uncertainty, the "
              "share of seen pixels whose true error is within 1 and 2 predicted sigmas "
              f"(Gaussian {100 * board['gaussian_within_1_sigma']:.1f} % and "
              f"{100 * board['gaussian_within_2_sigma']:.1f} %).", ""]
    header = ["scenario", "calibrator", "success", "proj. diff mean px", "proj. diff max px",
              "uncovered %", "seen mean px", "board-aligned mean px",
              "board-aligned seen px", "|xi err|", "time s", "within 1 sigma %",
              "within 2 sigma %"]
    rows = [[r["scenario"], r["calibrator"], f"{r['succeeded']}/{r['seeds']}",
             fmt(r["projection_diff_mean_px"], 3), fmt(r["projection_diff_max_px"], 3),
             _percent(r["uncovered_fraction"]), fmt(r["seen_mean_px"], 3),
             fmt(r["board_aligned_mean_px"], 3), fmt(r["board_aligned_seen_mean_px"], 3),
             fmt(r["xi_error_abs"], 4), fmt(r["seconds"], 2), _percent(r["within_1_sigma"]),
             _percent(r["within_2_sigma"])] for r in board["rows"]]
    lines += [*markdown_table(header, rows), ""]
    failures = [(r["scenario"], r["calibrator"], reason)
                for r in board["rows"] for reason in r["failures"]]
    if failures:
        lines += ["## Failures", "",
                  *[f"- **{c}** on {s}: {reason}" for s, c, reason in failures], ""]
    lines += realism_markdown(board)
    if plots:
        lines += ["Plots: " + ", ".join(f"`{p}`" for p in plots), ""]
    return "\n".join(lines)


def _detector_row(summaries: list[dict[str, Any] | None]) -> dict[str, Any]:
    """One detector over the seeds of a strength: found rate = found views / views (and, for
    a fiducial target, ids found / ids valid), the corner error (|detected - true|, px) mean
    of the seeds' means over their found views and the largest of their maxima, and the
    radial bias (px, negative: towards the image centre) weighted by each seed's corners."""
    given = [s for s in summaries if s]
    views = sum(int(s.get("views") or 0) for s in given)
    found = sum(int(s.get("found") or 0) for s in given)
    row = {"seeds": len(summaries), "measured": len(given), "views": views, "found": found,
           "found_rate": found / views if views else None,
           "error_mean_px": _mean([s.get("error_mean_px") for s in given]),
           "error_max_px": _max([s.get("error_max_px") for s in given])}
    radial = [(s["radial_bias_px"], int(s.get("corners") or 0)) for s in given
              if s.get("radial_bias_px") is not None and s.get("corners")]
    row["radial_bias_px"] = (sum(b * n for b, n in radial) / sum(n for _, n in radial)
                             if radial else None)
    valid = sum(int(s.get("ids_valid") or 0) for s in given)
    if valid:
        row["corners_found_rate"] = sum(int(s.get("ids_found") or 0) for s in given) / valid
    return row


def realism(axes: list[dict[str, Any]], calibrators: list[str],
            results: dict[str, dict[str, dict[str, Any]]],
            detectors: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """leaderboard.json's ``realism``: per axis (``axes``: name and strengths, each with its
    name and dataset names, "none" first), per strength, each detector's row
    (:func:`_detector_row`, from ``detectors[dataset]``: a detectors.json entry) and each
    calibrator's (:func:`aggregate`, from ``results[dataset][calibrator]``)."""
    out = []
    for axis in axes:
        det_rows, cal_rows = [], []
        names: list[str] = []
        for strength in axis["strengths"]:
            entries = [detectors.get(d) or {"status": "failed", "reason": "not run"}
                       for d in strength["datasets"]]
            for entry in entries:
                names += [n for n in (entry.get("detectors") or {}) if n not in names]
            failures = sorted({str(e.get("reason")) for e in entries if e.get("status") != "ok"})
            for detector in names:
                det_rows.append({"strength": strength["name"], "detector": detector,
                                 **_detector_row([(e.get("detectors") or {}).get(detector)
                                                  for e in entries]),
                                 "failures": failures})
            for calibrator in calibrators:
                cal = [results.get(d, {}).get(calibrator, {"status": "failed",
                                                           "reason": "not run"})
                       for d in strength["datasets"]]
                cal_rows.append({"strength": strength["name"], "calibrator": calibrator,
                                 **aggregate(cal)})
        out.append({"name": axis["name"], "strengths": axis["strengths"],
                    "detectors": det_rows, "calibrators": cal_rows})
    return out


def realism_markdown(board: dict[str, Any]) -> list[str]:
    """leaderboard.md's realism section: per axis, the detectors' table and the
    calibrators' (none when the suite has no axes)."""
    axes = board.get("realism") or []
    if not axes:
        return []
    lines = ["## Realism", "",
             f"Each axis changes one effect of scenario `{board['realism_scenario']}` (its "
             "datasets are every axis's strength `none`), over the same seeds. Detectors: the "
             "share of views whose board was found, and the corner error |detected - true| "
             "(px) over the found views: the mean of the seeds' means and the largest "
             "corner, and the radial bias: the mean over the found corners of the offset "
             "along the direction from the image of the optical axis (negative: towards the "
             "centre; a systematic shift that calibrations do not average away). "
             "Calibrators: as in the leaderboard (suite detector "
             f"`{board.get('detector', '?')}`).", ""]
    for axis in axes:
        lines += [f"### {axis['name']}", ""]
        lines += [f"- `{s['name']}`: {s['what']}" for s in axis["strengths"]] + [""]
        lines += markdown_table(
            ["strength", "detector", "found", "corner err mean px", "corner err max px",
             "radial bias px"],
            [[r["strength"], r["detector"], f"{r['found']}/{r['views']} "
              f"({_percent(r['found_rate'])} %)", fmt(r["error_mean_px"], 3),
              fmt(r["error_max_px"], 3), fmt(r.get("radial_bias_px"), 3)]
             for r in axis["detectors"]])
        lines += ["", *markdown_table(
            ["strength", "calibrator", "success", "proj. diff mean px", "proj. diff max px",
             "board-aligned seen px", "|xi err|"],
            [[r["strength"], r["calibrator"], f"{r['succeeded']}/{r['seeds']}",
              fmt(r["projection_diff_mean_px"], 3), fmt(r["projection_diff_max_px"], 3),
              fmt(r["board_aligned_seen_mean_px"], 3), fmt(r["xi_error_abs"], 4)]
             for r in axis["calibrators"]]), ""]
        failures = sorted({(r["strength"], f) for r in axis["detectors"]
                           for f in r["failures"]})
        lines += [f"- detection at {s}: {f}" for s, f in failures]
        if failures:
            lines.append("")
    return lines
