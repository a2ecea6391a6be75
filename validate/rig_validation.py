"""A rig dataset's validation: every camera as its own dataset, then the rig.

:func:`validate_rig` is what ``omnisynth validate`` runs on a dataset whose dataset.json has a
``rig``:

1. each camera is validated alone (:func:`omnisynth.validate.validation.validate_dataset`, the
   one-camera validation with every calibrator asked for) into ``OUT/<camera>/``, from that
   camera's corners (the detector, or the truth plus noise);
2. the rig is calibrated (:func:`omnisynth.validate.solver.rig.calibrate_rig`): every corner of
   every camera, the board poses shared by the cameras that see a board at the same rig pose,
   each camera's pose in the rig (T_cam0_camk) and its intrinsics, in the model it was rendered
   with, free; the intrinsics start from the camera's own calibration by the first calibrator
   that succeeded (converted to the rendered model: validate/models/conversion.py), the
   extrinsics from the board views;
3. the extrinsics are compared with the truth per camera pair (validate/metrics/rig.py:
   rotation error in degrees, translation error in millimetres) beside the solver's predicted
   standard deviations (its covariance, marginalised over the board poses, cross terms kept);
   each camera's rig-refined intrinsics by their projection difference over the image;
4. every ``--result`` file holding several cameras (a Kalibr camchain, basalt's
   calibration.json, an OpenCV stereo file) is scored the same way: its cameras are matched to
   the rig's by name, else in order; its extrinsics are compared pair by pair, its
   intrinsics camera by camera.

``OUT/report.json`` and ``OUT/report.md`` hold the rig's tables and link each camera's report.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.geometry import invert
from omnisynth.core.reporting import markdown_table, write_json
from omnisynth.render.cameras import CameraModelBase
from omnisynth.validate.dataset.load import Dataset, load_dataset
from omnisynth.validate.detection.observe import observe
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.metrics.compare import projection_difference
from omnisynth.validate.metrics.model_fields import camera_fields
from omnisynth.validate.metrics.rig import (
    camera_imu_errors,
    camera_pairs,
    pair_errors,
    truth_extrinsics,
)
from omnisynth.validate.models.camera_files import CameraFile, read_camera_file
from omnisynth.validate.models.conversion import convert
from omnisynth.validate.records import View
from omnisynth.validate.solver.rig import RigInputError, RigObservation, calibrate_rig
from omnisynth.validate.validation import Progress, ValidationSettings, validate_dataset

REPORT_NAME = "omnisynth rig validation"


def rig_observations(views: dict[str, list[View]]) -> list[RigObservation]:
    """Each camera's observed views (id ``POSE/TARGET``) as the rig solver's observations."""
    out = []
    for camera, camera_views in views.items():
        for view in camera_views:
            pose, _, target = view.id.partition("/")
            out.append(RigObservation(pose=pose, camera=camera, target=target,
                                      object_points=view.object_points,
                                      image_points=view.image_points))
    return out


def starting_camera(report: dict[str, Any], results: dict[str, CameraModelBase],
                    model: str) -> tuple[CameraModelBase, str]:
    """The rig solver's starting intrinsics for one camera: the first calibrator of the
    camera's report that succeeded, converted to ``model``; and which one it was."""
    for name, entry in report["calibrations"].items():
        camera = results.get(name)
        if entry.get("status") == "ok" and isinstance(camera, CameraModelBase):
            return convert(camera, model).camera, name
    raise ValidationError("rig: no calibrator calibrated every camera (see each camera's "
                          "report); the rig cannot start")


def _file_poses(file: CameraFile, names: list[str], flag: str) -> dict[str, Any]:
    """The rig's cameras in a result file: name -> (NamedCamera), by name or else in order."""
    own = list(file.cameras)
    if set(names) <= set(own):
        chosen = {n: file.cameras[n] for n in names}
    elif len(own) == len(names):
        chosen = dict(zip(names, (file.cameras[n] for n in own), strict=True))
    else:
        raise ValidationError(f"{flag} {file.path}: holds {len(own)} camera(s) "
                              f"({', '.join(own)}), the rig has {len(names)} "
                              f"({', '.join(names)}); name them alike or list them in order")
    missing = [n for n, c in chosen.items() if c.pose is None]
    if missing and len(names) > 1:
        raise ValidationError(f"{flag} {file.path}: states no pose for {', '.join(missing)} "
                              "(a rig's file must give every camera's extrinsics)")
    return chosen


def imu_truth(raw: dict[str, Any], members: Any) -> dict[str, Any] | None:
    """The camera-IMU truth of a dataset with an IMU: each camera's T_imu_cam =
    T_rig_imu^-1 T_rig_cam and its clock offset to the IMU, the camera's ``timing.time_offset``
    (t_imu = t_cam + time_offset, Kalibr's timeshift_cam_imu; 0 where the camera has no timing
    record: one clock); None without an IMU."""
    record = raw.get("imu")
    if not isinstance(record, dict):
        return None
    imu_rig = invert(np.asarray(record["T_rig_imu"], dtype=float))
    entries = {e.get("name"): e for e in (raw.get("rig") or {}).get("cameras", [])
               if isinstance(e, dict)}

    def offset(name: str) -> float:
        timing = (entries.get(name) or raw.get("camera") or {}).get("timing") or {}
        return float(timing.get("time_offset", 0.0))

    return {"T_imu_cam": {m.name: imu_rig @ m.T_rig_cam for m in members},
            "timeshift_cam_imu_s": {m.name: offset(m.name) for m in members}}


def _camera_imu_entry(file: CameraFile, chosen: dict[str, Any], imu: dict[str, Any]
                      ) -> dict[str, Any] | None:
    """A camchain-imucam's (or basalt's) camera-IMU errors: rotation, translation and time
    offset of each camera against the truth; None when the file's poses are not in an IMU
    frame."""
    if file.reference != "imu":
        return None
    rows = camera_imu_errors({n: c.pose for n, c in chosen.items()}, imu["T_imu_cam"])
    shifts = file.extras.get("timeshift_cam_imu", {})
    basalt = file.extras.get("basalt", {})
    for row in rows:
        own = chosen[row["camera"]].name
        if own in shifts:
            estimate = shifts[own]
        elif "cam_time_offset_ns" in basalt:  # basalt: one offset for every camera, in ns
            estimate = float(basalt["cam_time_offset_ns"]) * 1e-9
        else:
            estimate = None
        true = imu["timeshift_cam_imu_s"][row["camera"]]
        row["timeshift_cam_imu_s"] = estimate
        row["time_offset_error_ms"] = None if estimate is None else 1000.0 * (estimate - true)
    return {"rows": rows, "convention": "T_imu_cam (X_imu = T_imu_cam X_cam); Kalibr's "
                                        "timeshift_cam_imu: t_imu = t_cam + shift"}


def score_result(path: Path, truth: dict[str, CameraModelBase],
                 true_extrinsics: dict[str, np.ndarray], imu: dict[str, Any] | None = None
                 ) -> dict[str, Any]:
    """A rig result file's entry: its pairs' errors and each camera's projection difference;
    with ``imu`` (:func:`imu_truth`) and a file in the IMU's frame (Kalibr's
    camchain-imucam.yaml, basalt's calibration.json) also each camera's pose in the IMU's
    frame and its time offset against the truth."""
    names = list(truth)
    file = read_camera_file(path, flag="--result")
    chosen = _file_poses(file, names, "--result")
    cameras = {}
    for name, named in chosen.items():
        if named.camera.size != truth[name].size:
            raise ValidationError(f"--result {path}: camera {named.name} is calibrated for "
                                  f"{named.camera.width}x{named.camera.height} images, the "
                                  f"rig's {name} has {truth[name].width}x{truth[name].height}")
        diff = projection_difference(named.camera, truth[name])
        cameras[name] = {"file_camera": named.name, **camera_fields(named.camera),
                         "projection_diff_px": {k: v for k, v in diff.items()
                                                if not k.startswith("_")}}
    poses = {n: (c.pose if c.pose is not None else np.eye(4)) for n, c in chosen.items()}
    entry = {"format": file.format, "reference": file.reference, "cameras": cameras,
             "pairs": pair_errors(poses, true_extrinsics, camera_pairs(names))}
    if imu is not None and (camera_imu := _camera_imu_entry(file, chosen, imu)) is not None:
        entry["camera_imu"] = camera_imu
    return entry


def validate_rig(root: Path, out: Path, settings: ValidationSettings,
                 progress: Progress | None = None,
                 say: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Validate the rig dataset at ``root`` into ``out`` (module docstring); report.json's
    content. ``say`` prints a line of progress (a camera started, the rig solver's
    iterations)."""
    say = say or (lambda _line: None)
    first = load_dataset(root)
    if first.rig is None:
        raise ValidationError(f"{root}: not a rig dataset (no rig in dataset.json)")
    members = first.rig
    names = [m.name for m in members]
    truth = {m.name: m.camera for m in members}
    true_extrinsics = truth_extrinsics({m.name: m.T_rig_cam for m in members})
    results_files = list(settings.results)
    per_camera = dataclasses.replace(settings, results=[], expect_xi=settings.expect_xi)
    reports, views, camera_results = {}, {}, {}
    timings: dict[str, float] = {}
    for member in members if settings.calibrators else ():  # only --result files: no camera
        dataset = first if member.name == first.camera_name else load_dataset(root, member.name)
        say(f"camera {member.name} ({member.camera.MODEL}, {len(dataset.views)} target views)")
        folder = out / member.name
        folder.mkdir()
        start = time.perf_counter()
        observed = _observed(dataset, settings, progress)
        results: dict[str, Any] = {}
        report = validate_dataset(dataset, folder, per_camera, progress, observed=observed,
                                  cameras_out=results)
        timings[f"{member.name}_s"] = round(time.perf_counter() - start, 3)
        reports[member.name], views[member.name] = report, observed[0]
        camera_results[member.name] = results
    rig_entry = (_solve_rig(members, truth, true_extrinsics, reports, views, camera_results, say)
                 if settings.calibrators else
                 {"status": "skipped", "reason": "no --calibrator ran (only the --result files "
                                                 "are scored)"})
    report: dict[str, Any] = {
        "report": REPORT_NAME,
        "dataset": {"name": first.name, "path": str(root), "cameras": names},
        "truth": {m.name: {**camera_fields(m.camera), "T_rig_cam": m.T_rig_cam.tolist()}
                  for m in members},
        "cameras": {n: {"report": f"{n}/report.md",
                        "views": reports[n]["observations"]["views"],
                        "calibrations": {c: {k: e.get(k) for k in ("status", "rms_px")}
                                         for c, e in reports[n]["calibrations"].items()}}
                    for n in names if n in reports},
        "rig": rig_entry,
        "results": {str(p): score_result(p, truth, true_extrinsics,
                                         imu_truth(first.raw, members))
                    for p in results_files},
        "timings": timings,
    }
    checks = [reports[n]["check"] for n in names if "check" in reports.get(n, {})]
    if checks:
        report["check"] = {"cameras": dict(zip(names, checks, strict=True)),
                           "passed": all(c["passed"] for c in checks),
                           "calibrator": checks[0]["calibrator"],
                           "expect_xi": checks[0]["expect_xi"],
                           "tolerance": checks[0]["tolerance"],
                           "xi": [c["xi"] for c in checks]}
    write_json(out / "report.json", report)
    (out / "report.md").write_text(markdown(report))
    return report


def _observed(dataset: Dataset, settings: ValidationSettings, progress: Progress | None
              ) -> tuple[list[View], dict[str, Any]]:
    """The camera's corners and detector statistics, as validate_dataset would find them."""
    from omnisynth.validate.validation import detectors_to_run

    source = "truth" if settings.noise is not None else settings.detector
    if not settings.calibrators:
        return [], {}
    return observe(dataset, source, detectors=detectors_to_run(settings, source),
                   noise_sigma=settings.noise or 0.0, seed=settings.seed,
                   progress=progress.view if progress else None)


def _solve_rig(members: Any, truth: dict[str, CameraModelBase],
               true_extrinsics: dict[str, np.ndarray], reports: dict[str, Any],
               views: dict[str, list[View]], camera_results: dict[str, Any],
               say: Callable[[str], None]) -> dict[str, Any]:
    """The rig solver's entry: its start, extrinsics against the truth, refined intrinsics."""
    names = list(truth)
    if len(names) < 2:
        return {"status": "skipped", "reason": "a rig of one camera has no extrinsics"}
    try:
        starts = {n: starting_camera(reports[n], camera_results[n], truth[n].MODEL)
                  for n in names}
    except ValidationError as err:
        return {"status": "failed", "reason": str(err)}
    start = time.perf_counter()
    try:
        solution = calibrate_rig(
            [(n, starts[n][0]) for n in names], rig_observations(views),
            free_intrinsics=True,
            progress=lambda it: (say(f"rig solver: iteration {it.iteration}, RMS "
                                     f"{it.rms_px:.4f} px") if it.iteration % 10 == 1
                                 else None))
    except RigInputError as err:
        return {"status": "failed", "reason": str(err)}
    seconds = time.perf_counter() - start
    pairs = camera_pairs(names)
    rows = pair_errors(solution.extrinsics, true_extrinsics, pairs)
    for row in rows:
        rotation_std, translation_std = solution.relative_std(row["first"], row["second"])
        row["predicted_rotation_std_deg"] = rotation_std
        row["predicted_translation_std_mm"] = translation_std
    cameras = {}
    for n in names:
        diff = projection_difference(solution.cameras[n], truth[n])
        cameras[n] = {"start": starts[n][1], **camera_fields(solution.cameras[n]),
                      "rms_px": solution.rms_px[n],
                      "projection_diff_px": {k: v for k, v in diff.items()
                                             if not k.startswith("_")}}
    return {"status": "ok" if solution.converged else "not converged",
            "seconds": round(seconds, 3), "iterations": solution.iterations,
            "observations": sum(len(v) for v in views.values()),
            "residual_sigma_px": float(np.sqrt(solution.residual_variance)),
            "pairs": rows, "cameras": cameras,
            "extrinsics": {n: solution.extrinsics[n].tolist() for n in names},
            "ignored": [list(map(str, i)) for i in solution.ignored]}


def markdown(report: dict[str, Any]) -> str:
    """The rig report a person reads: each camera's calibrations, the extrinsics' errors."""
    names = report["dataset"]["cameras"]
    lines = [f"# {REPORT_NAME}: {report['dataset']['name']}", "",
             f"Dataset `{report['dataset']['path']}`: a rig of {len(names)} cameras "
             f"({', '.join(names)}).", ""]
    if report["cameras"]:
        lines += ["## Cameras", "",
                  *markdown_table(["camera", "model", "views used", "calibrations", "report"],
                                  [[n, report["truth"][n]["model"], c["views"],
                                    ", ".join(f"{k} {e['status']}" for k, e in
                                              c["calibrations"].items()),
                                    f"[{n}/report.md]({n}/report.md)"]
                                   for n, c in report["cameras"].items()]), ""]
    rig = report["rig"]
    lines += ["## Rig calibration (omnisynth rig solver)", ""]
    if rig["status"] not in ("ok", "not converged"):
        lines += [f"{rig['status']}: {rig.get('reason', '')}", ""]
    else:
        lines += [f"{rig['status']}, {rig['iterations']} iterations, {rig['seconds']:.2f} s, "
                  f"{rig['observations']} board views, residual sigma "
                  f"{rig['residual_sigma_px']:.4f} px. Extrinsics against the truth, with "
                  "the solver's predicted standard deviations (RMS of the error's angle and "
                  "length):", "",
                  *markdown_table(
                      ["pair", "true baseline mm", "rotation error deg", "predicted std deg",
                       "translation error mm", "predicted std mm"],
                      [[r["pair"], r["true_baseline_mm"], r["rotation_error_deg"],
                        r["predicted_rotation_std_deg"], r["translation_error_mm"],
                        r["predicted_translation_std_mm"]] for r in rig["pairs"]], digits=5),
                  "", "Intrinsics refined with the rig (started from the camera's own "
                  "calibration):", "",
                  *markdown_table(["camera", "start", "RMS px", "projection diff mean px",
                                   "max px"],
                                  [[n, c["start"], c["rms_px"], c["projection_diff_px"]["mean"],
                                    c["projection_diff_px"]["max"]]
                                   for n, c in rig["cameras"].items()]), ""]
    for path, entry in report["results"].items():
        lines += [f"## Result `{path}` ({entry['format']})", "",
                  *markdown_table(["pair", "rotation error deg", "translation error mm",
                                   "baseline error mm"],
                                  [[r["pair"], r["rotation_error_deg"],
                                    r["translation_error_mm"], r["baseline_error_mm"]]
                                   for r in entry["pairs"]], digits=5), "",
                  *markdown_table(["camera", "file's camera", "model", "projection diff mean "
                                   "px", "max px"],
                                  [[n, c["file_camera"], c["model"],
                                    c["projection_diff_px"]["mean"],
                                    c["projection_diff_px"]["max"]]
                                   for n, c in entry["cameras"].items()]), ""]
        if "camera_imu" in entry:
            lines += ["Camera-IMU (T_imu_cam and the time offset against the truth):", "",
                      *markdown_table(["camera", "rotation error deg", "translation error mm",
                                       "timeshift_cam_imu s", "time offset error ms"],
                                      [[r["camera"], r["rotation_error_deg"],
                                        r["translation_error_mm"], r["timeshift_cam_imu_s"],
                                        r["time_offset_error_ms"]]
                                       for r in entry["camera_imu"]["rows"]], digits=5), ""]
    if "check" in report:
        c = report["check"]
        lines += [f"Check: {c['calibrator']} xi per camera {c['xi']} against {c['expect_xi']} "
                  f"+- {c['tolerance']}: {'passed' if c['passed'] else 'FAILED'}", ""]
    return "\n".join(lines)
