"""A dataset's validation, end to end: observe, calibrate, compare with the truth, report.

:func:`validate_dataset` is what ``omnisynth validate`` runs: corners from a detector (or the
truth plus noise, :mod:`omnisynth.validate.detection.observe`), every requested calibrator
(:mod:`omnisynth.validate.calibrators.registry`), calibrations made elsewhere (``results``, read by
:mod:`omnisynth.validate.models.results`), the comparison with the truth
(:mod:`omnisynth.validate.metrics.compare`), then ``report.json``, ``report.md``, the plots and one
``calibration_<name>.json`` per calibrator in the output folder.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omnisynth.core import workers
from omnisynth.core.reporting import write_json
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import LOSSES, CalibrationInput, IterationProgress
from omnisynth.validate.calibrators.photometric import run as photometric_run
from omnisynth.validate.calibrators.photometric.run import STARTS as PHOTOMETRIC_STARTS
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.detection.observe import observe
from omnisynth.validate.detection.registry import checkerboard_detectors
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.metrics.compare import parameter_errors, projection_difference
from omnisynth.validate.metrics.entry import calibration_entry
from omnisynth.validate.metrics.model_fields import camera_fields
from omnisynth.validate.models.camera_files import write_camera_file
from omnisynth.validate.models.mrcal_bridge import MrcalCamera
from omnisynth.validate.models.results import read_result
from omnisynth.validate.records import CalibrationResult, View
from omnisynth.validate.report.validation import FIGURE_PRELOAD, plots, write_report

DEFAULT_CALIBRATORS = ("omnisynth", "omnisynth-free", "opencv-omnidir", "opencv-omnidir-fixed")
WORKER_PRELOAD = tuple(dict.fromkeys(backends.WORKER_PRELOAD + FIGURE_PRELOAD))
"""What the worker processes import once: the calibrators' and the figures' modules."""


@dataclass
class ValidationSettings:
    """What to validate and how (the command line's flags, by name)."""

    calibrators: list[str] = field(default_factory=lambda: list(DEFAULT_CALIBRATORS))
    results: list[Path] = field(default_factory=list)
    detector: str = "classic"
    compare_detectors: bool = False  # run every checkerboard detector for the comparison
    noise: float | None = None  # pixels; set: calibrate the truth plus this noise
    seed: int = 0
    loss: str = "linear"
    loss_scale: float = 1.0  # pixels
    expect_xi: float | None = None
    xi_tol: float = 0.05
    check: str | None = None  # the calibrator --expect-xi checks (default: the first)
    scale_calibration: bool = False  # scale --result files of another image size
    photometric_start: str = photometric_run.DEFAULT_START  # omnisynth-photometric's start
    photometric_blur_px: float = photometric_run.DEFAULT_BLUR_PX  # its final board blur, pixels
    photometric_step: int = photometric_run.DEFAULT_STEP  # its pixel subsampling

    def validated(self) -> ValidationSettings:
        """Self, or ValidationError naming the flag that is out of range (all of them are
        checked here, before any detection or calibration)."""
        if not (math.isfinite(self.loss_scale) and self.loss_scale > 0):
            raise ValidationError(f"--loss-scale: must be a finite number > 0 pixels, got "
                                  f"{self.loss_scale}")
        if not (math.isfinite(self.xi_tol) and self.xi_tol > 0):
            raise ValidationError(f"--xi-tol: must be a finite number > 0, got {self.xi_tol}")
        if self.noise is not None and not (math.isfinite(self.noise) and self.noise >= 0):
            raise ValidationError(f"--noise: must be a finite number >= 0 pixels, got "
                                  f"{self.noise}")
        if self.expect_xi is not None and not (math.isfinite(self.expect_xi)
                                               and self.expect_xi >= 0):
            raise ValidationError(f"--expect-xi: must be a finite number >= 0, got "
                                  f"{self.expect_xi}")
        if self.seed < 0:
            raise ValidationError(f"--seed: must be an integer >= 0, got {self.seed}")
        if self.loss not in LOSSES:
            raise ValidationError(f"--loss: must be one of {', '.join(LOSSES)}, "
                                  f"got {self.loss!r}")
        known = backends.names()
        unknown = [c for c in self.calibrators if c not in known]
        if unknown:
            raise ValidationError(f"--calibrator: unknown {', '.join(unknown)}; known: "
                                  f"{', '.join(known)}")
        if self.photometric_start not in PHOTOMETRIC_STARTS:
            raise ValidationError(f"--photometric-start: must be one of "
                                  f"{', '.join(PHOTOMETRIC_STARTS)}, got "
                                  f"{self.photometric_start!r}")
        if not (math.isfinite(self.photometric_blur_px) and 0.1 <= self.photometric_blur_px
                <= 20):
            raise ValidationError(f"--photometric-blur: must be 0.1 to 20 pixels, got "
                                  f"{self.photometric_blur_px}")
        if not 1 <= self.photometric_step <= 16:
            raise ValidationError(f"--photometric-step: must be an integer 1 to 16, got "
                                  f"{self.photometric_step}")
        # a calibrator's start runs before it (once) and is reported beside it
        self.calibrators = backends.in_run_order(self.calibrators, self.options())
        if self.expect_xi is not None and not (self.check or self.calibrators):
            raise ValidationError("--expect-xi needs a calibrator (--calibrator or --check)")
        if self.check is not None and self.check not in self.calibrators:
            raise ValidationError(f"--check: {self.check!r} is not among the calibrators run "
                                  f"({', '.join(self.calibrators) or 'none: add --calibrator'})")
        return self

    def options(self) -> dict[str, Any]:
        """The calibrators' settings (:attr:`CalibrationInput.options`)."""
        return {"photometric_start": self.photometric_start,
                "photometric_blur_px": self.photometric_blur_px,
                "photometric_step": self.photometric_step}


@dataclass
class Progress:
    """Callbacks for long work (all optional): a view observed, a calibrator started/done."""

    view: Callable[[str], None] | None = None
    calibrator_started: Callable[[str, int], None] | None = None
    calibrator_done: Callable[[CalibrationResult], None] | None = None
    calibrator_iteration: IterationProgress | None = None  # (iteration, rms, n, seconds)


def xi_check(report: dict[str, Any], name: str, expect: float, tol: float) -> dict[str, Any]:
    """The ``check`` entry: did calibrator ``name`` recover xi within ``tol`` of ``expect``?"""
    entry = report["calibrations"].get(name)
    if entry is None:
        raise ValidationError(f"--check: {name!r} is not among the calibrators run")
    if entry["status"] != "ok":
        return {"calibrator": name, "expect_xi": expect, "tolerance": tol, "xi": None,
                "passed": False, "reason": f"calibration failed: {entry.get('reason')}"}
    xi = entry.get("xi")
    if xi is None:
        return {"calibrator": name, "expect_xi": expect, "tolerance": tol, "xi": None,
                "passed": False, "reason": f"its camera model ({entry.get('model')}) has no xi"}
    return {"calibrator": name, "expect_xi": expect, "tolerance": tol, "xi": xi,
            "passed": bool(abs(xi - expect) <= tol)}


def _write_calibration(out: Path, result: CalibrationResult) -> str:
    """``calibration_<name>.json`` (a unified camera: its record and OpenCV form; another
    registry model: omnisynth JSON, ``{"model", "width", "height", parameters}``, which
    ``camera show`` and ``--result`` read) or, for an mrcal model,
    ``calibration_<name>.cameramodel`` as mrcal wrote it."""
    camera = result.camera
    if isinstance(camera, MrcalCamera):
        path = out / f"calibration_{result.name}.cameramodel"
        path.write_text(camera.cameramodel)
        return path.name
    path = out / f"calibration_{result.name}.json"
    if isinstance(camera, UnifiedCamera):
        write_json(path, {"calibrator": result.name, "camera": camera.to_dict(),
                          "opencv": {**camera.to_opencv(), "width": camera.width,
                                     "height": camera.height}})
    else:  # the camera-file writer's own omnisynth JSON, which its reader reads back
        write_camera_file(path, "json", camera)
    return path.name


def _external_entry(camera: UnifiedCamera, truth: UnifiedCamera) -> tuple[dict[str, Any], dict]:
    """The ``results.<file>`` entry of a calibration made elsewhere, and its difference field."""
    diff = projection_difference(camera, truth)
    return {"status": "ok", "seconds": 0.0, **camera_fields(camera),
            "errors": parameter_errors(camera, truth), "rms_px": None,
            "projection_diff_px": {k: v for k, v in diff.items() if not k.startswith("_")}
            }, diff


def validate_dataset(dataset: Dataset, out: Path, settings: ValidationSettings,
                     progress: Progress | None = None,
                     observed: tuple[list[View], dict[str, Any]] | None = None,
                     cameras_out: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the validation (see the module docstring) into ``out``; returns report.json's
    content. ``out`` must exist and be writable (see
    :func:`omnisynth.core.reporting.prepare_output_folder`). ``observed``: the views and
    detector statistics when the caller has found them already (a rig's validation, which
    also hands them to the rig solver); ``cameras_out`` receives each calibrator's camera.
    """
    settings = settings.validated()
    progress = progress or Progress()
    timings: dict[str, Any] = {}
    if settings.calibrators:  # the workers start while the views are detected
        workers.warm(WORKER_PRELOAD)
    truth = dataset.camera
    external = {str(p): read_result(p, truth.width, truth.height,
                                    scale=settings.scale_calibration) for p in settings.results}

    source = "truth" if settings.noise is not None else settings.detector
    views, stats = [], {}  # only --result files: nothing to detect
    if observed is not None:
        views, stats = observed
    elif settings.calibrators:
        start = time.perf_counter()
        views, stats = observe(dataset, source, detectors=detectors_to_run(settings, source),
                               noise_sigma=settings.noise or 0.0, seed=settings.seed,
                               progress=progress.view)
        timings["detection_s"] = round(time.perf_counter() - start, 3)

    entries, diffs = {}, {}
    given = CalibrationInput(views, truth.width, truth.height, loss=settings.loss,
                             loss_scale=settings.loss_scale, dataset=dataset,
                             options=settings.options(),
                             progress=progress.calibrator_iteration)

    def started(name: str) -> None:
        if progress.calibrator_started:
            progress.calibrator_started(name, len(views))

    def done(result: CalibrationResult) -> None:
        if cameras_out is not None:
            cameras_out[result.name] = result.camera
        entries[result.name], diff = calibration_entry(result, dataset, views)
        if result.camera is not None:
            entries[result.name]["file"] = _write_calibration(out, result)
        if diff is not None:
            diffs[result.name] = diff
        if progress.calibrator_done:
            progress.calibrator_done(result)

    start = time.perf_counter()
    results = backends.run_all(settings.calibrators, given, started, done, parallel=True)
    timings["calibration_s"] = round(time.perf_counter() - start, 3)
    ran = list(results)

    external_entries = {}
    for path, camera in external.items():
        label = f"result: {Path(path).name}"
        external_entries[path], diffs[label] = _external_entry(camera, truth)
        results[label] = CalibrationResult(name=path, status="ok", camera=camera)

    report: dict[str, Any] = {
        "dataset": {"name": dataset.name, "path": str(dataset.root),
                    "views": len(dataset.views)},
        "truth": camera_fields(truth),
        "observations": {"source": _source_label(dataset, source, settings.noise)
                         if settings.calibrators else "none (no calibrator runs)",
                         "views": len(views)},
        "detection": {name: {**s.summary(), "per_view": s.per_view} for name, s in stats.items()},
        "calibrations": entries,
        "results": external_entries,
    }
    for name in ran:
        calibrator = backends.get(name)
        if calibrator.summarise is not None:
            report[calibrator.report_key] = calibrator.summarise(entries, settings.options())
    if settings.expect_xi is not None:
        name = settings.check or settings.calibrators[0]
        report["check"] = xi_check(report, name, settings.expect_xi, settings.xi_tol)
    start = time.perf_counter()
    report["plots"], timings["figures_s"] = plots(out, dataset, results, diffs, views)
    timings["figures_wall_s"] = round(time.perf_counter() - start, 3)
    report["timings"] = timings
    write_report(out, report)
    return report


def detectors_to_run(settings: ValidationSettings, source: str) -> tuple[str, ...]:
    """The image detectors whose statistics the report gives: every checkerboard detector
    with ``compare_detectors``; else the one whose corners are calibrated, and none when the
    corners are the truth or nothing is calibrated (only ``--result`` files)."""
    if settings.compare_detectors:
        return checkerboard_detectors()
    if source == "truth" or not settings.calibrators:
        return ()
    return (source,)


def _source_label(dataset: Dataset, source: str, noise: float | None) -> str:
    """Where the calibrated corners came from, per target type: the checkerboard detector
    named by ``--detector``; a fiducial target's own detector (``--detector`` does not apply)."""
    if source == "truth":
        return f"ground truth + N(0, {noise}^2) px noise"
    kinds = sorted({tv.target_type for tv in dataset.views})
    labels = [source if kind == "checkerboard" else f"{kind} detector" for kind in kinds]
    return ", ".join(labels) or source
