"""The validation report: report.json, report.md and PNG plots.

Plots (matplotlib, Agg):

* ``residuals.png``: reprojection residuals over the image for each calibrator with poses;
* ``error_vs_angle.png``: projection difference (lift recovered, project true) and
  reprojection residual against the angle from the optical axis;
* ``r_theta.png``: the true and recovered radial curves r(theta) = u(theta) - u0 along +x;
* ``xi_profile.png``: reprojection RMS against xi with the other parameters re-fitted;
* ``per_view_rms.png``: each view's reprojection RMS per calibrator with poses (a view far
  above the others is a bad detection or a wrong pose);
* ``uncertainty.png``: predicted projection uncertainty beside the true error, for the
  calibrators that report one (:mod:`omnisynth.validate.report.uncertainty`).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core import workers
from omnisynth.core.reporting import fmt, markdown_table, pyplot, save_figure, write_json
from omnisynth.render.cameras import CameraModelBase
from omnisynth.validate.calibrators import registry
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.metrics import model_fields
from omnisynth.validate.records import CalibrationResult, View
from omnisynth.validate.report.uncertainty import markdown_section, uncertainty_figure


def residuals(result: CalibrationResult, views: list[View]) -> list[tuple[np.ndarray, ...]]:
    """(observed pixels, residual vectors, camera-frame points) per view with a pose."""
    posed = [v for v in views if v.id in result.poses and result.camera is not None]
    points = [v.object_points @ result.poses[v.id][:3, :3].T + result.poses[v.id][:3, 3]
              for v in posed]
    projected = model_fields.project_points(result.camera, points)
    return [(v.image_points, uv - v.image_points, pts)
            for v, uv, pts in zip(posed, projected, points, strict=True)]


def _detection_section(detection: dict[str, Any]) -> list[str]:
    grids = {n: d for n, d in detection.items() if "target_type" not in d}
    lines = ["## Detection against the analytic corners", ""]
    if grids:
        rows = [[name, f"{d['found']}/{d['views']}", d["error_mean_px"], d["error_max_px"]]
                for name, d in grids.items()]
        lines += [*markdown_table(["detector", "found", "mean error px", "max error px"],
                                  rows), ""]
    for name, d in detection.items():
        if name not in grids:
            lines += _fiducial_detection(name, d)
    return lines


def _fiducial_detection(name: str, d: dict[str, Any]) -> list[str]:
    """A fiducial target type's detection, matched to the truth by corner id: found rate,
    false ids, and the pixel error against the corner's angle from the optical axis."""
    rate = d["found_rate"]
    rows = [[f"{d['ids_found']}/{d['ids_valid']}", fmt(None if rate is None else 100 * rate, 1),
             d["false_ids"], f"{d['found']}/{d['views']}", fmt(d["corner_error_mean_px"], 3),
             fmt(d["corner_error_max_px"], 3)]]
    bins = [[f"{b['angle_deg'][0]:g}-{b['angle_deg'][1]:g}", b["corners"],
             fmt(b["error_mean_px"], 3), fmt(b["error_max_px"], 3)] for b in d["error_by_angle"]]
    return [f"### {name} (corners matched to the truth by id)", "",
            "Found rate: ids found / ids the truth says are visible; false ids: ids found "
            "that the truth does not hold or says are not visible.", "",
            *markdown_table(["ids found", "found rate %", "false ids", "views with ids",
                             "mean error px", "max error px"], rows), "",
            *markdown_table(["off-axis angle deg", "corners", "mean error px", "max error px"],
                            bins), ""]


def _parameters_section(entries: dict[str, Any]) -> list[str]:
    header = ["calibrator", "status", "xi", "fu", "fv", "u0", "v0", "s", "k1", "k2", "p1", "p2",
              "rms px", "time s"]
    rows, others = [], []
    for name, e in entries.items():
        if e["status"] != "ok":
            rows.append([name, f"failed: {e.get('reason')}", *[""] * 12])
            continue
        if "xi" not in e:  # another model: its own parameters below
            others.append([name, e.get("model"), _other_parameters(e), e.get("rms_px"),
                           fmt(e["seconds"], 2)])
            continue
        rows.append([name, "ok", fmt(e["xi"]), fmt(e["fu"], 2), fmt(e["fv"], 2),
                     fmt(e["u0"], 2), fmt(e["v0"], 2), fmt(e["s"], 3), *e["D"],
                     e.get("rms_px"), fmt(e["seconds"], 2)])
    lines = ["## Recovered parameters", "", *markdown_table(header, rows)]
    if others:
        lines += ["", "Calibrators of other models (no xi; their own parameters):", "",
                  *markdown_table(["calibrator", "model", "parameters", "rms px", "time s"],
                                  others)]
    return lines


def _other_parameters(entry: dict[str, Any]) -> str:
    """A non-unified model's parameters in one cell (an mrcal model: its lens model, core and
    the number of intrinsics)."""
    skip = {"model", "status", "seconds", "errors", "std", "rms_px", "projection_diff_px",
            "projection_diff_board_aligned_px", "projection_diff_seen_px", "pose_errors",
            "pose_error_summary",
            "views_used", "dropped_views", "reinitialised_views", "notes", "file",
            "uncertainty"}
    return ", ".join(f"{k} {fmt(v) if isinstance(v, float) else v}"
                     for k, v in entry.items() if k not in skip)


def _errors_section(entries: dict[str, Any]) -> list[str]:
    header = ["calibrator", "xi err", "fu err %", "fv err %", "centre slope err %",
              "u0 err px", "v0 err px", "proj. diff mean px", "proj. diff max px",
              "seen mean px", "board-aligned mean px", "rot. err mean deg",
              "trans. err mean mm", "xi trusted"]
    rows = []
    for name, e in entries.items():
        if e["status"] != "ok":
            continue
        err, pd = e["errors"], e["projection_diff_px"]
        aligned = e.get("projection_diff_board_aligned_px") or {}
        seen = e.get("projection_diff_seen_px") or {}
        ps = e.get("pose_error_summary", {})
        tm = ps.get("translation_m_mean")

        def percent(key: str, err: dict = err) -> float | None:
            return None if err.get(key) is None else 100 * err[key]

        rows.append([name, fmt(err.get("xi")), *(fmt(v, 3) for v in (
            percent("fu_relative"), percent("fv_relative"), percent("centre_slope_relative"),
            err["u0"], err["v0"], pd["mean"], pd["max"], seen.get("mean"), aligned.get("mean"),
            ps.get("rotation_deg_mean"), None if tm is None else 1000 * tm)),
            fmt(e.get("xi_trusted"))])
    return ["## Errors against the truth", "",
            "Projection difference: lift every 4th pixel of the true image circle with the "
            "recovered model, project with the true one. It says whether the calibration "
            "maps pixels to the right rays even when xi, f and k1 trade off. Board-aligned: "
            "the same after carrying the recovered rays into the true camera frame through "
            "the boards' poses (a splined model's frame is free to rotate). Seen: over the "
            "pixels inside some view's corners, where the data constrained the model. "
            "Centre slope: "
            "the image's pixels per radian at the optical axis, comparable across models.", "",
            *markdown_table(header, rows)]


def _check_section(check: dict[str, Any]) -> list[str]:
    verdict = "PASS" if check["passed"] else "FAIL"
    lines = ["## Check", "", f"{verdict}: {check['calibrator']} recovered xi = "
             f"{fmt(check['xi'])}, expected {check['expect_xi']} +- {check['tolerance']}."]
    if check.get("reason"):
        lines.append(f"Reason: {check['reason']}")
    return lines


def markdown(report: dict[str, Any]) -> str:
    """A report a person can read: truth, detection, one table per kind of figure, notes."""
    t = report["truth"]
    lines = [f"# omnisynth validation: {report['dataset']['name']}", "",
             f"Dataset `{report['dataset']['path']}`: {report['dataset']['views']} target views, "
             f"corners from **{report['observations']['source']}** "
             f"({report['observations']['views']} views used).", "", "## Ground truth", "",
             *_truth_table(t), ""]
    if report["detection"]:
        lines += _detection_section(report["detection"])
    entries = {**report["calibrations"], **{f"result: {k}": v for k, v in
                                            report.get("results", {}).items()}}
    lines += [*_parameters_section(entries), "", *_errors_section(entries)]
    if section := markdown_section(entries):
        lines += ["", *section]
    for name in report["calibrations"]:  # the sections calibrators add (photometric)
        section_of = registry.get(name).markdown if name in registry.names() else None
        if section_of is not None and (section := section_of(report)):
            lines += ["", *section]
    notes = [(n, note) for n, e in entries.items() for note in e.get("notes", [])]
    if notes:
        lines += ["", "## Notes", ""] + [f"- **{n}**: {note}" for n, note in notes]
    if "check" in report:
        lines += ["", *_check_section(report["check"])]
    lines += ["", "Plots: " + ", ".join(f"`{p}`" for p in report.get("plots", [])), ""]
    if timings := report.get("timings"):
        lines += [_times_line(timings), ""]
    return "\n".join(lines)


def _truth_table(truth: dict[str, Any]) -> list[str]:
    """The true camera's parameters: xi, fu, fv, u0, v0, s, D for the unified model (as
    before), every parameter by name for another registry model (a rig's camera)."""
    keys = ("xi", "fu", "fv", "u0", "v0", "s", "D")
    if all(k in truth for k in keys):
        return markdown_table(list(keys), [[str(truth[k]) for k in keys]])
    names = [k for k in truth if k != "model"]
    return markdown_table(["model", *names], [[str(truth[k]) for k in ("model", *names)]])


def _times_line(timings: dict[str, Any]) -> str:
    """Where the validation's time went (seconds, wall; each figure's own drawing time)."""
    parts = [f"{label} {timings[key]:.2f} s" for key, label in (
        ("detection_s", "detection"), ("calibration_s", "calibration"),
        ("figures_wall_s", "figures")) if key in timings]
    each = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in
                     timings.get("figures_s", {}).items())
    return "Times (wall): " + ", ".join(parts) + (f" (drawn side by side: {each})" if each
                                                  else "") + "."


def residuals_figure(path: Path, truth: CameraModelBase, results: dict[str, CalibrationResult],
                     corner_residuals: dict[str, list[tuple[np.ndarray, ...]]]) -> str:
    """Reprojection residuals over the image (arrows, scaled), one panel per calibrator
    (``corner_residuals``: :func:`residuals` by name)."""
    plt = pyplot()
    ncols = min(2, len(results))
    nrows = math.ceil(len(results) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.2 * ncols, 4.6 * nrows), squeeze=False)
    for ax in axes.ravel()[len(results):]:
        ax.set_visible(False)
    for ax, (name, result) in zip(axes.ravel(), results.items(), strict=False):
        data = corner_residuals[name]
        if data:
            pix = np.concatenate([d[0] for d in data])
            res = np.concatenate([d[1] for d in data])
            mag = np.linalg.norm(res, axis=1)
            scale = 30.0 / max(float(np.percentile(mag, 95)), 1e-9)
            q = ax.quiver(pix[:, 0], pix[:, 1], res[:, 0] * scale, res[:, 1] * scale, mag,
                          angles="xy", scale_units="xy", scale=1, cmap="viridis", width=0.004)
            fig.colorbar(q, ax=ax, label="residual (px)")
            ax.set_title(f"{name}\narrows x{scale:.0f}, rms {result.rms_px:.3f} px")
        ax.set_xlim(-0.5, truth.width - 0.5)
        ax.set_ylim(truth.height - 0.5, -0.5)
        ax.set_aspect("equal")
        ax.set_xlabel("u (px)")
        ax.set_ylabel("v (px)")
    return save_figure(fig, path)


def error_vs_angle_figure(path: Path, truth: CameraModelBase, diffs: dict[str, dict],
                          corner_residuals: dict[str, list[tuple[np.ndarray, ...]]]) -> str:
    """Projection difference (mean per angle bin) and corner residuals (:func:`residuals` by
    name) against the angle from the optical axis."""
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    bins = np.linspace(0, math.degrees(truth.max_theta), 23)
    centres = (bins[:-1] + bins[1:]) / 2
    for name, diff in diffs.items():
        theta, d = diff["_theta_deg"], diff["_displacement"]
        idx = np.digitize(theta, bins) - 1
        mean = [d[idx == k].mean() if np.any(idx == k) else np.nan for k in range(len(centres))]
        a1.semilogy(centres, np.maximum(mean, 1e-6), marker=".", label=name)
    a1.set_xlabel("angle from the optical axis (deg)")
    a1.set_ylabel("projection difference (px, mean per bin)")
    a1.set_title("lift with recovered model, project with the truth")
    a1.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    for name, data in corner_residuals.items():
        if not data:
            continue
        pts = np.concatenate([d[2] for d in data])
        mag = np.linalg.norm(np.concatenate([d[1] for d in data]), axis=1)
        theta = np.degrees(np.arccos(np.clip(pts[:, 2] / np.linalg.norm(pts, axis=1), -1, 1)))
        a2.scatter(theta, mag, s=4, alpha=0.5, label=name)
    a2.set_xlabel("angle from the optical axis (deg)")
    a2.set_ylabel("reprojection residual (px)")
    a2.set_title("residuals of the observed corners")
    a2.grid(True, alpha=0.3)
    if a2.get_legend_handles_labels()[0]:
        a2.legend(fontsize=8, markerscale=3)
    return save_figure(fig, path)


def radial_curve(camera: object, theta: np.ndarray) -> np.ndarray:
    """r(theta) = u(theta) - u(0) in pixels along +x, u(0) the image of the optical axis
    (u0 for the unified model; NaN where the camera cannot project)."""
    rays = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
    rays = np.concatenate([[[0.0, 0.0, 1.0]], rays])
    uv, valid = camera.project(rays)
    return np.where(valid[1:], uv[1:, 0] - uv[0, 0], np.nan)


def r_theta_figure(path: Path, truth: CameraModelBase, results: dict[str, CalibrationResult]
                   ) -> str:
    """The true and recovered radial curves, and their difference."""
    plt = pyplot()
    fig, (ax, ax_diff) = plt.subplots(1, 2, figsize=(11, 4.3))
    if model_fields.has_xi(truth):
        theta = np.linspace(0, truth.max_theta * 0.999, 400)
        label = f"truth (xi={truth.xi})"
    else:  # another model (a rig's camera): as far as the image sees
        theta = np.linspace(0, math.radians(truth.seen_field_of_view()[0] / 2), 400)
        label = f"truth ({truth.MODEL})"
    true_r = radial_curve(truth, theta)
    ax.plot(np.degrees(theta), true_r, "k", lw=2.5, label=label)
    for name, result in results.items():
        r = radial_curve(result.camera, theta)
        shown = (f"xi={result.camera.xi:.3f}" if model_fields.has_xi(result.camera)
                 else model_fields.camera_fields(result.camera)["model"])
        ax.plot(np.degrees(theta), r, "--", label=f"{name} ({shown})")
        ax_diff.plot(np.degrees(theta), r - true_r, label=name)
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("r(theta) = u - u0 along +x (px)")
    ax.set_title("radial mapping")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax_diff.axhline(0.0, color="k", lw=1)
    ax_diff.set_xlabel("theta (deg)")
    ax_diff.set_ylabel("recovered - true r(theta) (px)")
    ax_diff.set_title("radial difference")
    ax_diff.grid(True, alpha=0.3)
    if results:
        ax_diff.legend(fontsize=8)
    return save_figure(fig, path)


def xi_profile_figure(path: Path, truth: CameraModelBase | None,
                      results: dict[str, CalibrationResult]) -> str:
    """Reprojection RMS against a fixed xi, the other parameters re-fitted (the true xi
    marked where there is a truth)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for name, result in results.items():
        for kind, p in result.profiles.items():
            ax.semilogy(p.xi, p.rms_px, marker="o", ms=3, label=f"{name}: {kind}")
    if truth is not None and model_fields.has_xi(truth):
        ax.axvline(truth.xi, color="k", lw=1, ls=":", label="true xi")
    ax.set_xlabel("xi (fixed)")
    ax.set_ylabel("reprojection RMS (px), other parameters re-fitted")
    ax.set_title("how well is xi determined?")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def per_view_rms(corner_residuals: list[tuple[np.ndarray, ...]]) -> np.ndarray:
    """RMS of each view's residual lengths (px), from :func:`residuals`."""
    return np.array([float(np.sqrt(np.nanmean(np.sum(r**2, axis=1)))) if len(r) else np.nan
                     for _, r, _ in corner_residuals])


def per_view_rms_figure(path: Path, results: dict[str, CalibrationResult],
                        corner_residuals: dict[str, list[tuple[np.ndarray, ...]]],
                        views: list[View]) -> str:
    """Per-view reprojection RMS (px), one marker series per calibrator, views in order."""
    plt = pyplot()
    ids = [v.id for v in views]
    fig, ax = plt.subplots(figsize=(max(7.0, 0.28 * len(ids) + 3), 4.2))
    for name, result in results.items():
        posed = [v.id for v in views if v.id in result.poses]
        rms = per_view_rms(corner_residuals[name])
        ax.plot([ids.index(i) for i in posed], rms, "o", ms=4, ls="none", label=name)
    ax.set_xticks(range(len(ids)), ids, rotation=90, fontsize=7)
    ax.set_xlabel("view")
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_yscale("log")
    ax.set_title("reprojection RMS per view")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


FIGURE_PRELOAD = ("numpy", "matplotlib.pyplot", "omnisynth.validate.report.validation")
"""Modules the figure workers' server imports once (:mod:`omnisynth.core.workers`). A
warm-up figure drawn there (fonts, mathtext) held up every worker's start, the calibrators'
included, and cost more than it saved on 2 cores (measured: validate 5.1 s against 4.8 s,
--calibrator omnisynth alone 2.9 s against 2.7 s; the machine's noise is about 0.5 s)."""


def _timed(draw: Any, *args: Any) -> tuple[str | None, float]:
    """``draw(*args)`` (a figure function: the file name written, or None) and its seconds."""
    start = time.perf_counter()
    name = draw(*args)
    return name, time.perf_counter() - start


FIGURE_COST_RANK = (uncertainty_figure, error_vs_angle_figure, residuals_figure,
                    per_view_rms_figure, r_theta_figure, xi_profile_figure)
"""The figures, costliest first (measured on the default calibration dataset: 0.7, 0.6, 0.3
to 0.6 with the calibrators' panels, 0.5, 0.35, 0.15 s)."""


def figure_jobs(out: Path, dataset: Dataset, results: dict[str, CalibrationResult],
                diffs: dict[str, dict], views: list[View]) -> list[tuple[Any, tuple]]:
    """The figures of the module docstring as (function, arguments) pairs, in the report's
    order, their inputs computed once (the corner residuals of each calibrator)."""
    truth = dataset.camera
    ok = {n: r for n, r in results.items() if r.status == "ok" and r.camera is not None}
    with_poses = {n: r for n, r in ok.items() if r.poses}
    corner_residuals = {n: residuals(r, views) for n, r in ok.items()}  # once per calibrator
    jobs: list[tuple[Any, tuple]] = []
    if with_poses:
        jobs.append((residuals_figure, (out / "residuals.png", truth, with_poses,
                                        {n: corner_residuals[n] for n in with_poses})))
    jobs.append((error_vs_angle_figure, (out / "error_vs_angle.png", truth, diffs,
                                         corner_residuals)))
    jobs.append((r_theta_figure, (out / "r_theta.png", truth, ok)))
    if with_poses:
        jobs.append((per_view_rms_figure, (out / "per_view_rms.png", with_poses,
                                           {n: corner_residuals[n] for n in with_poses},
                                           views)))
    if any(r.profiles for r in ok.values()):
        jobs.append((xi_profile_figure, (out / "xi_profile.png", truth, ok)))
    fields = {n: d["_uncertainty"] for n, d in diffs.items() if "_uncertainty" in d}
    if fields:
        jobs.append((uncertainty_figure, (out / "uncertainty.png", dataset, ok, fields,
                                          views)))
    return jobs


def plots(out: Path, dataset: Dataset, results: dict[str, CalibrationResult],
          diffs: dict[str, dict], views: list[View]) -> tuple[list[str], dict[str, float]]:
    """Write the PNG plots of the module docstring, side by side in the shared worker
    processes (:mod:`omnisynth.core.workers`: matplotlib holds the GIL, so threads would
    draw one at a time); returns their file names, in the report's order, and each one's
    drawing time in seconds (computing its data included)."""
    jobs = [(_timed, (draw, *args)) for draw, args in figure_jobs(out, dataset, results,
                                                                  diffs, views)]
    # the costliest first (longest processing time first: the last worker to finish then
    # waits least), the results back in the report's order
    order = sorted(range(len(jobs)), key=lambda k: FIGURE_COST_RANK.index(jobs[k][1][0]))
    by_job = dict(zip(order, workers.run_all([jobs[k] for k in order],
                                             preload=FIGURE_PRELOAD), strict=True))
    drawn = [by_job[k] for k in range(len(jobs))]
    return ([name for name, _ in drawn if name is not None],
            {name: round(seconds, 3) for name, seconds in drawn if name is not None})


def write_report(out: Path, report: dict[str, Any]) -> None:
    """report.json and report.md into ``out`` (which must exist)."""
    write_json(out / "report.json", report)
    (out / "report.md").write_text(markdown(report))
