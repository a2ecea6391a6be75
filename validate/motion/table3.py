"""Camera motion for every view pair of a dataset (the paper's Table III), and its report.

The dataset's ``motions`` list the frame pairs and their true displacement (camera 2 in
camera 1's frame). For each pair, the corners seen in both frames (same target, same corner
id) are lifted with the calibration and the motion is estimated from them
(:func:`omnisynth.validate.motion.homography.estimate_motion`); the errors are those of the paper
(rotation: angle of R_true R_est^-1; translation: angle between the unit translations).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from omnisynth.core.reporting import fmt, markdown_table
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.motion.homography import axis_angle_deg, estimate_motion, motion_errors
from omnisynth.validate.records import View

PAPER_TABLE3 = {
    "a": {"translation_error_deg": 0.917, "rotation_error_deg": None,
          "estimated_translation": [0.841, -0.344, 0.417]},
    "b": {"translation_error_deg": None, "rotation_error_deg": 3.20,
          "estimated_u_theta_deg": [0.206, -39.4, -3.20]},
    "c": {"translation_error_deg": 1.21, "rotation_error_deg": 1.831,
          "estimated_translation": [0.673, -0.015, 0.740],
          "estimated_u_theta_deg": [0.470, -21.77, -0.006]},
}
"""The paper's Table III (Courbon et al. 2007), beside which ours is printed."""


MOTION_KEYS = ("name", "first", "second", "T_cam1_cam2", "translation_direction")
"""The keys of a ``motions`` entry that :func:`motion_case` reads (render/scene.py writes them)."""


def check_motions(motions: Any, where: str, frame_ids: set[str]) -> list[dict[str, Any]]:
    """A dataset's ``motions`` list, or ValidationError naming ``where`` (dataset.json) and the
    entry's key: every entry has a unique string ``name``, ``first`` and ``second`` frames of
    the dataset, a 4x4 ``T_cam1_cam2`` and a 3-vector ``translation_direction`` of finite
    numbers."""
    if not isinstance(motions, list) or not motions:
        raise ValidationError(f"{where}: no 'motions' list (render a spec with views.mode = "
                              "'motions', such as scenes/table3.toml)")

    def numbers(value: Any, shape: tuple[int, ...]) -> bool:
        try:
            array = np.array(value, dtype=object)
        except ValueError:  # ragged
            return False
        return array.shape == shape and all(
            isinstance(v, int | float) and not isinstance(v, bool) and abs(v) < 1e300
            for v in array.ravel())  # finite (NaN fails the comparison too)

    names = set()
    for k, m in enumerate(motions):
        at = f"{where}: motions[{k}]"
        if not isinstance(m, dict):
            raise ValidationError(f"{at}: expected an object, got {type(m).__name__}")
        missing = [key for key in MOTION_KEYS if key not in m]
        if missing:
            raise ValidationError(f"{at}: missing {', '.join(missing)}")
        if not isinstance(m["name"], str) or not m["name"] or m["name"] in names:
            raise ValidationError(f"{at}.name: expected a unique non-empty string, got "
                                  f"{m['name']!r}")
        names.add(m["name"])
        for key in ("first", "second"):
            if not isinstance(m[key], str) or m[key] not in frame_ids:
                raise ValidationError(f"{at}.{key}: expected a frame id of the dataset, got "
                                      f"{m[key]!r}")
        if not numbers(m["T_cam1_cam2"], (4, 4)):
            raise ValidationError(f"{at}.T_cam1_cam2: expected a 4x4 matrix of finite numbers")
        if not numbers(m["translation_direction"], (3,)):
            raise ValidationError(f"{at}.translation_direction: expected 3 finite numbers")
    return motions


def corners_by_frame(views: list[View]) -> dict[str, dict[str, np.ndarray]]:
    """Observed views (ids ``frame/target``) -> frame id -> target id -> corners (N, 2)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for view in views:
        frame, target = view.id.split("/", 1)
        out.setdefault(frame, {})[target] = view.image_points
    return out


def pair_rays(camera: UnifiedCamera, first: dict[str, np.ndarray],
              second: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Unit rays (N, 3) of the corners seen in both frames, in each camera's frame."""
    x1s, x2s = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for target, c1 in first.items():
        if target not in second:
            continue
        c2 = second[target]
        both = np.isfinite(c1).all(axis=1) & np.isfinite(c2).all(axis=1)
        r1, ok1 = camera.unproject(c1[both])
        r2, ok2 = camera.unproject(c2[both])
        x1s.append(r1[ok1 & ok2])
        x2s.append(r2[ok1 & ok2])
    return np.concatenate(x1s), np.concatenate(x2s)


def motion_case(motion: dict[str, Any], camera: UnifiedCamera,
                corners: dict[str, dict[str, np.ndarray]]) -> dict[str, Any]:
    """One row of Table III: the estimate for a ``motions`` entry of dataset.json."""
    truth = np.array(motion["T_cam1_cam2"])
    x1, x2 = pair_rays(camera, corners.get(motion["first"], {}),
                       corners.get(motion["second"], {}))
    entry: dict[str, Any] = {"first": motion["first"], "second": motion["second"],
                             "true_translation": motion["translation_direction"],
                             "true_u_theta_deg": axis_angle_deg(truth[:3, :3]).tolist(),
                             "points": len(x1)}
    if len(x1) < 8:
        entry.update(status="failed", reason=f"only {len(x1)} corners seen in both views")
    else:
        est = estimate_motion(x1, x2)
        entry.update(status="ok", pure_rotation=est.pure_rotation,
                     estimated_translation=None if est.translation_direction is None
                     else est.translation_direction.tolist(),
                     estimated_u_theta_deg=axis_angle_deg(est.rotation).tolist(),
                     rms_angle_deg=est.rms_angle_deg, gric=est.gric,
                     **motion_errors(est, truth))
    entry["paper"] = PAPER_TABLE3.get(motion["name"])
    return entry


def table3_markdown(report: dict[str, Any]) -> str:
    """The report as a person reads it: our Table III beside the paper's errors."""
    header = ["case", "points", "true unit t", "estimated unit t", "true u theta (deg)",
              "estimated u theta (deg)", "translation error (deg)", "paper",
              "rotation error (deg)", "paper"]
    rows = []
    for name, c in report["cases"].items():
        paper = c.get("paper") or {}
        if c["status"] != "ok":
            rows.append([name, c["points"], f"failed: {c['reason']}", *[""] * 7])
            continue
        est_t = ("undefined (pure rotation)" if c["pure_rotation"]
                 else fmt(c["estimated_translation"], 3))
        rows.append([name, c["points"], fmt(c["true_translation"], 3), est_t,
                     fmt(c["true_u_theta_deg"], 2), fmt(c["estimated_u_theta_deg"], 2),
                     fmt(c["translation_error_deg"], 4),
                     fmt(paper.get("translation_error_deg"), 3),
                     fmt(c["rotation_error_deg"], 4), fmt(paper.get("rotation_error_deg"), 3)])
    lines = [f"# Table III from `{report['dataset']}`", "",
             f"Calibration: {report['calibration']}; corners: {report['detector']}.", "",
             *markdown_table(header, rows), "",
             "Rotation error: angle of R_true R_est^-1. Translation error: angle between the "
             "true and estimated unit translations (camera 2 in camera 1's frame).", ""]
    return "\n".join(lines)
