"""Run a benchmark suite: render the datasets it lacks, detect, run every calibrator on every
dataset, keep each result, never stop on one failure.

Folders under ``out``::

    datasets/<scenario>-seed<N>/        the dataset (render/dataset.py: resumable; a rerun
                                        keeps every frame whose run key and checksums match)
    results/<dataset>/<calibrator>.json  the calibration's report entry
                                        (validate/metrics/entry.py: calibration_entry) and its key

A result is reused when its key, sha256 of (the dataset's run key, the calibrator, the
detector, omnisynth's version and :func:`code_fingerprint`, the validators' source), is the
one this run would write; a failed calibration is a result too (its reason is kept). Any
exception of a dataset (render, detection) or of a calibrator (its run and its report entry)
becomes a failure of that dataset or calibrator with a one-line reason.

``extra`` results (``--result NAME=DIR``): calibrations made elsewhere, one file per dataset,
``DIR/<dataset>.<ext>`` or the one file in ``DIR/<dataset>/``, in any format
:mod:`omnisynth.validate.models.camera_files` reads; each becomes a row NAME, judged by the same
projection difference (no poses, no uncertainty); a missing or unreadable file is a failure.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import omnisynth.validate
from omnisynth.benchmark.suite import Scenario, Suite
from omnisynth.core.reporting import one_line, write_json
from omnisynth.core.version import __version__
from omnisynth.render.dataset import write_dataset
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.dataset.load import load_dataset
from omnisynth.validate.detection.observe import observe
from omnisynth.validate.metrics.compare import projection_difference
from omnisynth.validate.metrics.entry import calibration_entry
from omnisynth.validate.metrics.model_fields import camera_fields, parameter_errors
from omnisynth.validate.models.camera_files import read_camera_file

RESULT_FORMAT = 2
"""Version of the result files' layout (part of their key)."""


@dataclass
class BenchmarkProgress:
    """Callbacks for long work (all optional)."""

    datasets_total: Callable[[int], None] | None = None
    dataset_started: Callable[[str], None] | None = None
    frame: Callable[[str, int, int, str], None] | None = None  # dataset, done, total, status
    dataset_done: Callable[[str, str], None] | None = None  # dataset, status line
    calibration_done: Callable[[str, str, dict[str, Any], bool], None] | None = None


@dataclass
class DatasetOutcome:
    name: str
    scenario: Scenario
    seed: int
    path: Path
    status: str  # "ok" or "failed"
    reason: str | None = None
    seconds_render: float = 0.0
    views_observed: int | None = None


@functools.cache
def code_fingerprint() -> str:
    """sha256 of every source file of omnisynth.validate (the calibrators, the helper run by
    mrcal's Python, the comparison and the report entry): a result made by other code is not
    reused."""

    root = Path(omnisynth.validate.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def result_key(run_key: str, calibrator: str, detector: str) -> str:
    """sha256 of what makes a result valid for reuse."""
    text = json.dumps([RESULT_FORMAT, run_key, calibrator, detector, __version__,
                       code_fingerprint()])
    return hashlib.sha256(text.encode()).hexdigest()


def _reason(err: BaseException) -> str:
    return f"{type(err).__name__}: {one_line(err)}"


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _render(suite: Suite, scenario: Scenario, seed: int, folder: Path, executor: object,
            progress: BenchmarkProgress) -> None:

    name = suite.dataset_name(scenario, seed)

    def frame(done: int, total: int, status: str) -> None:
        if progress.frame:
            progress.frame(name, done, total, status)

    kwargs = {"executor": executor} if executor is not None else {}
    write_dataset(suite.spec(scenario, seed), folder, progress=frame, **kwargs)


def _entry(name: str, views: list, dataset: Any, width: int, height: int) -> dict[str, Any]:
    """Run one calibrator and make its report entry; any exception is a failed entry."""

    start = time.perf_counter()
    try:
        # a calibrator that starts from another runs that one first (its result is not kept)
        given = CalibrationInput(views, width, height, dataset=dataset)
        result = backends.run_all([name], given)[name]
        entry, _ = calibration_entry(result, dataset, views)
    except Exception as err:  # the benchmark never stops on one calibrator
        return {"status": "failed", "reason": _reason(err),
                "seconds": round(time.perf_counter() - start, 3),
                "traceback_tail": traceback.format_exc().strip().splitlines()[-3:]}
    entry.pop("pose_errors", None)  # per view; the summary stays
    return entry


def run_suite(suite: Suite, out: Path, executor: object = None,
              progress: BenchmarkProgress | None = None
              ) -> tuple[list[DatasetOutcome], dict[str, dict[str, dict[str, Any]]]]:
    """Render, detect and calibrate every dataset of ``suite`` under ``out``; returns the
    datasets and ``results[dataset][calibrator]`` (report entries)."""

    progress = progress or BenchmarkProgress()
    pairs = [(s, seed) for s in suite.scenarios for seed in suite.seeds]
    if progress.datasets_total:
        progress.datasets_total(len(pairs))
    outcomes: list[DatasetOutcome] = []
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for scenario, seed in pairs:
        name = suite.dataset_name(scenario, seed)
        folder = out / "datasets" / name
        outcome = DatasetOutcome(name, scenario, seed, folder, "ok")
        outcomes.append(outcome)
        results[name] = {}
        if progress.dataset_started:
            progress.dataset_started(name)
        start = time.perf_counter()
        try:
            _render(suite, scenario, seed, folder, executor, progress)
            dataset = load_dataset(folder)
        except Exception as err:  # one dataset's failure fails its calibrations, no more
            outcome.status, outcome.reason = "failed", f"dataset: {_reason(err)}"
            for calibrator in suite.calibrators:
                results[name][calibrator] = {"status": "failed", "reason": outcome.reason}
            if progress.dataset_done:
                progress.dataset_done(name, f"failed ({outcome.reason})")
            continue
        outcome.seconds_render = time.perf_counter() - start
        run_key = dataset.raw["run_key"]
        result_dir = out / "results" / name
        result_dir.mkdir(parents=True, exist_ok=True)
        todo = []
        for calibrator in suite.calibrators:
            cached = _read_json(result_dir / f"{calibrator}.json")
            if cached and cached.get("key") == result_key(run_key, calibrator, suite.detector):
                results[name][calibrator] = cached["entry"]
                if progress.calibration_done:
                    progress.calibration_done(name, calibrator, cached["entry"], True)
            else:
                todo.append(calibrator)
        views: list = []
        if todo:
            try:
                views, _ = observe(dataset, suite.detector, detectors=())
            except Exception as err:
                outcome.status, outcome.reason = "failed", f"detection: {_reason(err)}"
        outcome.views_observed = len(views) if todo else None
        for calibrator in todo:
            if outcome.status == "failed":
                entry = {"status": "failed", "reason": outcome.reason}
            else:
                entry = _entry(calibrator, views, dataset, dataset.camera.width,
                               dataset.camera.height)
            entry["views_observed"] = len(views)
            write_json(result_dir / f"{calibrator}.json",
                       {"key": result_key(run_key, calibrator, suite.detector),
                        "dataset": name, "calibrator": calibrator, "entry": entry})
            results[name][calibrator] = entry
            if progress.calibration_done:
                progress.calibration_done(name, calibrator, entry, False)
        if progress.dataset_done:
            progress.dataset_done(name, outcome.status)
    return outcomes, results


def _result_file(directory: Path, dataset: str) -> Path | None:
    files = sorted(p for p in directory.glob(f"{dataset}.*") if p.is_file())
    folder = directory / dataset
    if folder.is_dir():
        files += sorted(p for p in folder.iterdir() if p.is_file())
    return files[0] if len(files) == 1 else None


def external_results(extra: dict[str, Path], outcomes: list[DatasetOutcome]
                     ) -> dict[str, dict[str, dict[str, Any]]]:
    """``results[dataset][NAME]`` for each ``--result NAME=DIR`` (module docstring)."""

    out: dict[str, dict[str, dict[str, Any]]] = {o.name: {} for o in outcomes}
    for label, directory in extra.items():
        for outcome in outcomes:
            path = _result_file(directory, outcome.name)
            if outcome.status != "ok":
                out[outcome.name][label] = {"status": "failed", "reason": outcome.reason}
                continue
            if path is None:
                out[outcome.name][label] = {
                    "status": "failed", "reason": f"no result: {directory} holds no single "
                    f"file {outcome.name}.* or {outcome.name}/FILE"}
                continue
            try:
                truth = load_dataset(outcome.path).camera
                named = read_camera_file(path, size=truth.size, flag="--result").camera(None)
                if named.stated_size not in (None, truth.size):
                    raise ValueError(f"{path}: calibrated for {named.stated_size[0]}x"
                                     f"{named.stated_size[1]}, the dataset is "
                                     f"{truth.width}x{truth.height}")
                camera = named.camera
                diff = projection_difference(camera, truth)
                out[outcome.name][label] = {
                    "status": "ok", "seconds": None, "file": str(path), **camera_fields(camera),
                    "errors": parameter_errors(camera, truth),
                    "projection_diff_px": {k: v for k, v in diff.items()
                                           if not k.startswith("_")}}
            except Exception as err:  # a bad file is that row's failure
                out[outcome.name][label] = {"status": "failed", "reason": _reason(err)}
    return out
