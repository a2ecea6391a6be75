"""``omnisynth validate DATASET``: detect, calibrate, compare with the truth, write a report."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from omnisynth.commands.common import EXIT_CHECK_FAILED, CalibrationProgress
from omnisynth.core.progress import say
from omnisynth.validate.calibrators import registry
from omnisynth.validate.calibrators.base import LOSSES
from omnisynth.validate.calibrators.photometric.run import (
    DEFAULT_BLUR_PX,
    DEFAULT_START,
    DEFAULT_STEP,
    STARTS,
)
from omnisynth.validate.calibrators.photometric.run import NAME as PHOTOMETRIC
from omnisynth.validate.detection.registry import checkerboard_detectors
from omnisynth.validate.validation import DEFAULT_CALIBRATORS

CALIBRATORS = registry.names()
REPORT_FILES = ("report.json", "report.md", "*.png", "calibration_*.json",
                "calibration_*.cameramodel")
"""What a validation report folder holds (validate/validation.py writes nothing else)."""
INTERRUPTED_HINT = "nothing was written (the report folder appears only when complete)"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``validate`` subcommand's arguments."""
    v = sub.add_parser("validate", help="detect, calibrate and compare a dataset with its truth")
    v.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder (holds dataset.json)")
    v.add_argument("--calibrator", action="append", choices=CALIBRATORS, metavar="NAME",
                   help="calibration back end, one of " + ", ".join(CALIBRATORS)
                        + " (repeat the flag for several; default: all four, or none "
                          "when --result is given)")
    v.add_argument("--result", action="append", type=Path, default=[], metavar="FILE",
                   help="a calibration made elsewhere to validate, in any format 'omnisynth "
                        "camera show' reads (Kalibr camchain, OpenCV FileStorage YAML/XML, "
                        "basalt calibration.json, camodocal/VINS YAML, mrcal .cameramodel, "
                        "omnisynth JSON); repeatable")
    v.add_argument("--scale-calibration", action="store_true",
                   help="scale a --result file calibrated for another image size to the "
                        "dataset's (default: refuse it)")
    v.add_argument("--detector", choices=checkerboard_detectors(), default="classic",
                   help="corner detector whose corners are calibrated")
    v.add_argument("--compare-detectors", action="store_true",
                   help="also run every other checkerboard detector and compare them with the "
                        "truth in the report (default: only the detector calibrated, none "
                        "with --noise)")
    v.add_argument("--noise", type=float, metavar="SIGMA",
                   help="calibrate ground-truth corners plus Gaussian noise of SIGMA pixels "
                        "instead of detected corners")
    v.add_argument("--seed", type=int, default=0, metavar="N", help="seed of --noise")
    v.add_argument("--loss", choices=LOSSES, default="linear",
                   help="robust loss of our solver (scipy names; OpenCV has none)")
    v.add_argument("--loss-scale", type=float, default=1.0, metavar="PX",
                   help="inlier scale of --loss in pixels")
    v.add_argument("--photometric-start", choices=list(STARTS), default=DEFAULT_START,
                   metavar="NAME", help=f"corner-based calibrator {PHOTOMETRIC} starts from "
                   f"and keeps the fixed parameters of: {', '.join(STARTS)} (default "
                   f"{DEFAULT_START}); it runs first and is reported beside it")
    v.add_argument("--photometric-blur", type=float, default=DEFAULT_BLUR_PX, metavar="PX",
                   help=f"final board blur of {PHOTOMETRIC}'s model, in pixels (default "
                        f"{DEFAULT_BLUR_PX}; a first level blurs 4x more, at least 1.5 px)")
    v.add_argument("--photometric-step", type=int, default=DEFAULT_STEP, metavar="N",
                   help=f"{PHOTOMETRIC} uses every N-th pixel in x and y (default "
                        f"{DEFAULT_STEP})")
    v.add_argument("--out", type=Path, metavar="DIR",
                   help="report folder (default: DATASET-report beside the dataset; written "
                        "whole: staged, then renamed)")
    v.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out that holds more than an earlier report "
                        "(an earlier report alone is replaced without it)")
    v.add_argument("--no-verify", action="store_true",
                   help="skip the dataset's input check (checksums, image sizes, the truth "
                        "against its spec)")
    v.add_argument("--expect-xi", type=float, metavar="V", help="exit non-zero unless the "
                   "checked calibrator's xi is within --xi-tol of V")
    v.add_argument("--xi-tol", type=float, default=0.05, metavar="T",
                   help="tolerance of --expect-xi (default 0.05)")
    v.add_argument("--check", metavar="NAME",
                   help="calibrator checked by --expect-xi (default: the first)")


def run(args: argparse.Namespace) -> int:
    """Validate, showing progress; exit 1 when --expect-xi is given and missed."""
    from omnisynth.core.reporting import beside, check_apart
    from omnisynth.exports.staging import check_destination, holds_only, staged_folder
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.models.results import read_result
    from omnisynth.validate.validation import Progress, ValidationSettings, validate_dataset

    calibrators = args.calibrator or (list(DEFAULT_CALIBRATORS) if not args.result else [])
    settings = ValidationSettings(
        calibrators=calibrators, results=args.result, detector=args.detector,
        compare_detectors=args.compare_detectors, noise=args.noise,
        seed=args.seed, loss=args.loss, loss_scale=args.loss_scale, expect_xi=args.expect_xi,
        xi_tol=args.xi_tol, check=args.check,
        scale_calibration=args.scale_calibration, photometric_start=args.photometric_start,
        photometric_blur_px=args.photometric_blur,
        photometric_step=args.photometric_step).validated()
    if settings.calibrators:  # the worker processes start while the dataset is read
        from omnisynth.core import workers
        from omnisynth.validate.validation import WORKER_PRELOAD

        workers.warm(WORKER_PRELOAD)
    out = args.out or beside(args.dataset, "report")
    check_apart(out, [("DATASET", args.dataset), *(("--result", p) for p in settings.results)])
    # an earlier validation report (its files and nothing else) is replaced whole without
    # --overwrite: the README's first command can be run again
    dataset = load_dataset(args.dataset)
    overwrite = args.overwrite or holds_only(out, REPORT_FILES, "report.json", subfolders=(
        tuple(m.name for m in dataset.rig) if dataset.rig is not None else ()))
    check_destination(out, overwrite)  # before any work
    if not args.no_verify:
        from omnisynth.validate.dataset.verify import verify_inputs

        verify_inputs(args.dataset)
    if dataset.rig is not None:
        return _run_rig(args, dataset, settings, out, overwrite)
    for path in settings.results:  # a bad --result fails before the report folder is made
        read_result(path, dataset.camera.width, dataset.camera.height,
                    scale=settings.scale_calibration)
    shown = CalibrationProgress(len(settings.calibrators))  # bars open when work starts

    def iterated(iteration: int, rms: float, pixels: int, seconds: float) -> None:
        say(f"{shown.running}: iteration {iteration}, residual RMS {rms:.5f} on {pixels} "
            f"pixels, {seconds:.1f} s")

    try:
        with staged_folder(out, overwrite) as stage:  # the report whole, or nothing
            report = validate_dataset(dataset, stage, settings, Progress(
                view=lambda _view_id: shown.detected(len(dataset.views), "view"),
                calibrator_started=shown.started, calibrator_done=shown.done,
                calibrator_iteration=iterated))
    finally:
        shown.close()
    print(f"report: {out / 'report.md'}")
    if "check" in report:
        c = report["check"]
        xi = "none" if c["xi"] is None else f"{c['xi']:.4f}"
        print(f"check {'passed' if c['passed'] else 'FAILED'}: {c['calibrator']} xi = {xi} "
              f"(expected {c['expect_xi']} +- {c['tolerance']})")
        return 0 if c["passed"] else EXIT_CHECK_FAILED
    return 0


def _run_rig(args: argparse.Namespace, dataset: Any, settings: Any, out: Path,
             overwrite: bool) -> int:
    """A rig dataset: each camera validated into OUT/<camera>/, then the rig
    (validate/rig_validation.py); the --result files are scored as rigs."""
    from omnisynth.exports.staging import staged_folder
    from omnisynth.validate.metrics.rig import truth_extrinsics
    from omnisynth.validate.rig_validation import imu_truth, score_result, validate_rig
    from omnisynth.validate.validation import Progress

    truth = {m.name: m.camera for m in dataset.rig}
    extrinsics = truth_extrinsics({m.name: m.T_rig_cam for m in dataset.rig})
    for path in settings.results:  # a bad --result fails before the report folder is made
        score_result(path, truth, extrinsics, imu_truth(dataset.raw, dataset.rig))
    shown = CalibrationProgress(len(settings.calibrators) * len(dataset.rig))
    try:
        with staged_folder(out, overwrite) as stage:
            report = validate_rig(args.dataset, stage, settings, Progress(
                view=lambda _view_id: shown.detected(len(dataset.views), "view"),
                calibrator_started=shown.started, calibrator_done=shown.done), say=say)
    finally:
        shown.close()
    print(f"report: {out / 'report.md'}")
    for row in report["rig"].get("pairs", []):
        print(f"rig {row['pair']}: rotation error {row['rotation_error_deg']:.5f} deg "
              f"(predicted std {row['predicted_rotation_std_deg']:.5f}), translation error "
              f"{row['translation_error_mm']:.4f} mm (predicted std "
              f"{row['predicted_translation_std_mm']:.4f})")
    if "check" in report:
        c = report["check"]
        xis = ", ".join("none" if x is None else f"{x:.4f}" for x in c["xi"])
        print(f"check {'passed' if c['passed'] else 'FAILED'}: {c['calibrator']} xi = {xis} "
              f"(expected {c['expect_xi']} +- {c['tolerance']})")
        return 0 if c["passed"] else EXIT_CHECK_FAILED
    return 0
