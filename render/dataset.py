"""Render a spec into a dataset folder: EXR layers, PNG images and exact ground truth.

Layout of a dataset folder::

    dataset.json          camera (OpenCV and Kalibr forms), frames with poses and target truth,
                          spec, seed, software versions, sha256 of every file; written last
    images/NNNN.png       8-bit image after the camera response (render.response)
    exr/NNNN.exr          linear layers: R, G, B (radiance, box-filtered, ``spp`` samples);
                          distance (metres along the ray from the projection centre),
                          position.X/Y/Z (world, metres), normal.X/Y/Z (world, shading normal),
                          valid (1 inside the model's valid region, else 0). The geometry layers
                          are the hit of the ray through each pixel's centre (one sample);
                          0 where the ray hits nothing or the pixel is invalid.
    frames/NNNN.json      the frame's entry with its files' sha256, written after both files

Every file is written to a temporary name and renamed, and a frame's JSON is written only
after its images, so an interrupted run never leaves a frame that looks complete. Running the
same command again skips frames whose JSON matches the run's key and whose files match their
checksums; ``dataset.json`` appears only when every frame is done.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import os
import platform
import re
import shutil
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth import __version__
from omnisynth.core import faults, interrupts, locking
from omnisynth.core.reporting import OutputFolderError, prepare_output_folder
from omnisynth.render.allocator import retain_freed_memory
from omnisynth.render.cameras import CameraParameterError, UnifiedCamera
from omnisynth.render.encode import EXR_CHANNELS, INTERLEAVED_RGB
from omnisynth.render.executors import Executor, LocalExecutor
from omnisynth.render.geometry_pass import geometry_arrays, schedule_geometry
from omnisynth.render.scene import (
    Frame,
    build_frames,
    motion_records,
    omnidir_sensor_dict,
    scene_dict,
)
from omnisynth.render.spec import (
    MAX_SPP,
    VARIANTS,
    DatasetSpec,
    SpecError,
    check_camera_usable,
)

FORMAT_VERSION = 1
__all__ = ["EXR_CHANNELS", "FORMAT_VERSION", "DatasetError", "FrameRenderer", "write_dataset"]


class DatasetError(RuntimeError):
    """The dataset cannot be written (folder, resume conflict); the message says why."""


@dataclasses.dataclass(frozen=True)
class Overrides:
    """Command-line overrides of a spec (None keeps the spec's value)."""

    frames: int | None = None
    spp: int | None = None
    seed: int | None = None
    resolution: tuple[int, int] | None = None
    variant: str | None = None


def apply_overrides(spec: DatasetSpec, o: Overrides) -> DatasetSpec:
    """The spec with the command line's values; a resolution scales the intrinsics."""
    render = spec.render
    if o.spp is not None:
        if not 1 <= o.spp <= MAX_SPP:
            raise SpecError(f"--spp: must be an integer in [1, {MAX_SPP}], got {o.spp}")
        render = dataclasses.replace(render, spp=o.spp)
    if o.variant is not None:
        if o.variant not in VARIANTS:
            raise SpecError(f"--variant: must be one of {', '.join(VARIANTS)}, got {o.variant!r}")
        render = dataclasses.replace(render, variant=o.variant)
    camera = spec.camera
    if o.resolution is not None:
        w, h = o.resolution
        if w < 1 or h < 1:
            raise SpecError(f"--resolution: width and height must be >= 1, got {w}x{h}")
        try:
            camera = camera.scaled(w, h)
        except CameraParameterError as err:
            raise SpecError(f"--resolution: {err}") from None
        check_camera_usable(camera, where=f"--resolution {w}x{h}")
    seed = spec.seed if o.seed is None else o.seed
    if seed < 0:
        raise SpecError(f"--seed: must be >= 0, got {seed}")
    return dataclasses.replace(spec, render=render, camera=camera, seed=seed)


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def temporary_name(path: Path, suffix: str = ".tmp") -> Path:
    """The hidden temporary file a write of ``path`` goes through (``.NAME.PID.tmp``)."""
    return path.with_name(f".{path.name}.{os.getpid()}{suffix}")


def atomic_write_bytes(path: Path, data: bytes, suffix: str = ".tmp") -> None:
    """Write ``data`` to ``path`` through a temporary file (``suffix``) and a rename (never
    half-written)."""
    tmp = temporary_name(path, suffix)
    try:
        faults.checkpoint(f"write {tmp.name}")
        tmp.write_bytes(data)
        faults.checkpoint(f"rename {tmp.name} -> {path.name}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON through :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


# ---------------------------------------------------------------------------------------------
# the folder: ours, locked, clean
# ---------------------------------------------------------------------------------------------

SUBFOLDERS = ("images", "exr", "frames")
_OURS_AT_TOP = {"dataset.json", *SUBFOLDERS, "report", "motion", locking.LOCK_NAME}
_FRAME_FILE = re.compile(r"^\d{4,}\.(png|exr|json)$")
_TEMPORARY = re.compile(r"^\..+\.\d+\.tmp(\.exr)?$|^\.write-test-\d+$")


def _foreign_entries(out: Path) -> list[str]:
    """Names in ``out`` that omnisynth's dataset writer does not make."""
    foreign = []
    for entry in sorted(out.iterdir()):
        if _TEMPORARY.match(entry.name):
            continue
        if entry.name not in _OURS_AT_TOP:
            foreign.append(entry.name)
        elif entry.name in SUBFOLDERS:
            if not entry.is_dir():
                foreign.append(entry.name)
                continue
            foreign += [f"{entry.name}/{f.name}" for f in sorted(entry.iterdir())
                        if not (_FRAME_FILE.match(f.name) or _TEMPORARY.match(f.name))]
    return foreign


def _finished_key(out: Path) -> tuple[bool, str | None]:
    """(is there a dataset.json of ours, its run key); a foreign file raises DatasetError."""
    path = out / "dataset.json"
    if not path.exists():
        return False, None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        data = None
    if not isinstance(data, dict) or data.get("format") != "omnisynth-dataset":
        raise DatasetError(f"--out {out}: its dataset.json is not an omnisynth dataset; choose "
                           "another folder or pass --overwrite to replace it")
    return True, data.get("run_key")


def _sidecar_key(sidecar: Path) -> str | None:
    try:
        entry = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return None
    return entry.get("run_key") if isinstance(entry, dict) else None


def check_folder_is_ours(out: Path, key: str, overwrite: bool) -> None:
    """Refuse, unless ``overwrite``, a folder holding anything but this run's dataset: files
    omnisynth did not write, a finished dataset of other settings, frames of another run."""
    if overwrite:
        return
    foreign = _foreign_entries(out)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3
                                          else "")
        raise DatasetError(f"--out {out}: holds files omnisynth did not write ({shown}); "
                           "choose an empty or new folder, or pass --overwrite")
    finished, other = _finished_key(out)
    if finished and other != key:
        raise DatasetError(f"--out {out}: holds a finished dataset of a different spec or "
                           "settings (dataset.json); choose another folder or pass --overwrite "
                           "to replace it")
    for sidecar in sorted((out / "frames").glob("*.json")) if (out / "frames").is_dir() else []:
        if _sidecar_key(sidecar) != key:
            raise DatasetError(
                f"--out {out}: holds frames of a different spec or settings "
                f"(frames/{sidecar.name}); choose another folder or pass --overwrite to "
                "replace them")


def remove_temporary_files(out: Path) -> int:
    """Delete temporary files a killed writer left (the folder is locked: none is live)."""
    removed = 0
    for folder in (out, *(out / s for s in SUBFOLDERS)):
        if folder.is_dir():
            for f in folder.iterdir():
                if _TEMPORARY.match(f.name) and f.is_file():
                    f.unlink(missing_ok=True)
                    removed += 1
    return removed


def remove_stale_frames(out: Path, key: str, frame_ids: set[str]) -> int:
    """For ``--overwrite``: delete dataset.json unless it is this run's, and every frame file
    that is not a frame of this run (other key, or beyond this run's frames)."""
    finished = out / "dataset.json"
    if finished.exists():
        try:
            same = json.loads(finished.read_text()).get("run_key") == key
        except (OSError, ValueError, AttributeError):
            same = False
        if not same:
            finished.unlink()
    removed = 0
    for sub in SUBFOLDERS:
        for f in sorted((out / sub).iterdir()):
            if not _FRAME_FILE.match(f.name):
                continue
            frame_id = f.name.split(".")[0]
            sidecar = out / "frames" / f"{frame_id}.json"
            if frame_id not in frame_ids or _sidecar_key(sidecar) != key:
                f.unlink(missing_ok=True)
                removed += 1
    return removed


def _open_folder(out: Path, key: str, overwrite: bool) -> bool:
    """Create ``out``, take its lock, check it is ours, make the subfolders and remove stale
    temporary files; True if this call took the lock (and must release it)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        took = locking.acquire(out)
    except locking.FolderLockedError:
        raise
    except OSError as err:
        raise OutputFolderError(f"--out {out}: cannot write there ({err.strerror})") from None
    try:
        check_folder_is_ours(out, key, overwrite)
        prepare_output_folder(out, subfolders=SUBFOLDERS)
        remove_temporary_files(out)
    except BaseException:
        if took:
            locking.release(out)
        raise
    return took


# ---------------------------------------------------------------------------------------------
# ground truth
# ---------------------------------------------------------------------------------------------


def camera_record(camera: UnifiedCamera) -> dict[str, Any]:
    """The ``camera`` entry of dataset.json (OpenCV form, parameters by name, Kalibr form)."""
    record: dict[str, Any] = {
        "model": UnifiedCamera.MODEL, "width": camera.width, "height": camera.height,
        "K": camera.K.tolist(), "D": camera.D.tolist(), "xi": camera.xi,
        "parameters": camera.to_dict(),
        "pixel_convention": "OpenCV: (0, 0) is the centre of the top-left pixel",
        "frame_convention": "OpenCV: x right, y down, z forward; metres",
    }
    record["kalibr"] = camera.to_kalibr() if camera.s == 0.0 else None
    return record


def frame_record(frame: Frame) -> dict[str, Any]:
    """A frame's entry in dataset.json (and its sidecar); ``timestamp_ns`` for a sequence."""
    stamp = {} if frame.timestamp_ns is None else {"timestamp_ns": frame.timestamp_ns}
    return {
        "id": frame.id,
        **stamp,
        "image": f"images/{frame.id}.png",
        "exr": f"exr/{frame.id}.exr",
        "T_cam_world": frame.T_cam_world.tolist(),
        "T_world_cam": frame.T_world_cam.tolist(),
        "targets": [
            {"id": t.id, "T_cam_target": t.T_cam_target.tolist(),
             "object_points": t.object_points.tolist(),
             "corners_px": [[None, None] if not ok else p.tolist()
                            for p, ok in zip(t.corners_px, t.corners_valid, strict=True)],
             "corners_valid": t.corners_valid.tolist()}
            for t in frame.targets
        ],
    }


def software_versions() -> dict[str, str]:
    import drjit
    import mitsuba

    return {"python": platform.python_version(), "numpy": np.__version__,
            "mitsuba": mitsuba.__version__, "drjit": drjit.__version__, "opencv": cv2.__version__,
            "omnisynth": __version__, "omnisynth_format": str(FORMAT_VERSION)}


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


POSE_KEY_DECIMALS = 6
"""Poses enter the run key rounded to 1e-6 (m, and rotation-matrix entries): finer than any
change of route or height that matters, coarse enough that another machine's last-bit
differences in sin/cos (about 1e-16) flip a rounding with a chance of about 1e-10 per value,
so a dataset written on one machine keeps its key on another."""


def run_key(spec: DatasetSpec, versions: dict[str, str],
            poses: list[np.ndarray] | None = None) -> str:
    """Hash of everything that determines a frame: the whole spec as written, the effective
    settings after command-line overrides (camera, render, seed), every frame's pose (so that a
    navigation memory's key changes with its route and camera height, which only the poses
    carry), the sha256 of the files the spec names (a Mitsuba scene, a trajectory; only when
    it names some, so older keys stay) and the software versions that make the pixels.
    ``poses``: every frame's T_world_cam where the caller has them (``frame_poses(spec)``)."""
    from omnisynth.render.scene import frame_poses

    if poses is None:
        poses = frame_poses(spec)
    payload = {"spec": _json_safe(spec.source), "camera": spec.camera.to_dict(),
               "render": dataclasses.asdict(spec.render), "seed": spec.seed,
               "poses": [np.round(p, POSE_KEY_DECIMALS).tolist() for p in poses],
               "versions": versions}
    if spec.inputs:
        payload["inputs"] = {name: entry["sha256"] for name, entry in spec.inputs.items()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# resources: memory and disk
# ---------------------------------------------------------------------------------------------

BYTES_PER_PIXEL = 280
"""Peak memory a frame needs per pixel while rendering in one thread, bytes. Measured here
(llvm_ad_rgb, scenes/orifl190_calib.toml, peak RSS less that at 640x480): 225 B/px at
2048x2048 with 1 and with 32 spp (the same: Dr.Jit keeps the path state of a sample in
registers, not per sample in memory); 280 leaves 25 % for other scenes."""

PIPELINE_BYTES_PER_PIXEL = 390
"""The same with the writer thread (up to three frames in flight: one rendering, one queued,
one encoded): measured 310 B/px at 4096x4096 (5.3 GB peak); 390 leaves 25 %. Where that does
not fit the free memory the local executor writes in the rendering thread instead (the bytes
are the same either way)."""

BASE_MEMORY = 400 * 2**20
"""Memory a render needs besides its pixels (Mitsuba, Dr.Jit and the LLVM JIT): measured peak
RSS 192 MB at 640x480, rounded up to cover other variants."""


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where there is no such file)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def fits_pipelined(width: int, height: int) -> bool:
    """Whether a W x H frame fits the free memory with the writer thread (three in flight)."""
    free = available_memory()
    return free is None or BASE_MEMORY + PIPELINE_BYTES_PER_PIXEL * width * height <= free


def check_memory(width: int, height: int, where: str = "camera.width x camera.height") -> None:
    """DatasetError before allocating when a W x H frame cannot fit the free memory."""
    need = BASE_MEMORY + BYTES_PER_PIXEL * width * height
    free = available_memory()
    if free is not None and need > free:
        raise DatasetError(
            f"{where}: a {width}x{height} frame needs about {need / 2**30:.1f} GiB of memory to "
            f"render, {free / 2**30:.1f} GiB is available; choose a smaller resolution")


def disk_full_message(out: Path, name: str, frame_bytes: float, remaining: int) -> str:
    """The one line for ENOSPC: what was being written and how much space the rest needs."""
    free = shutil.disk_usage(out).free
    need = frame_bytes * remaining
    return (f"--out {out}: disk full while writing {name}; the {remaining} remaining frame(s) "
            f"need about {need / 2**20:.0f} MiB ({frame_bytes / 2**20:.1f} MiB a frame), "
            f"{free / 2**20:.0f} MiB is free; free space and run the same command again "
            "(finished frames are kept)")


def _frame_bytes_estimate(camera: UnifiedCamera, records: list[dict[str, Any]], out: Path
                          ) -> float:
    """Bytes of one frame's files: the mean of the frames written so far, else uncompressed
    EXR layers (4 bytes x 11 channels) plus an uncompressed PNG (3 bytes) per pixel."""
    sizes = []
    for r in records[-5:]:
        try:
            sizes.append(sum((out / n).stat().st_size for n in (r["image"], r["exr"])))
        except OSError:
            pass
    return float(np.mean(sizes)) if sizes else camera.width * camera.height * (
        4 * len(EXR_CHANNELS) + 3)


def cuda_available() -> bool:
    """Whether Dr.Jit can use a CUDA device here (a GPU, its driver and libcuda)."""
    import drjit as dr

    try:
        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # an old or broken driver: no usable GPU
        return False


def check_variant(variant: str) -> None:
    """DatasetError unless Mitsuba offers ``variant`` here and it can be set (a CUDA variant
    needs a GPU and driver); imports Mitsuba."""
    with interrupts.native_section():
        import mitsuba as mi

        if variant not in mi.variants():
            raise DatasetError(f"render.variant: {variant!r} is not available in this Mitsuba "
                               f"build; available: {', '.join(mi.variants())}")
        if variant.startswith("cuda_") and not cuda_available():
            raise DatasetError(
                f"render.variant: {variant!r} needs an NVIDIA GPU with a CUDA driver, and "
                "none is available here (Dr.Jit finds no CUDA device); use 'llvm_ad_rgb' "
                "(the CPU, the default)")
        try:
            mi.set_variant(variant)
        except Exception as err:  # a CUDA variant without a GPU, for instance
            message = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
            raise DatasetError(f"render.variant: cannot use {variant!r} here ({message})"
                               ) from None


# ---------------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------------


VALID_MASK_BLOCK_PX = 1 << 18
"""Pixels lifted at a time by :func:`valid_mask`: the lift's float64 temporaries (about 115 B a
pixel: a full 4096x4096 grid at once peaked at 1.9 GB) stay under 30 MB."""


def valid_mask(camera: UnifiedCamera) -> np.ndarray:
    """The camera's validity mask (H, W): ``camera.unproject(camera.pixel_grid())[1]``,
    computed in bands of rows (the lift is per pixel, so the mask is the same bit for bit)."""
    rows = max(1, VALID_MASK_BLOCK_PX // camera.width)
    us = np.arange(camera.width, dtype=np.float64)
    out = np.empty((camera.height, camera.width), dtype=bool)
    for r0 in range(0, camera.height, rows):
        vs = np.arange(r0, min(camera.height, r0 + rows), dtype=np.float64)
        uu, vv = np.meshgrid(us, vs)
        out[r0:r0 + len(vs)] = camera.unproject(np.stack([uu, vv], axis=-1))[1]
    return out


class FrameRenderer:
    """Holds the loaded scene and renders one frame's RGB and geometry layers.

    Every call into Mitsuba runs inside :func:`omnisynth.core.interrupts.native_section`, so a
    Ctrl-C waits for the call to return instead of unwinding through native code.
    """

    def __init__(self, spec: DatasetSpec) -> None:
        check_memory(spec.camera.width, spec.camera.height)
        check_variant(spec.render.variant)
        retain_freed_memory()  # each frame's arrays reuse the last one's pages (allocator.py)
        with interrupts.native_section():
            import mitsuba as mi

            from omnisynth import render

            render.register()
            self.mi = mi
            self.spec = spec
            self.scene = mi.load_dict(scene_dict(spec))
        # the validity mask (numpy, float64 lifts) is made beside the first render
        pool = ThreadPoolExecutor(1, thread_name_prefix="omnisynth-valid")
        self._valid = pool.submit(lambda: valid_mask(spec.camera).astype(np.float32))
        pool.shutdown(wait=False)

    @property
    def valid(self) -> np.ndarray:
        """The ``valid`` layer (H, W) float32: 1 where the model lifts the pixel, else 0."""
        return self._valid.result()

    def render(self, frame: Frame, geometry: bool = True) -> dict[str, np.ndarray]:
        """One frame's layers: R, G, B (float32 (H, W) views of the interleaved (H, W, 3)
        ``RGB``) and, unless ``geometry`` is False, the geometry layers and ``valid``."""
        with interrupts.native_section():
            return self._render(frame, geometry)

    def _render(self, frame: Frame, geometry: bool) -> dict[str, np.ndarray]:
        mi, spec = self.mi, self.spec
        sampler = {"type": "independent", "sample_count": spec.render.spp}
        sensor = mi.load_dict(omnidir_sensor_dict(spec.camera, frame.T_world_cam, sampler))
        seed = (spec.seed * 100003 + frame.index) % 2**32  # Mitsuba takes a 32-bit seed
        # the geometry pass, scheduled first, is launched with the render's own kernel
        scheduled = schedule_geometry(mi, self.scene, sensor) if geometry else None
        rgb = np.array(mi.render(self.scene, sensor=sensor, seed=seed))
        layers = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2], INTERLEAVED_RGB: rgb}
        if scheduled is None:
            return layers
        layers.update(geometry_arrays(scheduled, spec.camera.width, spec.camera.height))
        layers["valid"] = self.valid
        return layers


def _complete_frame(out: Path, frame_id: str, key: str) -> dict[str, Any] | None:
    """The frame's sidecar entry if it belongs to this run and its files match their sha256;
    None for anything else (missing, malformed, another run, changed files)."""
    sidecar = out / "frames" / f"{frame_id}.json"
    try:
        entry = json.loads(sidecar.read_text())
        if not isinstance(entry, dict) or entry.get("run_key") != key:
            return None
        for name in ("image", "exr"):
            path = out / entry[name]
            if not path.is_file() or sha256_file(path) != entry["sha256"][entry[name]]:
                return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return entry


def store_frame(out: Path, frame: Frame, files: dict[str, bytes], key: str
                ) -> dict[str, Any]:
    """Write one frame's EXR, its PNG and (last) its sidecar from their bytes
    (render.encode.encode_frame, wherever the frame was rendered); returns the entry."""
    record = frame_record(frame)
    atomic_write_bytes(out / record["exr"], files["exr"], suffix=".tmp.exr")
    atomic_write_bytes(out / record["image"], files["png"])
    record["sha256"] = {record["image"]: hashlib.sha256(files["png"]).hexdigest(),
                        record["exr"]: hashlib.sha256(files["exr"]).hexdigest()}
    record["run_key"] = key
    atomic_write_json(out / "frames" / f"{frame.id}.json", record)
    return record


def dataset_record(spec: DatasetSpec, records: list[dict[str, Any]], versions: dict[str, str],
                   key: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """dataset.json's content from the frames' entries (see the module docstring)."""
    return {
        "format": "omnisynth-dataset", "format_version": FORMAT_VERSION,
        "name": spec.name, "description": spec.description, "seed": spec.seed,
        "camera": camera_record(spec.camera),
        "render": {**dataclasses.asdict(spec.render),
                   "rgb": "path tracer, box pixel filter, independent sampler",
                   "geometry_layers": "one ray through each pixel centre",
                   "exr_channels": list(EXR_CHANNELS)},
        "response": dataclasses.asdict(spec.response),
        # per target: its type and fields (Target.record(): for an AprilGrid also Kalibr's
        # numbering and basalt's id of each corner), mirrored by validate/verify.py
        "targets": [{"id": t.board.id, **t.board.record(),
                     "T_world_target": t.T_world_target.tolist()} for t in spec.targets],
        "frames": [{k: v for k, v in r.items() if k not in ("sha256", "run_key")}
                   for r in records],
        "motions": [m for m in motion_records(spec)
                    if {m["first"], m["second"]} <= {r["id"] for r in records}],
        "files": {name: digest for r in records for name, digest in r["sha256"].items()},
        "spec": _json_safe(spec.source),
        **({"inputs": spec.inputs} if spec.inputs else {}),
        "software": versions,
        "command": " ".join(sys.argv),
        "run_key": key,
        **(extra or {}),
    }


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
    navigation memory's key images, say).

    ``executor`` renders the frames that are not complete (render.executors: ``LocalExecutor``
    by default, ``RayExecutor`` on a cluster); whichever renders them, this process writes
    every file, so the guarantees above are the same and so are the bytes. Complete frames are
    reported (skipped) first, then the others as they are written.
    """
    frames = build_frames(spec)
    poses = [f.T_world_cam for f in frames]  # every frame's, for the run key
    if frame_limit is not None:
        if frame_limit < 1:
            raise SpecError(f"--frames: must be an integer >= 1, got {frame_limit}")
        frames = frames[:frame_limit]
    check_memory(spec.camera.width, spec.camera.height)
    check_variant(spec.render.variant)
    executor = executor or LocalExecutor()
    executor.check()
    with interrupts.native_section():
        versions = software_versions()
        if spec.scene.mitsuba is not None:  # a scene file Mitsuba cannot load is bad input
            from omnisynth.render.mitsuba_file import scene_file_objects

            scene_file_objects(spec)
    key = run_key(spec, versions, poses)
    out = Path(out)
    if dry_run:
        return _dry_run(out, frames, key, overwrite)
    took = _open_folder(out, key, overwrite)
    try:
        if overwrite:
            remove_stale_frames(out, key, {f.id for f in frames})
        records = _write_frames(out, spec, frames, key, progress, executor)
        dataset = dataset_record(spec, records, versions, key,
                                 {"executor": executor.describe(), **(extra or {})})
        try:
            atomic_write_json(out / "dataset.json", dataset)
        except OSError as err:
            if err.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            raise DatasetError(disk_full_message(out, "dataset.json", 0.0, 0)) from None
    finally:
        if took:
            locking.release(out)
    return dataset


def _dry_run(out: Path, frames: list[Frame], key: str, overwrite: bool) -> dict[str, Any]:
    """What write_dataset would do, after the checks it makes of an existing ``out``."""
    complete = 0
    if out.exists():
        if not out.is_dir():
            raise OutputFolderError(f"--out {out}: not a folder")
        if locking.is_locked(out):
            raise locking.FolderLockedError(locking.locked_message(out))
        check_folder_is_ours(out, key, overwrite)
        complete = sum(_complete_frame(out, f.id, key) is not None for f in frames)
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
        entry = _complete_frame(out, frame.id, key)
        if entry is None:
            todo.append(frame)
            continue
        entries[frame.id] = entry
        if progress:
            progress(len(entries), len(frames), "skipped")
    for frame in todo:  # a sidecar exists only beside the files it names
        (out / "frames" / f"{frame.id}.json").unlink(missing_ok=True)

    def store(frame: Frame, files: dict[str, bytes]) -> None:
        try:
            entries[frame.id] = store_frame(out, frame, files, key)
        except OSError as err:
            if err.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            done = [entries[f.id] for f in frames if f.id in entries]
            raise DatasetError(disk_full_message(
                out, f"frame {frame.id}", _frame_bytes_estimate(spec.camera, done, out),
                len(frames) - len(entries))) from None
        if progress:
            progress(len(entries), len(frames), "rendered")

    executor.run(spec, todo, store)
    return [entries[f.id] for f in frames]
