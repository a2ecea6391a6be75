"""The report of ``omnisynth calibrate``: report.json, report.md and PNG plots.

Plots (matplotlib, Agg):

* ``coverage.png``: the image circle, every view's corners and the covered region (pixels
  inside the convex hull of some view's corners);
* ``residuals.png``: reprojection residuals over the image, per calibrator;
* ``per_view_rms.png``: each view's reprojection RMS per calibrator;
* ``residual_by_angle.png``: RMS per 15-degree bin of off-axis angle (the twin's beside the
  real one's when a twin exists);
* ``xi_profile.png``: reprojection RMS against a fixed xi (calibrators that profile it);
* ``uncertainty.png``: the predicted projection uncertainty (worst-direction sigma, px), the
  covered region outlined; with a twin, the twin's true error beside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.reporting import fmt, markdown_table, pyplot, save_figure, write_json
from omnisynth.validate.photos import agreement
from omnisynth.validate.photos.records import Session
from omnisynth.validate.report.validation import (
    per_view_rms_figure,
    residuals,
    residuals_figure,
    xi_profile_figure,
)


def _image_axes(ax: Any, width: int, height: int) -> None:
    ax.set_xlim(-0.5, width - 0.5)
    ax.set_ylim(height - 0.5, -0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")


def _circle(ax: Any, session: Session) -> None:
    c = session.circle
    if c.centre is not None:
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(c.centre[0] + c.radius * np.cos(t), c.centre[1] + c.radius * np.sin(t), "k--",
                lw=1, label="image circle")


def coverage_figure(path: Path, session: Session) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * session.height / session.width + 0.6))
    pixels = agreement.grid_pixels(session)
    seen = agreement.covered(session, pixels)
    ax.scatter(pixels[seen, 0], pixels[seen, 1], s=2, c="#9ecae1", label="covered")
    for v in session.views:
        ax.plot(v.image_points[:, 0], v.image_points[:, 1], ".", ms=2)
    _circle(ax, session)
    _image_axes(ax, session.width, session.height)
    ax.set_title(f"{len(session.views)} views; covered {100 * seen.mean():.0f} % of the circle")
    ax.legend(fontsize=7, loc="lower right")
    return save_figure(fig, path)


def residual_by_angle_figure(path: Path, report: dict[str, Any]) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    series = {n: s for n, s in report["residuals"].items() if s}
    twin = report.get("twin", {}).get("residuals", {})
    for name, s in series.items():
        mid = [sum(b["angle_deg"]) / 2 for b in s["by_angle"]]
        line, = ax.plot(mid, [b["rms_px"] for b in s["by_angle"]], "o-", ms=3, label=name)
        if name in twin and twin[name]:
            t = twin[name]
            ax.plot([sum(b["angle_deg"]) / 2 for b in t["by_angle"]],
                    [b["rms_px"] for b in t["by_angle"]], "s:", ms=3, color=line.get_color(),
                    label=f"{name} (twin)")
    ax.set_xlabel("off-axis angle of the corner (deg)")
    ax.set_ylabel("reprojection RMS (px)")
    ax.set_title("residuals against the off-axis angle" + (" (real: solid, twin: dotted)"
                                                           if twin else ""))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def uncertainty_figure(path: Path, session: Session, twin_errors: dict[str, Any] | None
                       ) -> str | None:
    """Predicted sigma per calibrator with an uncertainty (and the twin's true error of the
    same calibrator beside it), the covered region outlined."""
    ok = {n: r for n, r in agreement.ok_results(session).items() if r.uncertainty is not None}
    if not ok:
        return None
    plt = pyplot()
    cols = 2 if twin_errors else 1
    fig, axes = plt.subplots(len(ok), cols, figsize=(5.6 * cols, 5.0 * len(ok)), squeeze=False)
    outline = _covered_outline(session)
    for row, (name, result) in enumerate(ok.items()):
        um = result.uncertainty
        inside = session.circle.contains(um.pixels)
        sigma = np.where(inside, um.sigma_px(), np.nan)
        panels = [(sigma, f"{name}: predicted sigma (px)")]
        if twin_errors and name in twin_errors:
            px, err = twin_errors[name]
            panels.append((None, f"{name}: the twin's true error (px)"))
        inside_err = None
        if len(panels) > 1:
            inside_err = np.where(session.circle.contains(px), err, np.nan)
        # one colour scale per row, so that prediction and true error compare by eye: the 98th
        # percentile over the covered pixels (the uncovered rim extrapolates and would
        # darken the rest)
        seen_sigma = sigma[agreement.covered(session, um.pixels) & np.isfinite(sigma)]
        seen_err = np.array([]) if inside_err is None else inside_err[
            agreement.covered(session, px) & np.isfinite(inside_err)]
        both = np.concatenate([seen_sigma, seen_err])
        vmax = float(np.percentile(both, 98)) if both.size else 1.0
        size_u = _marker_size(fig, axes[row, 0], um.grid_step_px, session)
        size_t = _marker_size(fig, axes[row, 0], agreement.GRID_STEP_PX, session)
        for col, (values, title) in enumerate(panels):
            ax = axes[row, col]
            if values is None:
                sc = ax.scatter(px[:, 0], px[:, 1], c=inside_err, s=size_t, cmap="magma",
                                marker="s", vmin=0, vmax=vmax, linewidths=0)
            else:
                sc = ax.scatter(um.pixels[:, 0], um.pixels[:, 1], c=values, s=size_u,
                                cmap="magma", marker="s", vmin=0, vmax=vmax, linewidths=0)
            fig.colorbar(sc, ax=ax)
            if outline is not None:
                ax.contour(*outline, levels=[0.5], colors="c", linewidths=1)
            _circle(ax, session)
            _image_axes(ax, session.width, session.height)
            ax.set_title(title, fontsize=9)
    return save_figure(fig, path)


def _marker_size(fig: Any, ax: Any, step_px: float, session: Session) -> float:
    """A square marker's area (points^2) that tiles a grid of ``step_px`` image pixels in
    ``ax`` (its width in inches over the image's width)."""
    width_in = fig.get_size_inches()[0] * ax.get_position().width
    side_pt = 72.0 * width_in * step_px / session.width
    return float(side_pt ** 2)


def _covered_outline(session: Session) -> tuple[np.ndarray, ...] | None:
    """(x, y, covered 0/1) on a coarse grid, for a contour of the covered region."""
    step = agreement.GRID_STEP_PX
    ys, xs = np.mgrid[0:session.height:step, 0:session.width:step]
    pixels = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(float)
    seen = agreement.covered(session, pixels).reshape(xs.shape).astype(float)
    return (xs, ys, seen) if seen.any() else None


def plots(out: Path, session: Session, report: dict[str, Any],
          twin_errors: dict[str, Any] | None = None) -> list[str]:
    """Write the module's plots into ``out``; returns their names."""
    ok = agreement.ok_results(session)
    posed = {n: r for n, r in ok.items() if r.poses}
    corner = {n: residuals(r, session.views) for n, r in posed.items()}
    written = [coverage_figure(out / "coverage.png", session)]
    if posed:
        any_camera = next(iter(posed.values())).camera
        written.append(residuals_figure(out / "residuals.png", any_camera, posed, corner))
        written.append(per_view_rms_figure(out / "per_view_rms.png", posed, corner,
                                           session.views))
        written.append(residual_by_angle_figure(out / "residual_by_angle.png", report))
    if any(r.profiles for r in ok.values()):
        written.append(xi_profile_figure(out / "xi_profile.png", None, ok))
    if (fig := uncertainty_figure(out / "uncertainty.png", session, twin_errors)) is not None:
        written.append(fig)
    return written


# -- report.md ------------------------------------------------------------------------------


def _detection_lines(report: dict[str, Any]) -> list[str]:
    det = report["detection"]
    names = [n for n in det if n != "between"]
    lines = ["## Detection", "",
             *markdown_table(["detector", "images with a view", "corners in views"],
                             [[n, f"{det[n]['images_with_view']}/{det[n]['images']}",
                               det[n]["corners_in_views"]] for n in names]), ""]
    if "between" in det:
        b = det["between"]
        lines += [f"Where both found the board ({b['images']} images), their corners differ by "
                  f"{b['median_px']:.3f} px (median), {b['p95_px']:.3f} px (95 %), "
                  f"{b['max_px']:.3f} px (max).", ""]
    rows = []
    per = {n: det[n]["per_image"] for n in names}
    for k, first in enumerate(per[names[0]]):
        rows.append([first["image"], *[("view, " + str(per[n][k]["corners"]) + " corners")
                                       if per[n][k]["view"] else per[n][k]["reason"]
                                       for n in names]])
    lines += ["Per image (the calibrated views come from " + report["detector"] + "):", "",
              *markdown_table(["image", *names], rows), ""]
    for s in report["images"]["skipped"]:
        lines.append(f"- skipped: {s['reason']}")
    return lines


def _calibration_lines(report: dict[str, Any]) -> list[str]:
    rows = []
    for name, e in report["calibrations"].items():
        if e["status"] != "ok":
            rows.append([name, "failed: " + str(e.get("reason")), *[""] * 8])
            continue
        core = _core(e)
        rows.append([name, e.get("model", "unified"), e.get("views_used"), e.get("rms_px"),
                     fmt(e.get("xi")), *[fmt(core.get(k), 2) for k in ("fu", "fv", "u0",
                                                                         "v0")],
                     fmt(e["seconds"], 2)])
    lines = ["## Calibrations", "",
             *markdown_table(["calibrator", "model", "views", "rms px", "xi", "fu / fx",
                              "fv / fy", "u0 / cx", "v0 / cy", "time s"], rows), ""]
    files = []
    for name, e in report["calibrations"].items():
        for f in e.get("files", []):
            how = (f" (converted to {f['converted']['model']}, {f['converted']['method']}, "
                   f"mean {f['converted']['mean_px']:.3g} px)" if "converted" in f else "")
            files.append(f"- {name}: {f['file'] or 'not written: ' + f['reason']}{how}")
    return [*lines, "Files:", "", *files, ""]


def _core(entry: dict[str, Any]) -> dict[str, Any]:
    """fu, fv, u0, v0 of any model's entry (fx, fy, cx, cy where it names them so)."""
    out = {k: entry.get(k) for k in ("fu", "fv", "u0", "v0")}
    for ours, theirs in (("fu", "fx"), ("fv", "fy"), ("u0", "cx"), ("v0", "cy")):
        if out[ours] is None:
            out[ours] = entry.get(theirs) or (entry.get("core") or {}).get(theirs)
    return out


def _residual_lines(report: dict[str, Any]) -> list[str]:
    rows, outliers = [], []
    for name, s in report["residuals"].items():
        if not s:
            continue
        worst = max(s["per_view_rms_px"].items(), key=lambda kv: kv[1])
        rows.append([name, s["rms_px"], s["robust_sigma_px"], len(s["outliers"]),
                     f"{worst[0]} ({worst[1]:.3f})"])
        outliers += [f"- {name}: {o['image']} corner {o['corner']}, {o['residual_px']:.3f} px"
                     for o in s["outliers"][:20]]
    lines = ["## Residuals", "",
             f"An outlier corner's residual exceeds {agreement.OUTLIER_SIGMAS:g} robust sigmas "
             "(median |r| / 1.1774). Residuals are every corner's, against a flat board; "
             "mrcal's own RMS (the calibrations table) is over its inliers, with the board "
             "warp it solves for, so it is lower.", "",
             *markdown_table(["calibrator", "rms px", "robust sigma px", "outlier corners",
                              "worst view (rms px)"], rows), ""]
    return lines + (["Outlier corners (first 20 per calibrator):", "", *outliers, ""]
                    if outliers else [])


def _agreement_lines(report: dict[str, Any]) -> list[str]:
    cov = report["coverage"]
    lines = ["## Agreement between the calibrators where the corners were", "",
             f"Covered: {100 * cov['covered_fraction']:.1f} % of the image circle's "
             f"{cov['pixels_in_circle']} grid pixels (every {cov['grid_step_px']} px). "
             "Difference: A's ray carried through the boards' poses into B's frame and "
             "projected with B, over the covered pixels.", "",
             *markdown_table(["A", "B", "mean px", "95 % px", "max px"],
                             [[a["a"], a["b"], a["mean_px"], a["p95_px"], a["max_px"]]
                              for a in report["agreement"]]), ""]
    if "reference" in report:
        ref = report["reference"]
        lines += [f"### Against the reference calibration {Path(ref['file']).name}", "",
                  "Plain projection difference (lift with the calibrator, project with the "
                  "reference) over the covered pixels; a reference has no poses, so the "
                  "frames are not aligned: a model whose frame is free to turn (mrcal's "
                  "splined one) shows that turn here, not only its error.", "",
                  *markdown_table(["calibrator", "mean px", "95 % px", "max px"],
                                  [[n, d["mean_px"], d["p95_px"], d["max_px"]]
                                   for n, d in ref["differences"].items()]), ""]
    if report["uncertainty"]:
        lines += ["## Predicted uncertainty", "",
                  *markdown_table(["calibrator", "method", "sigma mean covered px",
                                   "sigma mean uncovered px", "sigma max covered px"],
                                  [[n, u["method"], u["sigma_mean_px"]["covered"],
                                    u["sigma_mean_px"]["uncovered"], u["sigma_max_covered_px"]]
                                   for n, u in report["uncertainty"].items()]), ""]
    return lines


def _twin_lines(report: dict[str, Any]) -> list[str]:
    twin = report.get("twin")
    if not twin:
        return []
    lines = ["## The twin", "",
             f"Rendered from {twin['calibrator']}'s camera and poses ({twin['views']} views) "
             f"in {twin['dataset']}; the same detector ({twin['detector']}) and calibrators "
             "ran on it. Its truth is the real calibration, so its errors are this setup's "
             "true errors.", "",
             "RMS over every corner against a flat board, the calibrator's own in brackets "
             "(mrcal's: over its inliers, with the board warp it solves for).", "",
             *markdown_table(["calibrator", "real rms px", "twin rms px", "twin / real",
                              "twin true error mean px (covered)", "real predicted sigma px "
                              "(covered)", "twin predicted sigma px (covered)"],
                             [[n, f"{fmt(t['real_rms_px'])} ({fmt(t.get('real_own_rms_px'))})",
                               f"{fmt(t['twin_rms_px'])} ({fmt(t.get('twin_own_rms_px'))})",
                               t["ratio"],
                               t["true_error_covered_mean_px"], t["predicted_sigma_covered_px"],
                               t.get("twin_predicted_sigma_covered_px")]
                              for n, t in twin["comparison"].items()]), "",
             "The twin's truth is a unified camera: a calibrator of another model is judged "
             "against it, so its true error includes the difference between the models. The "
             "real calibration's predicted sigma is scaled by the real residuals; the twin's "
             "by the twin's, which lack what the twin does not render (a bent board, print "
             "errors, the lens's departure from the model).", ""]
    return lines + [f"- {line}" for line in twin.get("notes", [])] + [""]


def _target_text(target: dict[str, Any]) -> str:
    """The board in words: its type and fields."""
    metres = {"square_size", "border", "tag_size", "marker_size"}

    def shown(k: str, v: Any) -> str:
        text = "x".join(map(str, v)) if isinstance(v, list) else fmt(v)
        return f"{text} m" if k in metres else text

    fields = ", ".join(f"{k.replace('_', ' ')} {shown(k, v)}" for k, v in target.items()
                       if k not in ("id", "type"))
    return f"{target.get('type')} `{target.get('id')}` ({fields})"


def markdown(report: dict[str, Any]) -> str:
    images = report["images"]
    circle = report["image_circle"]
    head = [f"# Calibration of {images['read']} photographs ({images['width']}x"
            f"{images['height']})", "",
            f"Target: {_target_text(report['target'])}.", "",
            f"Image circle: {circle['method']}"
            + (f", centre ({circle['centre_px'][0]:.1f}, {circle['centre_px'][1]:.1f}) px, "
               f"radius {circle['radius_px']:.1f} px" if circle["centre_px"] else "") + ".", ""]
    body = (_detection_lines(report) + _calibration_lines(report) + _residual_lines(report)
            + _agreement_lines(report) + _twin_lines(report))
    figs = [f"![{p}]({p})" for p in report.get("plots", [])]
    return "\n".join(head + body + ["## Plots", "", *figs, ""])


def write_report(out: Path, session: Session, report: dict[str, Any],
                 twin_errors: dict[str, Any] | None = None) -> None:
    """The plots, report.json and report.md into ``out``."""
    report["plots"] = plots(out, session, report, twin_errors)
    write_json(out / "report.json", report)
    (out / "report.md").write_text(markdown(report))
