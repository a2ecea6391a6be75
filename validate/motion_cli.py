"""``omnisynth motion DATASET``: the paper's Table III from a dataset's view pairs."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from tqdm import tqdm

from validate.errors import ValidationError

PAPER_TABLE3 = {
    "a": {"translation_error_deg": 0.917, "rotation_error_deg": None,
          "estimated_translation": [0.841, -0.344, 0.417]},
    "b": {"translation_error_deg": None, "rotation_error_deg": 3.20,
          "estimated_u_theta_deg": [0.206, -39.4, -3.20]},
    "c": {"translation_error_deg": 1.21, "rotation_error_deg": 1.831,
          "estimated_translation": [0.673, -0.015, 0.740],
          "estimated_u_theta_deg": [0.470, -21.77, -0.006]},
}


def add_motion_parser(sub) -> None:
    m = sub.add_parser("motion", help="camera motion between view pairs (the paper's Table III)")
    m.add_argument("dataset", type=Path, help="dataset folder with 'motions' (scenes/table3.toml)")
    m.add_argument("--calibration", default="truth",
                   help="'truth' (the dataset's camera), a calibration file (OpenCV YAML, "
                        "Kalibr camchain, omnisynth JSON such as a validate report's "
                        "calibration_omnisynth.json) or a calibrator name run on this dataset")
    m.add_argument("--detector", choices=("classic", "sb", "truth"), default="classic",
                   help="corners from a detector, or the exact ground truth")
    m.add_argument("--out", type=Path, help="output folder (default: DATASET/motion)")


def _calibration(arg: str, dataset, views) -> tuple[Any, str]:
    from validate import calibrate as backends
    from validate.results import read_result

    cam = dataset.camera
    if arg == "truth":
        return cam, "ground truth"
    if arg in backends.names():
        result = backends.run(arg, views, cam.width, cam.height)
        if result.status != "ok":
            raise ValidationError(f"--calibration {arg}: calibration failed ({result.reason})")
        return result.camera, f"{arg} on this dataset's {len(views)} views"
    if not Path(arg).exists():
        raise ValidationError(f"--calibration: {arg!r} is neither 'truth', a calibrator "
                              f"({', '.join(backends.names())}) nor an existing file")
    return read_result(arg, cam.width, cam.height), f"file {arg}"


def run_motion(args: argparse.Namespace) -> int:
    from validate.data import load_dataset
    from validate.detect import detect_view
    from validate.motion import axis_angle_deg, estimate_motion, motion_errors
    from validate.solver import View

    dataset = load_dataset(args.dataset)
    motions = dataset.raw.get("motions") or []
    if not motions:
        raise ValidationError(f"{args.dataset}/dataset.json: no 'motions' (render a spec with "
                              "views.mode = 'motions', such as scenes/table3.toml)")
    corners: dict[str, dict[str, np.ndarray]] = {}
    for tv in tqdm(dataset.views, desc="detecting", unit="view", file=sys.stderr):
        if args.detector == "truth":
            found = tv.corners_px.copy()
            found[~tv.corners_valid] = np.nan
        else:
            gray = cv2.imread(str(tv.image), cv2.IMREAD_GRAYSCALE)
            if gray is None:
                raise ValidationError(f"{tv.image}: missing or not an image")
            cols, rows = tv.inner_corners
            det = detect_view(gray, tv.corners_px, cols, rows, args.detector)
            found = det.corners if det.found else None
        if found is not None:
            corners.setdefault(tv.frame_id, {})[tv.target_id] = (found, tv.object_points)
    views = [View(f"{f}/{t}", obj, c) for f, ts in corners.items() for t, (c, obj) in ts.items()
             if np.isfinite(c).all()]
    camera, source = _calibration(args.calibration, dataset, views)

    cases = {}
    for m in motions:
        first, second = corners.get(m["first"], {}), corners.get(m["second"], {})
        x1s, x2s = [], []
        for target, (c1, _) in first.items():
            if target not in second:
                continue
            c2 = second[target][0]
            both = np.isfinite(c1).all(axis=1) & np.isfinite(c2).all(axis=1)
            r1, ok1 = camera.lift(c1[both])
            r2, ok2 = camera.lift(c2[both])
            x1s.append(r1[ok1 & ok2])
            x2s.append(r2[ok1 & ok2])
        entry: dict[str, Any] = {"first": m["first"], "second": m["second"],
                                 "true_translation": m["translation_direction"],
                                 "true_u_theta_deg": axis_angle_deg(
                                     np.array(m["T_cam1_cam2"])[:3, :3]).tolist()}
        n = sum(len(x) for x in x1s)
        entry["points"] = n
        if n < 8:
            entry.update(status="failed", reason=f"only {n} corners seen in both views")
        else:
            est = estimate_motion(np.concatenate(x1s), np.concatenate(x2s))
            entry.update(status="ok", pure_rotation=est.pure_rotation,
                         estimated_translation=None if est.translation_direction is None
                         else est.translation_direction.tolist(),
                         estimated_u_theta_deg=axis_angle_deg(est.rotation).tolist(),
                         rms_angle_deg=est.rms_angle_deg, gric=est.gric,
                         **motion_errors(est, np.array(m["T_cam1_cam2"])))
        entry["paper"] = PAPER_TABLE3.get(m["name"])
        cases[m["name"]] = entry

    out = args.out or args.dataset / "motion"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValidationError(f"--out {out}: cannot write there ({err.strerror})") from None
    report = {"dataset": str(args.dataset), "calibration": source,
              "camera": camera.to_dict(), "detector": args.detector, "cases": cases}
    (out / "motion.json").write_text(json.dumps(report, indent=1) + "\n")
    (out / "motion.md").write_text(_markdown(report))
    print((out / "motion.md").read_text())
    return 0


def _f(v: Any, fmt: str = "{:.3f}") -> str:
    if v is None:
        return "-"
    if isinstance(v, list):
        return "(" + ", ".join(fmt.format(x) for x in v) + ")"
    return fmt.format(v)


def _markdown(report: dict[str, Any]) -> str:
    lines = [f"# Table III from `{report['dataset']}`", "",
             f"Calibration: {report['calibration']}; corners: {report['detector']}.", "",
             "| case | points | true unit t | estimated unit t | true u theta (deg) | "
             "estimated u theta (deg) | translation error (deg) | paper | rotation error (deg) "
             "| paper |", "|---" * 10 + "|"]
    for name, c in report["cases"].items():
        paper = c.get("paper") or {}
        if c["status"] != "ok":
            lines.append(f"| {name} | {c['points']} | failed: {c['reason']} |" + " |" * 7)
            continue
        est_t = "undefined (pure rotation)" if c["pure_rotation"] else _f(
            c["estimated_translation"])
        lines.append(
            f"| {name} | {c['points']} | {_f(c['true_translation'])} | {est_t} | "
            f"{_f(c['true_u_theta_deg'], '{:.2f}')} | {_f(c['estimated_u_theta_deg'], '{:.2f}')} "
            f"| {_f(c['translation_error_deg'], '{:.4f}')} | "
            f"{_f(paper.get('translation_error_deg'))} | {_f(c['rotation_error_deg'], '{:.4f}')} "
            f"| {_f(paper.get('rotation_error_deg'))} |")
    lines += ["", "Rotation error: angle of R_true R_est^-1. Translation error: angle between "
              "the true and estimated unit translations (camera 2 in camera 1's frame).", ""]
    return "\n".join(lines)
