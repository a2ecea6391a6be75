"""Render a spec into a dataset folder: EXR layers, PNG images and exact ground truth.

The folder's layout and records are render/dataset_format.py's; this module is the order of
the writes. Every file is written to a temporary name and renamed (render/dataset_folder.py),
and a frame's JSON is written only after its images, so an interrupted run never leaves a frame
that looks complete. Running the same command again skips frames whose JSON matches the run's
key and whose files match their checksums; the dataset card (README.md, contact_sheet.png:
render/dataset_card.py) is written when every frame is done, and ``dataset.json``, which lists
the card's sha256 with every frame's, last.
"""

from __future__ import annotations

import errno
import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from omnisynth.core import interrupts, locking
from omnisynth.core.reporting import OutputFolderError
from omnisynth.render.dataset_card import card_files
from omnisynth.render.dataset_folder import (
    atomic_write_bytes,
    atomic_write_json,
    check_folder_is_ours,
    complete_frame,
    open_folder,
    remove_empty_skeleton,
    remove_imu_files,
    remove_stale_frames,
    sha256_file,
)
from omnisynth.render.dataset_format import (
    IMU_FOLDER,
    DatasetError,
    dataset_record,
    frame_motion,
    frame_paths,
    frame_record,
    imu_files,
    imu_record,
    run_key,
    software_versions,
)
from omnisynth.render.executors import Executor, LocalExecutor
from omnisynth.render.mitsuba_file import scene_file_objects
from omnisynth.render.preflight import (
    check_memory,
    check_variant,
    disk_full_message,
    frame_bytes_estimate,
)
from omnisynth.render.scene import Frame, build_frames
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import DatasetSpec


def store_frame(out: Path, frame: Frame, files: dict[str, bytes], key: str,
                motion: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write one frame's EXR, its PNG and (last) its sidecar from their bytes
    (render.encode.encode_frame, wherever the frame was rendered); returns the entry.
    ``motion``: the rig's velocity and angular velocity at the frame (a spline sequence's:
    render.dataset_format.frame_motion), added to the entry."""
    record = frame_record(frame, json.loads(files["record"]) if "record" in files else None)
    record.update(motion or {})
    atomic_write_bytes(out / record["exr"], files["exr"], suffix=".tmp.exr")
    atomic_write_bytes(out / record["image"], files["png"])
    record["sha256"] = {record["image"]: hashlib.sha256(files["png"]).hexdigest(),
                        record["exr"]: hashlib.sha256(files["exr"]).hexdigest()}
    record["run_key"] = key
    atomic_write_json(out / frame_paths(frame.folder, frame.id)["sidecar"], record)
    return record



def write_dataset(spec: DatasetSpec, out: Path, frame_limit: int | None = None,
                  overwrite: bool = False,
                  progress: Callable[[int, int, str], None] | None = None,
                  extra: dict[str, Any] | None = None, dry_run: bool = False,
                  executor: Executor | None = None) -> dict[str, Any]:
    """Render ``spec`` into ``out`` (resumable) and return the dataset.json content.

    ``dry_run`` stops after every check (spec, truth, memory, variant, and ``out`` when it
    exists: not locked, ours) and writes nothing; it returns ``{"frames": N, "complete": M,
    "run_key": ...}`` where M frames would be kept as already complete.

    Before any file is touched: the frames' truth is computed, the memory a frame needs is
    checked and the variant is set. Then ``out`` is locked (one writer at a time), checked to
    hold nothing but this run's dataset (``overwrite`` lifts that and removes every stale
    frame), and cleared of temporary files a killed run left. Frames whose sidecar has this
    run's key and whose files match their sha256 are kept; a finished ``dataset.json`` stays
    until its replacement is complete. ``progress(done, total, status)`` is called once with
    done = 0 (status "started") when the checks are over, then after each frame (status:
    rendered/skipped); ``extra`` entries are added to dataset.json (a
    navigation memory's key images, say). A run that made ``out`` and fails before its first
    frame (a Ray cluster that cannot be reached, say) removes it again: no empty skeleton.

    ``executor`` renders the frames that are not complete (render.executors: ``LocalExecutor``
    by default, ``RayExecutor`` on a cluster); whichever renders them, this process writes
    every file, so the guarantees above are the same and so are the bytes. Complete frames are
    reported (skipped) first, then the others as they are written.
    """
    frames = build_frames(spec)
    cameras = tuple(m.name for m in spec.frame_cameras)
    poses = [f.T_world_rig for f in frames if f.camera == cameras[0]]  # for the run key
    if frame_limit is not None:
        if frame_limit < 1:
            raise SpecError(f"--frames: must be an integer >= 1, got {frame_limit}")
        frames = frames[:frame_limit * len(cameras)]  # --frames counts poses (rig frames)
    for member in spec.frame_cameras:
        check_memory(member.camera.width, member.camera.height)
    check_variant(spec.render.variant)
    executor = executor or LocalExecutor()
    executor.check()
    with interrupts.native_section():
        versions = software_versions()
        if spec.scene.mitsuba is not None:  # a scene file Mitsuba cannot load is bad input
            scene_file_objects(spec)
    key = run_key(spec, versions, poses)
    out = Path(out)
    if dry_run:
        return _dry_run(out, frames, key, overwrite, cameras)
    fresh = not (out.exists() or out.is_symlink())
    took = open_folder(out, key, overwrite, cameras)
    try:
        if overwrite:
            remove_stale_frames(out, key, {f.key for f in frames}, cameras)
            if spec.imu is None:
                remove_imu_files(out)
        records = _write_frames(out, spec, frames, key, progress, executor)
        dataset = dataset_record(spec, records, versions, key,
                                 {"executor": executor.describe(), **(extra or {})})
        name = "the IMU's files"
        try:
            if spec.imu is not None:
                dataset["imu"] = _write_imu(out, spec)
                dataset["files"].update(dataset["imu"]["sha256"])
            name = "the dataset card"
            dataset["files"].update(_write_card(out, spec, dataset))
            name = "dataset.json"
            atomic_write_json(out / "dataset.json", dataset)
        except OSError as err:
            if err.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            raise DatasetError(disk_full_message(out, name, 0.0, 0)) from None
    except BaseException:
        if fresh:  # a check that failed before the first frame leaves no empty skeleton
            remove_empty_skeleton(out, cameras)
        raise
    finally:
        if took:
            locking.release(out)
    return dataset


def _write_imu(out: Path, spec: DatasetSpec) -> dict[str, Any]:
    """Write ``imu0/data.csv`` and ``imu0/truth.csv`` (render.dataset_format.imu_files;
    atomically, and files already there with the same bytes are left alone, as the card's);
    returns dataset.json's ``imu`` entry."""
    files, span = imu_files(spec)
    digests = {}
    (out / IMU_FOLDER).mkdir(exist_ok=True)
    for name, data in files.items():
        path = out / name
        digests[name] = hashlib.sha256(data).hexdigest()
        if not (path.is_file() and not path.is_symlink() and sha256_file(path) == digests[name]):
            atomic_write_bytes(path, data)
    return imu_record(spec, digests, span)


def _write_card(out: Path, spec: DatasetSpec, dataset: dict[str, Any]) -> dict[str, str]:
    """Write the dataset card's files (atomically; one already there with the same bytes is
    left alone, so a no-op rerun rewrites nothing but dataset.json); their sha256 by name."""
    digests = {}
    for name, data in card_files(out, dataset, spec.spec_file).items():
        path = out / name
        digests[name] = hashlib.sha256(data).hexdigest()
        if not (path.is_file() and sha256_file(path) == digests[name]):
            atomic_write_bytes(path, data)
    return digests


def _dry_run(out: Path, frames: list[Frame], key: str, overwrite: bool,
             cameras: tuple[str, ...]) -> dict[str, Any]:
    """What write_dataset would do, after the checks it makes of an existing ``out``."""
    complete = 0
    if out.exists():
        if not out.is_dir():
            raise OutputFolderError(f"--out {out}: not a folder")
        if locking.is_locked(out):
            raise locking.FolderLockedError(locking.locked_message(out))
        check_folder_is_ours(out, key, overwrite, cameras)
        complete = sum(complete_frame(out, f.key, key) is not None for f in frames)
    return {"frames": len(frames), "complete": complete, "run_key": key}


def _write_frames(out: Path, spec: DatasetSpec, frames: list[Frame], key: str,
                  progress: Callable[[int, int, str], None] | None, executor: Executor
                  ) -> list[dict[str, Any]]:
    """Render the frames that are not complete yet; the entries of all of them, in order."""
    entries: dict[str, dict[str, Any]] = {}
    todo: list[Frame] = []
    if progress:
        progress(0, len(frames), "started")
    for frame in frames:
        entry = complete_frame(out, frame.key, key)
        if entry is None:
            todo.append(frame)
            continue
        entries[frame.key] = entry
        if progress:
            progress(len(entries), len(frames), "skipped")
    for frame in todo:  # a sidecar exists only beside the files it names
        (out / frame_paths(frame.folder, frame.id)["sidecar"]).unlink(missing_ok=True)

    motion = frame_motion(spec)

    def store(frame: Frame, files: dict[str, bytes]) -> None:
        try:
            entries[frame.key] = store_frame(out, frame, files, key,
                                             motion.get(frame.timestamp_ns))
        except OSError as err:
            if err.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            done = [entries[f.key] for f in frames if f.key in entries]
            raise DatasetError(disk_full_message(
                out, f"frame {frame.key}",
                frame_bytes_estimate(frame.camera_model or spec.camera, done, out),
                len(frames) - len(entries))) from None
        if progress:
            progress(len(entries), len(frames), "rendered")

    executor.run(spec, todo, store)
    return [entries[f.key] for f in frames]
