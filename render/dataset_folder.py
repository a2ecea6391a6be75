"""The dataset folder on disk: atomic writes, whether a folder is ours, what a killed run left.

Every file goes to a hidden temporary name (``.NAME.PID.tmp``, created fresh: ``O_EXCL`` and
``O_NOFOLLOW``, so a link planted under that name is never written through) and is renamed
over its place, so a reader never sees a half-written file. The subfolders are the writer's
own: a symbolic link in their place is refused, ``--overwrite`` or not (writing or removing
through it would change the folder it points to), and a frame file that is a link is never
taken for a complete frame. What the writer reads back to resume (dataset.json, the frames'
sidecars) is read bounded (:mod:`omnisynth.core.files`: a FIFO or a device there is a file
that is not ours, never a hang). A folder is ours when it holds nothing but what the
writer makes (dataset.json, images/, exr/, frames/ and their frame files, report/, motion/, the
lock, imu0/ with the IMU's data.csv and truth.csv, and the card's README.md and
contact_sheet.png when they are the writer's own: see render/dataset_card.py) and, unless
``--overwrite``, no dataset or frames of another run (another run key).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import stat
from pathlib import Path
from typing import Any

from omnisynth.core import faults, locking
from omnisynth.core.files import UnreadableFileError, load_json_capped
from omnisynth.core.reporting import OutputFolderError, own_subfolder, prepare_output_folder
from omnisynth.render.dataset_card import is_card_file
from omnisynth.render.dataset_format import (
    CARD_FILES,
    IMU_FILES,
    IMU_FOLDER,
    DatasetError,
    frame_paths,
)

MAX_DATASET_JSON_BYTES = 1 << 30
"""Largest dataset.json the writer reads back (a million frames with their corners)."""
MAX_SIDECAR_BYTES = 64 << 20
"""Largest frame sidecar the writer reads back (a frame's record with its targets' corners)."""


def sha256_file(path: Path) -> str:
    """Hex sha256 of a regular file's bytes (OSError for a link, a FIFO or a device: opened
    without following a link and without blocking, its kind checked on the descriptor)."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path}: not a regular file")
        h = hashlib.sha256()
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_record(path: Path, cap: int = MAX_SIDECAR_BYTES) -> object:
    """The JSON value of a file the writer made before (dataset.json, a sidecar), read
    bounded; None when it is missing, not a regular file (a link, a FIFO, a device), too
    large, too deeply nested or not JSON."""
    try:
        if stat.S_ISLNK(os.lstat(path).st_mode):
            return None
        return load_json_capped(path, cap)
    except (OSError, UnreadableFileError):
        return None


def temporary_name(path: Path, suffix: str = ".tmp") -> Path:
    """The hidden temporary file a write of ``path`` goes through (``.NAME.PID.tmp``)."""
    return path.with_name(f".{path.name}.{os.getpid()}{suffix}")


def atomic_write_bytes(path: Path, data: bytes, suffix: str = ".tmp") -> None:
    """Write ``data`` to ``path`` through a temporary file (``suffix``) and a rename (never
    half-written)."""
    tmp = temporary_name(path, suffix)
    try:
        faults.checkpoint(f"write {tmp.name}")
        tmp.unlink(missing_ok=True)  # a killed run's (the folder is locked: none is live)
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        faults.checkpoint(f"rename {tmp.name} -> {path.name}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON through :func:`atomic_write_bytes`."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


SUBFOLDERS = ("images", "exr", "frames")
ONE_CAMERA = ("",)
"""The frame folders of a one-camera dataset: the subfolders sit at the top. A rig's are its
cameras' names (``cam0``: ``cam0/images``, ``cam0/exr``, ``cam0/frames``)."""
_OURS_AT_TOP = {"dataset.json", *SUBFOLDERS, "report", "motion", IMU_FOLDER, locking.LOCK_NAME}
_IMU_NAMES = {name.rpartition("/")[2] for name in IMU_FILES}
_FRAME_FILE = re.compile(r"^\d{4,}\.(png|exr|json)$")
_TEMPORARY = re.compile(r"^\..+\.\d+\.tmp(\.exr)?$|^\.write-test-\d+$")


def frame_folders(out: Path, cameras: tuple[str, ...] = ONE_CAMERA) -> list[Path]:
    """Every subfolder holding frame files: ``out/images`` ... or ``out/cam0/images`` ..."""
    return [out / camera / sub if camera else out / sub for camera in cameras
            for sub in SUBFOLDERS]


def split_frame_key(frame_key: str) -> tuple[str, str]:
    """``cam0/0012`` -> (``cam0/``, ``0012``); ``0012`` -> ("", ``0012``)."""
    camera, _, frame_id = frame_key.rpartition("/")
    return (f"{camera}/" if camera else ""), frame_id


def _foreign_subfolder(entry: Path, name: str) -> list[str]:
    """What in ``entry`` (one of SUBFOLDERS, shown as ``name``) the writer did not make."""
    if entry.is_symlink() or not entry.is_dir():
        return [name]
    return [f"{name}/{f.name}" for f in sorted(entry.iterdir())
            if f.is_symlink() or not (f.is_file() and (
                _FRAME_FILE.match(f.name) or _TEMPORARY.match(f.name)))]


def _foreign_entries(out: Path, cameras: tuple[str, ...] = ONE_CAMERA) -> list[str]:
    """Names in ``out`` that omnisynth's dataset writer does not make."""
    rig = {c for c in cameras if c}
    foreign = []
    for entry in sorted(out.iterdir()):
        if entry.is_symlink():  # nothing the writer makes is a link
            foreign.append(f"{entry.name} (a symbolic link)")
            continue
        if _TEMPORARY.match(entry.name):
            continue
        if entry.name in CARD_FILES:  # ours only if it is a card we wrote (the user's README)
            if not (entry.is_file() and is_card_file(entry)):
                foreign.append(entry.name)
        elif entry.name in rig:
            if not entry.is_dir():
                foreign.append(entry.name)
                continue
            for sub in sorted(entry.iterdir()):
                name = f"{entry.name}/{sub.name}"
                if sub.name in SUBFOLDERS:
                    foreign += _foreign_subfolder(sub, name)
                elif not (_TEMPORARY.match(sub.name) and not sub.is_symlink()):
                    foreign.append(name)
        elif entry.name not in _OURS_AT_TOP:
            foreign.append(entry.name)
        elif entry.name == IMU_FOLDER:  # the IMU's two files (and a killed run's temporaries)
            if not entry.is_dir():
                foreign.append(entry.name)
                continue
            foreign += [f"{entry.name}/{f.name}" for f in sorted(entry.iterdir())
                        if f.is_symlink() or not f.is_file()
                        or not (f.name in _IMU_NAMES or _TEMPORARY.match(f.name))]
        elif entry.name in SUBFOLDERS:
            foreign += _foreign_subfolder(entry, entry.name)
    return foreign


def _finished_key(out: Path) -> tuple[bool, str | None]:
    """(is there a dataset.json of ours, its run key); a foreign file raises DatasetError."""
    path = out / "dataset.json"
    if not (path.exists() or path.is_symlink()):
        return False, None
    data = read_record(path, MAX_DATASET_JSON_BYTES)
    if not isinstance(data, dict) or data.get("format") != "omnisynth-dataset":
        raise DatasetError(f"--out {out}: its dataset.json is not an omnisynth dataset; choose "
                           "another folder or pass --overwrite to replace it")
    return True, data.get("run_key")


def _sidecar_key(sidecar: Path) -> str | None:
    entry = read_record(sidecar)
    return entry.get("run_key") if isinstance(entry, dict) else None


def complete_frame(out: Path, frame_key: str, key: str) -> dict[str, Any] | None:
    """The frame's sidecar entry if it belongs to this run, names the frame's own files
    (``images/ID.png``, ``exr/ID.exr``, under a rig camera's folder for a ``cam0/ID`` key)
    and they are regular files matching their sha256; None for anything else (missing,
    malformed, unreadable, another run, changed files, a link)."""
    folder, frame_id = split_frame_key(frame_key)
    paths = frame_paths(folder, frame_id)
    entry = read_record(out / paths["sidecar"])
    if not isinstance(entry, dict) or entry.get("run_key") != key:
        return None
    try:
        for name in ("image", "exr"):
            path = paths[name]
            if entry.get(name) != path or sha256_file(out / path) != entry["sha256"][path]:
                return None
    except (OSError, KeyError, TypeError):
        return None
    return entry


def refuse_linked_subfolders(out: Path, cameras: tuple[str, ...] = ONE_CAMERA) -> None:
    """OutputFolderError when a folder the writer makes is a symbolic link (whatever
    ``--overwrite`` says: writing or removing through it changes the folder it points to)."""
    if (out / IMU_FOLDER).is_symlink():
        own_subfolder(out, IMU_FOLDER)
    for camera in cameras:
        if camera and (out / camera).is_symlink():
            own_subfolder(out, camera)
        for sub in SUBFOLDERS:
            name = f"{camera}/{sub}" if camera else sub
            if (out / name).is_symlink():
                own_subfolder(out, name)


def _sidecars(out: Path, cameras: tuple[str, ...]) -> list[tuple[str, Path]]:
    """(name shown, path) of every frame sidecar in the camera folders."""
    found = []
    for camera in cameras:
        folder = out / camera / "frames" if camera else out / "frames"
        if folder.is_dir() and not folder.is_symlink():
            prefix = f"{camera}/frames" if camera else "frames"
            found += [(f"{prefix}/{f.name}", f) for f in sorted(folder.glob("*.json"))]
    return found


def check_folder_is_ours(out: Path, key: str, overwrite: bool,
                         cameras: tuple[str, ...] = ONE_CAMERA) -> None:
    """Refuse, unless ``overwrite``, a folder holding anything but this run's dataset: files
    omnisynth did not write, a finished dataset of other settings, frames of another run.
    ``cameras``: the run's frame folders (ONE_CAMERA, or a rig's camera names)."""
    refuse_linked_subfolders(out, cameras)
    if overwrite:
        return
    foreign = _foreign_entries(out, cameras)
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
    for name, sidecar in _sidecars(out, cameras):
        if _sidecar_key(sidecar) != key:
            raise DatasetError(
                f"--out {out}: holds frames of a different spec or settings "
                f"({name}); choose another folder or pass --overwrite to replace them")


def remove_temporary_files(out: Path, cameras: tuple[str, ...] = ONE_CAMERA) -> int:
    """Delete temporary files a killed writer left (the folder is locked: none is live)."""
    removed = 0
    rig = [out / c for c in cameras if c]
    for folder in (out, out / IMU_FOLDER, *rig, *frame_folders(out, cameras)):
        if folder.is_dir() and not folder.is_symlink():
            for f in folder.iterdir():
                if _TEMPORARY.match(f.name) and f.is_file():
                    f.unlink(missing_ok=True)
                    removed += 1
    return removed


def remove_empty_skeleton(out: Path, cameras: tuple[str, ...] = ONE_CAMERA) -> bool:
    """Remove ``out`` if it holds nothing but the writer's empty subfolders (and its lock
    file): what a run that failed before its first frame made; True if removed."""
    try:
        top = {c for c in cameras if c} or set(SUBFOLDERS)
        names = {entry.name for entry in out.iterdir()}
        if not names <= {*top, locking.LOCK_NAME}:
            return False
        subfolders = [p for p in frame_folders(out, cameras) if p.exists() or p.is_symlink()]
        if any(p.is_symlink() or not p.is_dir() or any(p.iterdir()) for p in subfolders):
            return False
        rig = [out / c for c in cameras if c and c in names]
        if any(p.is_symlink() or not p.is_dir()
               or {e.name for e in p.iterdir()} - set(SUBFOLDERS) for p in rig):
            return False
        for folder in (*subfolders, *rig):
            folder.rmdir()
        (out / locking.LOCK_NAME).unlink(missing_ok=True)
        out.rmdir()
    except OSError:
        return False
    return True


def remove_stale_frames(out: Path, key: str, frame_keys: set[str],
                        cameras: tuple[str, ...] = ONE_CAMERA) -> int:
    """For ``--overwrite``: delete dataset.json unless it is this run's, and every frame file
    that is not a frame of this run (other key, or beyond this run's frames; ``frame_keys``
    as :func:`complete_frame` takes them), also in the frame folders of another layout (an
    earlier rig's camera folders, the one-camera subfolders under a rig's run: see
    :func:`_other_layouts`), whose emptied folders go too."""
    finished = out / "dataset.json"
    if finished.exists() or finished.is_symlink():
        record = read_record(finished, MAX_DATASET_JSON_BYTES)
        if not (isinstance(record, dict) and record.get("run_key") == key):
            finished.unlink()  # a link itself, never what it points to
    removed = 0
    others = _other_layouts(out, cameras)
    for camera in (*cameras, *others):
        prefix = f"{camera}/" if camera else ""
        for sub in SUBFOLDERS:
            folder = out / prefix / sub if prefix else out / sub
            if not folder.is_dir() or folder.is_symlink():
                continue
            for f in sorted(folder.iterdir()):
                if not _FRAME_FILE.match(f.name):
                    continue
                frame_id = f.name.split(".")[0]
                sidecar = out / frame_paths(prefix, frame_id)["sidecar"]
                if prefix + frame_id not in frame_keys or _sidecar_key(sidecar) != key:
                    f.unlink(missing_ok=True)
                    removed += 1
    for camera in others:  # emptied: gone (a folder still holding anything stays)
        for folder in (*frame_folders(out, (camera,)), *((out / camera,) if camera else ())):
            with contextlib.suppress(OSError):
                folder.rmdir()
    return removed


def _other_layouts(out: Path, cameras: tuple[str, ...]) -> list[str]:
    """Frame folders in ``out`` that the writer made for another run's cameras (as
    ``cameras`` names them): the one-camera subfolders ("") beside a rig's run, and every
    folder, not a link, holding only the writer's subfolders with ``frames/`` among them (an
    earlier rig's camera)."""
    others = [] if "" in cameras else [""]
    for entry in sorted(out.iterdir()):
        if (entry.name in cameras or entry.name in _OURS_AT_TOP or entry.name in CARD_FILES
                or entry.is_symlink() or not entry.is_dir()):
            continue
        names = {e.name for e in entry.iterdir()}
        if "frames" in names and names <= set(SUBFOLDERS):
            others.append(entry.name)
    return others


def open_folder(out: Path, key: str, overwrite: bool,
                cameras: tuple[str, ...] = ONE_CAMERA) -> bool:
    """Create ``out``, take its lock, check it is ours, make the subfolders (every camera's,
    for a rig) and remove stale temporary files; True if this call took the lock (and must
    release it)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        took = locking.acquire(out)
    except locking.FolderLockedError:
        raise
    except OSError as err:
        raise OutputFolderError(f"--out {out}: cannot write there ({err.strerror})") from None
    try:
        check_folder_is_ours(out, key, overwrite, cameras)
        prepare_output_folder(out, subfolders=tuple(
            name for c in cameras for name in
            (((c,) if c else ()) + tuple(f"{c}/{sub}" if c else sub for sub in SUBFOLDERS))))
        remove_temporary_files(out, cameras)
    except BaseException:
        if took:
            locking.release(out)
        raise
    return took


def remove_imu_files(out: Path) -> None:
    """For ``--overwrite`` of a run without an IMU: delete an earlier run's ``imu0/`` files
    (regular files only, never through a link) and the folder when that empties it."""
    folder = out / IMU_FOLDER
    if folder.is_symlink() or not folder.is_dir():
        return
    for name in IMU_FILES:
        path = out / name
        if path.is_file() or path.is_symlink():
            path.unlink()  # a link itself, never what it points to
    with contextlib.suppress(OSError):
        folder.rmdir()
