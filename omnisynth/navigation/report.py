"""What a navigation run leaves: navigation.json (summary and trajectory), navigation.md,
and one figure per function: the trajectory from above, the errors over time, the views."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.geometry import transform_points
from omnisynth.core.reporting import pyplot, save_figure, write_json
from omnisynth.navigation.loop import NavigationResult
from omnisynth.navigation.robot import path_length, path_pose
from omnisynth.navigation.spec import NavigationSpec


def summary(spec: NavigationSpec, result: NavigationResult, calibration_source: str
            ) -> dict[str, Any]:
    """navigation.json's content: settings, outcome, errors at the keys, the trajectory."""
    steps = result.steps
    dy = np.array([s.est_y - s.true_y for s in steps])
    dth = np.degrees([s.est_theta - s.true_theta for s in steps])
    after_first = result.key_errors
    return {
        "status": result.status, "message": result.message, "calibration": calibration_source,
        "keys": spec.keys, "key_spacing_m": spec.key_spacing, "speed_m_s": spec.speed,
        "dt_s": spec.dt, "kp": spec.kp, "kd": spec.kd, "steps": len(steps),
        "duration_s": steps[-1].t if steps else 0.0,
        "rms_y_error_m": float(np.sqrt(np.mean(dy**2))) if steps else None,
        "rms_theta_error_deg": float(np.sqrt(np.mean(dth**2))) if steps else None,
        "key_errors": after_first,
        "max_abs_y_at_keys_m": max((abs(k["y_m"]) for k in after_first), default=None),
        "max_abs_theta_at_keys_deg": max((abs(k["theta_deg"]) for k in after_first),
                                         default=None),
        "trajectory": [{"t": s.t, "x": s.pose.x, "z": s.pose.z, "phi_deg": math.degrees(
            s.pose.phi), "key": s.key + 1, "true_y": s.true_y, "true_theta_deg": math.degrees(
            s.true_theta), "est_y": s.est_y, "est_theta_deg": math.degrees(s.est_theta),
            "omega": s.omega, "points": s.points, "pure_rotation": s.pure_rotation}
            for s in steps],
    }


def trajectory_figure(path: Path, spec: NavigationSpec, result: NavigationResult) -> str:
    """Top view: the teach path, the robot's path, the key images, the posters."""
    plt = pyplot()
    teach = [path_pose(spec.start, list(spec.segments), s)
             for s in np.linspace(0, path_length(list(spec.segments)), 200)]
    keys = spec.key_poses()
    steps = result.steps
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot([p.x for p in teach], [p.z for p in teach], "k--", label="teach path")
    ax.plot([s.pose.x for s in steps], [s.pose.z for s in steps], "b-", label="robot")
    ax.scatter([k.x for k in keys], [k.z for k in keys], c="r", zorder=3, label="key images")
    for n, k in enumerate(keys, start=1):
        ax.annotate(str(n), (k.x, k.z), textcoords="offset points", xytext=(6, -4))
    for placed in spec.dataset.targets:
        outline = transform_points(placed.T_world_target, placed.board.outline())
        ax.fill(outline[:, 0], outline[:, 2], color="0.8", zorder=0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.set_title("trajectory (top view; posters in grey)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def errors_figure(path: Path, result: NavigationResult) -> str:
    """Lateral and angular errors (true and estimated) and the control omega over time."""
    plt = pyplot()
    steps = result.steps
    t = [s.t for s in steps]
    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(t, [s.true_y for s in steps], "k", label="true y")
    axes[0].plot(t, [s.est_y for s in steps], "r--", label="estimated y")
    axes[0].set_ylabel("lateral error y (m)")
    axes[1].plot(t, np.degrees([s.true_theta for s in steps]), "k", label="true theta")
    axes[1].plot(t, np.degrees([s.est_theta for s in steps]), "r--", label="estimated theta")
    axes[1].set_ylabel("angular error theta (deg)")
    axes[2].plot(t, [s.omega for s in steps], "b")
    axes[2].set_ylabel("omega (rad/s)")
    axes[2].set_xlabel("time (s)")
    for k in result.key_errors:
        for ax in axes:
            ax.axvline(k["t"], color="0.6", lw=0.8, ls=":")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    axes[0].set_title("errors w.r.t. the current key image (dotted: key image reached)")
    return save_figure(fig, path)


def views_animation(path: Path, frames: list[np.ndarray]) -> str:
    """The recorded views (with the matched corners drawn) as an animated GIF."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=150, loop=0)
    return path.name


def navigation_markdown(spec: NavigationSpec, result: NavigationResult,
                        report: dict[str, Any], plots: list[str]) -> str:
    """navigation.md: the outcome, the errors at each key image, the estimate's accuracy."""
    lines = [f"# Navigation along a visual route: {report['status']}", "", report["message"], "",
             f"Calibration: {report['calibration']}. {spec.keys} key images every "
             f"{spec.key_spacing} m; V = {spec.speed} m/s, dt = {spec.dt} s, Kp = {spec.kp}, "
             f"Kd = {spec.kd}; start {spec.offset_lateral} m lateral, "
             f"{spec.offset_heading_deg} deg heading off the first key image.", "",
             "| key image | t (s) | true y (m) | true theta (deg) | est. y (m) | "
             "est. theta (deg) |", "|---|---|---|---|---|---|"]
    for k in result.key_errors:
        lines.append(f"| {k['key']} | {k['t']:.1f} | {k['y_m']:+.4f} | {k['theta_deg']:+.3f} | "
                     f"{k['est_y_m']:+.4f} | {k['est_theta_deg']:+.3f} |")
    if report["rms_y_error_m"] is not None:
        lines += ["", f"Estimated against true over {report['steps']} steps: RMS y difference "
                  f"{report['rms_y_error_m']:.4f} m, RMS theta difference "
                  f"{report['rms_theta_error_deg']:.3f} deg."]
    lines += ["", "Plots: " + ", ".join(f"`{w}`" for w in plots), ""]
    return "\n".join(lines)


def write_outputs(out: Path, spec: NavigationSpec, result: NavigationResult,
                  report: dict[str, Any]) -> list[str]:
    """navigation.json, the figures and navigation.md into ``out`` (which must exist)."""
    write_json(out / "navigation.json", report)
    written = [trajectory_figure(out / "trajectory.png", spec, result),
               errors_figure(out / "errors.png", result)]
    if result.frames:
        written.append(views_animation(out / "views.gif", result.frames))
    (out / "navigation.md").write_text(navigation_markdown(spec, result, report, written))
    return [*written, "navigation.md"]
