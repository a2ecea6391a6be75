"""Run a benchmark suite: render the datasets it lacks, detect, run every calibrator on every
dataset, keep each result, never stop on one failure.

Folders under ``out``::

    datasets/<scenario>-seed<N>/        the dataset (render/dataset.py: resumable; a rerun
                                        keeps every frame whose run key and checksums match)
    results/<dataset>/<calibrator>.json  the calibration's report entry
                                        (validate/metrics/entry.py: calibration_entry), what it
                                        was made from, and a checksum over both

A result file is a cache that cannot lie: it holds ``inputs`` (the dataset's run key and the
sha256 of its manifest, dataset.json's ``files``; the calibrator's settings: its name, its
function, the calibrator it starts from and the options the benchmark gives it; the detector;
omnisynth's version and :func:`code_fingerprint`, the sha256 of the validators' and this
module's source), ``key`` (sha256 of ``inputs``) and ``checksum``, sha256 of the canonical JSON
(sorted keys, no spaces) of everything else in the file. It is reused only when it is a
regular file under :data:`RESULT_CAP_BYTES` of bounded JSON (omnisynth.core.files), its
checksum matches, its key is the one this run would write and its entry has a status; an
edited, malformed or stale file is computed again and the run says so in one line
(``BenchmarkProgress.cache_refused``), never shown. A failed calibration is a result too (its
reason is kept). Any exception of a dataset (render, detection) or of a calibrator (its run
and its report entry) becomes a failure of that dataset or calibrator with a one-line reason.

Where the work runs: with the local executor (or none) everything runs in this process, one
dataset after the other. With a :class:`~omnisynth.render.executors.RayExecutor` the frames
render on its actors and each dataset's detection and every calibration run as Ray tasks
(:func:`detect_task`, :func:`calibrate_task`), submitted as soon as the dataset is written and
collected while the next datasets render: the driver only writes files. A task gets the
dataset's bundle (dataset.json and the images its views name, the bytes the calibrators read;
not the EXRs), unpacks it in a temporary folder on its node and runs the same functions as the
local run on the same bytes, so its entries are the local run's (times aside). A task that
returns another :func:`code_fingerprint` than the driver's stops the run (its results would be
another code's).

Realism axes (suite.py's ``[realism]``): each (axis, strength, seed) is one more dataset,
``<scenario>.<axis>-<strength>-seed<N>``. A strength with spec overrides renders its own
``datasets/<name>/`` like a scenario's; a strength with an image transform reads its source
dataset's bundle (dataset.json and its PNGs), degrades every PNG (:func:`transform_image`),
unpacks it in a temporary folder and detects and calibrates there: no folder is kept, and
the transform is part of every result's inputs (``image``), so its results are keyed apart
from the untouched images'. For the realism datasets and the scenario they vary, the
detectors' statistics against the truth (found views, corner error mean and max, the mean
radial offset: :func:`detector_statistics`) go to
``results/<dataset>/detectors.json``, a result file of the same kind (inputs: run key,
manifest, detectors, image transform, code; key; checksum), computed in this process with
either executor.

``extra`` results (``--result NAME=DIR``): calibrations made elsewhere, one file per dataset,
``DIR/<dataset>.<ext>`` or the one file in ``DIR/<dataset>/``, in any format
:mod:`omnisynth.validate.models.camera_files` reads; each becomes a row NAME, judged by the same
projection difference (no poses, no uncertainty); a missing or unreadable file is a failure.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import cv2
import numpy as np

import omnisynth.validate
from omnisynth.benchmark.suite import ImageTransform, RealismItem, Scenario, Suite
from omnisynth.core.files import UnreadableFileError, load_json_capped, read_capped
from omnisynth.core.reporting import one_line
from omnisynth.core.version import __version__
from omnisynth.render.dataset import write_dataset
from omnisynth.render.dataset_folder import atomic_write_json
from omnisynth.render.dataset_format import DatasetError
from omnisynth.render.spec import parse_spec
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.dataset.load import Dataset, load_dataset
from omnisynth.validate.detection.observe import detection_workers, observe
from omnisynth.validate.detection.registry import detect_view
from omnisynth.validate.metrics.compare import projection_difference
from omnisynth.validate.metrics.entry import calibration_entry
from omnisynth.validate.metrics.model_fields import camera_fields, parameter_errors
from omnisynth.validate.models.camera_files import read_camera_file

RESULT_FORMAT = 3
"""Version of the result files' layout (part of their key). 3: inputs and a checksum."""
DETECTORS_FILE = "detectors.json"
"""The detectors' statistics of a realism dataset (or of the scenario the axes vary)."""
RESULT_CAP_BYTES = 8 << 20
"""Largest result file read back (an entry is a few KiB; a splined model's some 100 KiB)."""
BUNDLE_CAP_BYTES = 256 << 20
"""Largest file of a dataset put in a Ray task's bundle (a 4K PNG is some 30 MiB)."""


@dataclass
class BenchmarkProgress:
    """Callbacks for long work (all optional)."""

    datasets_total: Callable[[int], None] | None = None
    dataset_started: Callable[[str], None] | None = None
    frame: Callable[[str, int, int, str], None] | None = None  # dataset, done, total, status
    dataset_done: Callable[[str, str], None] | None = None  # dataset, status line
    calibration_done: Callable[[str, str, dict[str, Any], bool], None] | None = None
    cache_refused: Callable[[str, str, str], None] | None = None  # dataset, calibrator, why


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
    realism: RealismItem | None = None
    detectors: dict[str, Any] | None = None  # detector -> DetectorStats.summary(), or None


@functools.cache
def code_fingerprint() -> str:
    """sha256 of every source file of omnisynth.validate (the calibrators, the helper run by
    mrcal's Python, the comparison and the report entry) and of this module (which trims the
    entry): a result made by other code is not reused."""

    root = Path(omnisynth.validate.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes())
    digest.update(b"benchmark/runner.py\0" + Path(__file__).read_bytes())
    return digest.hexdigest()


def canonical_sha256(value: Any) -> str:
    """sha256 of ``value``'s canonical JSON (sorted keys, no spaces, NumPy scalars as floats;
    NaN and infinities as JSON's NaN/Infinity, as write_json writes them)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=float)
    return hashlib.sha256(text.encode()).hexdigest()


def calibrator_settings(name: str) -> dict[str, Any]:
    """What a calibrator's result depends on beside the data and the code: its function, the
    calibrator it starts from and the options the benchmark gives it (CalibrationInput's
    defaults)."""
    calibrator = backends.calibrators()[name]
    given = CalibrationInput([], 1, 1)
    return {"name": name,
            "function": f"{calibrator.calibrate.__module__}.{calibrator.calibrate.__qualname__}",
            "start": calibrator.start_of(given.options), "loss": given.loss,
            "loss_scale": given.loss_scale, "options": dict(given.options)}


def manifest_sha256(dataset: Dataset) -> str:
    """sha256 of the dataset's manifest (dataset.json's ``files``: every file's sha256)."""
    return canonical_sha256(dataset.raw.get("files"))


def result_inputs(dataset: Dataset, calibrator: str, detector: str,
                  image: ImageTransform | None = None) -> dict[str, Any]:
    """What a result is made from (a result of other inputs is stale); ``image``: the
    transform its images had before detection (a realism strength's), none for the
    rendered images."""
    inputs = {"format": RESULT_FORMAT, "run_key": dataset.raw.get("run_key"),
              "manifest_sha256": manifest_sha256(dataset), "detector": detector,
              "calibrator": calibrator_settings(calibrator), "omnisynth": __version__,
              "code": code_fingerprint()}
    if image is not None:
        inputs["image"] = image.record()
    return inputs


def detector_inputs(dataset: Dataset, detectors: tuple[str, ...],
                    image: ImageTransform | None = None) -> dict[str, Any]:
    """What a detectors.json is made from (as :func:`result_inputs`, the detectors in place
    of a calibrator and the suite's detector)."""
    return {"format": RESULT_FORMAT, "run_key": dataset.raw.get("run_key"),
            "manifest_sha256": manifest_sha256(dataset), "detectors": list(detectors),
            "image": None if image is None else image.record(), "omnisynth": __version__,
            "code": code_fingerprint()}


def _record(name: str, what: str, inputs: dict[str, Any], entry: dict[str, Any]
            ) -> dict[str, Any]:
    record = {"format": RESULT_FORMAT, "dataset": name, "calibrator": what,
              "inputs": inputs, "key": canonical_sha256(inputs), "entry": entry}
    record = json.loads(json.dumps(record, default=float))  # what the file will hold
    record["checksum"] = canonical_sha256(record)
    return record


def result_record(dataset: Dataset, name: str, calibrator: str, detector: str,
                  entry: dict[str, Any], image: ImageTransform | None = None
                  ) -> dict[str, Any]:
    """A result file's content: inputs, key, entry and the checksum over the rest."""
    return _record(name, calibrator, result_inputs(dataset, calibrator, detector, image),
                   entry)


def transform_image(data: bytes, transform: ImageTransform, where: str) -> bytes:
    """The PNG ``data`` degraded by ``transform`` (suite.ImageTransform: blur, then a JPEG
    round trip), as a lossless PNG of the same shape; ValueError naming ``where`` for an
    image that is not 8-bit."""
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint8:
        raise ValueError(f"{where}: realism image transforms take 8-bit PNGs, got "
                         f"{'no image' if image is None else image.dtype}")
    if transform.blur_sigma_px > 0:
        size = 2 * int(np.ceil(4 * transform.blur_sigma_px)) + 1
        image = cv2.GaussianBlur(image, (size, size), transform.blur_sigma_px,
                                 sigmaY=transform.blur_sigma_px,
                                 borderType=cv2.BORDER_REFLECT_101)
    if transform.jpeg_quality is not None:
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY,
                                                transform.jpeg_quality])
        if not ok:
            raise ValueError(f"{where}: JPEG encoding failed")
        image = cv2.imdecode(jpeg, cv2.IMREAD_UNCHANGED)
    ok, png = cv2.imencode(".png", image)
    if not ok:
        raise ValueError(f"{where}: PNG encoding failed")
    return png.tobytes()


def transformed_bundle(dataset: Dataset, transform: ImageTransform) -> dict[str, bytes]:
    """:func:`dataset_bundle` with every image but dataset.json degraded by ``transform``."""
    return {name: data if name == "dataset.json" else transform_image(data, transform, name)
            for name, data in dataset_bundle(dataset).items()}


RADIAL_MIN_PX = 1.0
"""Corners closer than this to the optical axis's image point have no radial direction and
are left out of the radial bias."""


def _checkerboard_view(view: Any, detectors: tuple[str, ...], centre: np.ndarray
                       ) -> dict[str, tuple[bool, float | None, float | None, np.ndarray]]:
    """Per detector: (found, error mean, error max, the radial components (detected - true)
    . r_hat of the found corners, px) for one checkerboard view (thread-safe)."""
    gray = cv2.imread(str(view.image), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise ValueError(f"{view.image}: missing or not an image")
    cols, rows = view.inner_corners
    out = {}
    for name in detectors:
        det = detect_view(gray, view.corners_px, cols, rows, name)
        radial = np.zeros(0)
        if det.found:
            offset = det.corners - view.corners_px
            outward = view.corners_px - centre
            r = np.linalg.norm(outward, axis=1)
            keep = np.isfinite(offset).all(axis=1) & np.isfinite(r) & (r >= RADIAL_MIN_PX)
            radial = np.sum(offset[keep] * outward[keep], axis=1) / r[keep]
        out[name] = (det.found, det.error_mean_px, det.error_max_px, radial)
    return out


def detector_statistics(dataset: Dataset, detectors: tuple[str, ...]) -> dict[str, Any]:
    """Each detector's summary against the truth, as an entry with a status (any exception
    is a failed entry).

    For checkerboards, per detector: ``found`` views of ``views``, ``error_mean_px`` (the
    mean over the found views of each view's mean |detected - true|), ``error_max_px`` (the
    largest), and ``radial_bias_px``: the mean over the found corners of (detected - true) .
    (true - c) / |true - c|, c the image of the optical axis (the true camera's projection of
    (0, 0, 1)): negative when the corners are pulled towards the centre, which a calibrator
    reads as a shorter focal length or another xi, so it does not average away as the
    error's noise does. The views are searched in threads as validate's observe does. A
    fiducial target's statistics are observe's (DetectorStats.summary: its own detector,
    no radial bias)."""
    try:
        if any(tv.inner_corners is None for tv in dataset.views):
            _, stats = observe(dataset, "truth", detectors=detectors)
            return {"status": "ok",
                    "detectors": {name: s.summary() for name, s in stats.items()}}
        centre = np.asarray(dataset.camera.project(np.array([0.0, 0.0, 1.0]))[0], float)
        workers = max(1, min(detection_workers(), len(dataset.views)))
        with ThreadPoolExecutor(workers, thread_name_prefix="omnisynth-bench-detect") as pool:
            per_view = list(pool.map(lambda v: _checkerboard_view(v, detectors, centre),
                                     dataset.views))
        summary = {}
        for name in detectors:
            rows = [view[name] for view in per_view]
            found = [r for r in rows if r[0]]
            radial = np.concatenate([r[3] for r in found]) if found else np.zeros(0)
            summary[name] = {
                "found": len(found), "views": len(rows),
                "error_mean_px": float(np.mean([r[1] for r in found])) if found else None,
                "error_max_px": float(np.max([r[2] for r in found])) if found else None,
                "radial_bias_px": float(radial.mean()) if len(radial) else None,
                "corners": int(len(radial))}
    except Exception as err:  # the realism table shows the failure, the run goes on
        return {"status": "failed", "reason": f"detection: {_reason(err)}"}
    return {"status": "ok", "detectors": summary}


def cached_entry(path: Path, inputs: dict[str, Any]
                 ) -> tuple[dict[str, Any] | None, str | None]:
    """(the entry of result file ``path`` if it may be reused, why not): (None, None) when
    there is no file; otherwise exactly one of the two is None. ``inputs``: what this run
    would make it from (result_inputs); the file's own inputs and key must be those."""
    if not path.exists() and not path.is_symlink():
        return None, None
    try:
        record = load_json_capped(path, RESULT_CAP_BYTES)
    except UnreadableFileError as err:
        return None, f"malformed ({err})"
    if not isinstance(record, dict) or not isinstance(record.get("checksum"), str):
        return None, "malformed (not a result file with a checksum)"
    body = {k: v for k, v in record.items() if k != "checksum"}
    if canonical_sha256(body) != record["checksum"]:
        return None, "edited (its checksum does not match its content)"
    key = canonical_sha256(json.loads(json.dumps(inputs, default=float)))
    if (record.get("format") != RESULT_FORMAT or record.get("key") != key
            or not isinstance(record.get("inputs"), dict)
            or canonical_sha256(record["inputs"]) != key):
        return None, "stale (made from another dataset, code or calibrator settings)"
    entry = record.get("entry")
    if not (isinstance(entry, dict) and entry.get("status") in ("ok", "failed")):
        return None, "malformed (its entry has no status)"
    return entry, None


def _reason(err: BaseException) -> str:
    return f"{type(err).__name__}: {one_line(err)}"


def _render(spec: Any, name: str, folder: Path, executor: object,
            progress: BenchmarkProgress) -> None:
    """Write (or resume) dataset ``name`` of ``spec``; a folder of other settings is a
    DatasetError saying what to do (render's own message names a flag benchmark does not
    have)."""

    def frame(done: int, total: int, status: str) -> None:
        if progress.frame:
            progress.frame(name, done, total, status)

    kwargs = {"executor": executor} if executor is not None else {}
    existed = folder.exists()
    try:
        write_dataset(spec, folder, progress=frame, **kwargs)
    except DatasetError as err:
        if existed and str(err).startswith(f"--out {folder}: holds"):
            raise DatasetError(
                f"datasets/{name} holds a dataset or files of other settings than this "
                "suite's (was the suite changed, or files added there?); delete that folder "
                "to render it again, or give another --out") from None
        raise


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


def detect(dataset: Dataset, detector: str) -> tuple[list | None, str | None]:
    """(views, None) or (None, the one-line reason detection failed)."""
    try:
        views, _ = observe(dataset, detector, detectors=())
    except Exception as err:  # one dataset's detection fails that dataset only
        return None, f"detection: {_reason(err)}"
    return views, None


def calibrate(dataset: Dataset, detection: tuple[list | None, str | None], calibrator: str
              ) -> dict[str, Any]:
    """The entry of ``calibrator`` on the detected views (a failed entry where detection
    failed), with views_observed."""
    views, failed = detection
    if failed is not None:
        return {"status": "failed", "reason": failed, "views_observed": 0}
    entry = _entry(calibrator, views, dataset, dataset.camera.width, dataset.camera.height)
    entry["views_observed"] = len(views)
    return entry


# ---------------------------------------------------------------------------------------------
# Ray tasks: the same functions on a dataset's bundle
# ---------------------------------------------------------------------------------------------


def dataset_bundle(dataset: Dataset) -> dict[str, bytes]:
    """dataset.json and every image its views name, by path in the folder (bounded reads;
    a name that leaves the folder is left out, and loading or detection then fails on it)."""
    root = dataset.root
    names = {"dataset.json"} | {str(PurePosixPath(f["image"])) for f in dataset.raw["frames"]
                                if isinstance(f, dict) and isinstance(f.get("image"), str)}
    bundle = {}
    for name in sorted(names):
        path = PurePosixPath(name)
        if path.is_absolute() or ".." in path.parts:
            continue
        bundle[name] = read_capped(root / name, BUNDLE_CAP_BYTES)
    return bundle


@contextlib.contextmanager
def unpacked(bundle: dict[str, bytes]) -> Iterator[Dataset]:
    """The dataset of ``bundle``, written into a temporary folder for the duration."""
    with tempfile.TemporaryDirectory(prefix="omnisynth-bench-") as folder:
        root = Path(folder)
        for name, data in bundle.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(data)
        yield load_dataset(root)


def detect_task(bundle: dict[str, bytes], detector: str
                ) -> tuple[str, tuple[list | None, str | None]]:
    """A Ray task: (code_fingerprint(), detect(...)) on the bundle's dataset."""
    try:
        with unpacked(bundle) as dataset:
            return code_fingerprint(), detect(dataset, detector)
    except Exception as err:
        return code_fingerprint(), (None, f"detection: {_reason(err)}")


def calibrate_task(bundle: dict[str, bytes],
                   detected: tuple[str, tuple[list | None, str | None]], calibrator: str
                   ) -> tuple[str, dict[str, Any]]:
    """A Ray task: (code_fingerprint(), calibrate(...)) on the bundle's dataset."""
    with unpacked(bundle) as dataset:
        return code_fingerprint(), calibrate(dataset, detected[1], calibrator)


@dataclass
class _Job:
    """One dataset's calibrations to do, and where their results go."""

    outcome: DatasetOutcome
    dataset: Dataset
    todo: list[str]
    finish: Callable[[_Job, str, dict[str, Any]], None]
    left: set[str] = field(default_factory=set)
    image: ImageTransform | None = None


class _LocalWork:
    """Detection and calibrations in this process, at once."""

    def submit(self, job: _Job, detector: str) -> None:
        """Detect, then run every calibrator of the job, finishing each."""
        detection = detect(job.dataset, detector)
        job.outcome.views_observed = len(detection[0] or [])
        if detection[1] is not None:
            job.outcome.status, job.outcome.reason = "failed", detection[1]
        for calibrator in job.todo:
            job.finish(job, calibrator, calibrate(job.dataset, detection, calibrator))

    def poll(self) -> None:
        """Nothing runs in the background."""

    def drain(self) -> None:
        """Nothing runs in the background."""

    def cancel(self) -> None:
        """Nothing runs in the background."""


class _RayWork:
    """Detection and calibrations as Ray tasks (see the module docstring)."""

    def __init__(self, ray: Any) -> None:
        self.ray = ray
        self.detect = ray.remote(num_cpus=1)(detect_task)
        self.calibrate = ray.remote(num_cpus=1)(calibrate_task)
        self.running: dict[Any, tuple[_Job, str, Any]] = {}  # ref -> (job, calibrator, det)
        self.driver = code_fingerprint()

    def submit(self, job: _Job, detector: str) -> None:
        """Put the bundle, submit detection and the calibrations that wait for it."""
        bundle = self.ray.put(dataset_bundle(job.dataset))
        detected = self.detect.remote(bundle, detector)
        for calibrator in job.todo:
            ref = self.calibrate.remote(bundle, detected, calibrator)
            self.running[ref] = (job, calibrator, detected)

    def _collect(self, ref: Any) -> None:
        from omnisynth.render.executors import ExecutorError

        job, calibrator, detected = self.running.pop(ref)
        try:
            code, entry = self.ray.get(ref)
        except Exception as err:  # a task or its worker that died: that calibration fails
            code, entry = self.driver, {"status": "failed", "views_observed": 0,
                                        "reason": f"ray task: {_reason(err)}"}
        if code != self.driver:
            raise ExecutorError("--executor ray: a worker's omnisynth code differs from the "
                                "driver's; its results would not be this run's: install the "
                                "same version there")
        if str(entry.get("reason") or "").startswith("detection: "):
            job.outcome.status, job.outcome.reason = "failed", entry["reason"]
        job.outcome.views_observed = entry.get("views_observed")
        job.finish(job, calibrator, entry)

    def poll(self) -> None:
        """Collect every task that has finished."""
        while self.running:
            ready, _ = self.ray.wait(list(self.running), num_returns=1, timeout=0)
            if not ready:
                return
            self._collect(ready[0])

    def drain(self) -> None:
        """Wait for every task, collecting each as it finishes."""
        while self.running:
            ready, _ = self.ray.wait(list(self.running), num_returns=1)
            self._collect(ready[0])

    def cancel(self) -> None:
        """Cancel what still runs (after an error or Ctrl-C)."""
        for ref in self.running:
            with contextlib.suppress(Exception):
                self.ray.cancel(ref, force=True)
        self.running.clear()


def _is_ray(executor: object) -> bool:
    from omnisynth.render.executors import RayExecutor

    return isinstance(executor, RayExecutor)


def run_suite(suite: Suite, out: Path, executor: object = None,
              progress: BenchmarkProgress | None = None
              ) -> tuple[list[DatasetOutcome], dict[str, dict[str, dict[str, Any]]]]:
    """Render, detect and calibrate every dataset of ``suite`` under ``out``; returns the
    datasets and ``results[dataset][calibrator]`` (report entries)."""

    progress = progress or BenchmarkProgress()
    if _is_ray(executor):
        with executor.session() as ray:
            return _run_suite(suite, out, executor, progress, _RayWork(ray))
    return _run_suite(suite, out, executor, progress, _LocalWork())


@dataclass(frozen=True)
class _Planned:
    """One dataset of the run: a scenario's, or a realism item's."""

    name: str
    scenario: Scenario
    seed: int
    realism: RealismItem | None = None


def _plan(suite: Suite) -> list[_Planned]:
    """The scenarios' datasets, then the realism datasets (whose sources come first)."""
    plan = [_Planned(suite.dataset_name(s, seed), s, seed)
            for s in suite.scenarios for seed in suite.seeds]
    if suite.realism is not None:
        around = suite.scenario(suite.realism.scenario)
        plan += [_Planned(item.name, around, item.seed, item)
                 for item in suite.realism_items()]
    return plan


def _statistics_wanted(suite: Suite) -> set[str]:
    """The datasets whose detectors' statistics the realism table needs."""
    if suite.realism is None:
        return set()
    around = suite.scenario(suite.realism.scenario)
    return ({suite.dataset_name(around, seed) for seed in suite.seeds}
            | {item.name for item in suite.realism_items()})


def _detector_stats(suite: Suite, out: Path, name: str, dataset: Dataset,
                    image: ImageTransform | None, progress: BenchmarkProgress
                    ) -> dict[str, Any]:
    """The detectors.json entry of ``name``: reused while its key holds, else computed and
    written."""
    path = out / "results" / name / DETECTORS_FILE
    inputs = detector_inputs(dataset, suite.realism.detectors, image)
    entry, why = cached_entry(path, inputs)
    if entry is not None:
        return entry
    if why is not None and progress.cache_refused:
        progress.cache_refused(name, DETECTORS_FILE[:-5], why)
    if path.is_symlink():
        path.unlink()
    entry = detector_statistics(dataset, suite.realism.detectors)
    atomic_write_json(path, _record(name, DETECTORS_FILE[:-5], inputs, entry))
    return entry


def _run_suite(suite: Suite, out: Path, executor: object, progress: BenchmarkProgress,
               work: _LocalWork | _RayWork
               ) -> tuple[list[DatasetOutcome], dict[str, dict[str, dict[str, Any]]]]:
    plan = _plan(suite)
    wanted = _statistics_wanted(suite)
    if progress.datasets_total:
        progress.datasets_total(len(plan))
    outcomes: list[DatasetOutcome] = []
    by_name: dict[str, DatasetOutcome] = {}
    results: dict[str, dict[str, dict[str, Any]]] = {}

    def done(outcome: DatasetOutcome) -> None:
        if progress.dataset_done:
            progress.dataset_done(outcome.name, outcome.status if outcome.status == "ok"
                                  else f"failed ({outcome.reason})")

    def finish(job: _Job, calibrator: str, entry: dict[str, Any]) -> None:
        name = job.outcome.name
        atomic_write_json(out / "results" / name / f"{calibrator}.json",
                          result_record(job.dataset, name, calibrator, suite.detector, entry,
                                        job.image))
        results[name][calibrator] = entry
        if progress.calibration_done:
            progress.calibration_done(name, calibrator, entry, False)
        job.left.discard(calibrator)
        if not job.left:
            done(job.outcome)

    def fail(outcome: DatasetOutcome, reason: str) -> None:
        outcome.status, outcome.reason = "failed", reason
        for calibrator in suite.calibrators:
            results[outcome.name][calibrator] = {"status": "failed", "reason": reason}
        done(outcome)
        work.poll()

    def load(item: _Planned, folder: Path) -> Dataset:
        """Render (or reuse) the dataset of ``item`` and load it."""
        realism = item.realism
        if realism is None:
            spec = suite.spec(item.scenario, item.seed)
        elif realism.source == item.name:
            spec = parse_spec(suite.realism_spec_table(realism))
        else:
            source = by_name.get(realism.source)
            if source is None or source.status != "ok":
                raise DatasetError(f"its source dataset {realism.source} failed")
            return load_dataset(source.path)
        _render(spec, item.name, folder, executor, progress)
        return load_dataset(folder)

    try:
        for item in plan:
            name = item.name
            image = item.realism.strength.image if item.realism is not None else None
            folder = out / "datasets" / (item.realism.source if item.realism else name)
            outcome = DatasetOutcome(name, item.scenario, item.seed, folder, "ok",
                                     realism=item.realism)
            outcomes.append(outcome)
            by_name[name] = outcome
            results[name] = {}
            if progress.dataset_started:
                progress.dataset_started(name)
            start = time.perf_counter()
            try:
                dataset = load(item, folder)
                bundle = transformed_bundle(dataset, image) if image is not None else None
            except Exception as err:  # one dataset's failure fails its calibrations, no more
                fail(outcome, f"dataset: {_reason(err)}")
                continue
            outcome.seconds_render = time.perf_counter() - start
            with unpacked(bundle) if bundle is not None else contextlib.nullcontext(
                    dataset) as dataset:
                result_dir = out / "results" / name
                result_dir.mkdir(parents=True, exist_ok=True)
                if name in wanted:
                    outcome.detectors = _detector_stats(suite, out, name, dataset, image,
                                                        progress)
                todo = []
                for calibrator in suite.calibrators:
                    path = result_dir / f"{calibrator}.json"
                    inputs = result_inputs(dataset, calibrator, suite.detector, image)
                    entry, why = cached_entry(path, inputs)
                    if entry is not None:
                        results[name][calibrator] = entry
                        if progress.calibration_done:
                            progress.calibration_done(name, calibrator, entry, True)
                        continue
                    if why is not None and progress.cache_refused:
                        progress.cache_refused(name, calibrator, why)
                    if path.is_symlink():
                        path.unlink()  # never written through; a regular file is replaced
                    todo.append(calibrator)
                if not todo:
                    done(outcome)
                else:
                    work.submit(_Job(outcome, dataset, todo, finish, set(todo), image),
                                suite.detector)
            work.poll()
        work.drain()
    finally:
        work.cancel()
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
