"""``omnisynth pack``: a verified dataset folder in one tar archive, byte for byte reproducible.

The archive holds one folder, named after the dataset's, with the dataset as ``render`` wrote
it: ``dataset.json``, every file it lists (the card's README.md and contact_sheet.png, every
frame's PNG and EXR) and the frames' sidecars (``frames/ID.json``, so a render can resume into
the unpacked folder); nothing else of the folder (a report written into it, the lock). The
members come in a fixed order: the folders, ``dataset.json`` (and ``pack.json``), the other
top-level files by name (the card), then frame by frame (its EXR, sidecar and PNG, in
dataset.json's order), so that a frame's files are adjacent in the stream and progress counts
frames. Every member has mtime 0, uid and gid 0, no user or
group name, mode 0644 (folders 0755); the tar is POSIX (pax); gzip's header carries no file
name and mtime 0, xz is single-threaded: packing the same dataset twice gives the same bytes.

``--without exr`` leaves every frame's EXR out (a PNG-only set) and adds ``pack.json``
(omnisynth.validate.dataset.pack_manifest), which names them; dataset.json stays the dataset's
own, so its checksums and run key still hold.

The dataset is verified in full first (a broken one is refused), and each file's sha256 is
checked again as it is packed, so the archive holds exactly the bytes that verified. The archive
is written to a hidden temporary file beside FILE and renamed over it when complete.
"""

from __future__ import annotations

import errno
import gzip
import hashlib
import io
import json
import lzma
import os
import tarfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from omnisynth.core import faults
from omnisynth.core.reporting import OutputFolderError
from omnisynth.validate.dataset.archive import ARCHIVE_SUFFIXES, archive_suffix, frame_sidecar
from omnisynth.validate.dataset.pack_manifest import (
    LEAVABLE,
    PACK_JSON,
    expected_left_out,
    manifest,
)
from omnisynth.validate.dataset.problems import DATASET_JSON
from omnisynth.validate.dataset.verify import verify_dataset
from omnisynth.validate.errors import ValidationError

COMPRESSIONS = ("none", "gz", "xz")
PACK_MTIME = 0
"""Every member's modification time (the epoch): the archive does not depend on when the
files were written or packed."""
FILE_MODE, FOLDER_MODE = 0o644, 0o755
GZIP_LEVEL = 9
XZ_PRESET = 6

Progress = Callable[[str, int, int], None]
"""progress(stage, done, total): stage "verifying" (frames checked) or "packing" (frames
packed)."""


@dataclass(frozen=True)
class Member:
    name: str  # inside the dataset folder ("" is the folder itself)
    folder: bool = False
    data: bytes | None = None  # made here (pack.json), else read from the dataset
    sha256: str | None = None  # what the file must hash to (dataset.json's files)
    frame: int | None = None  # the frame it belongs to (progress)


def compression_for(out: Path, compress: str | None) -> str:
    """The compression of ``--out FILE``: its ending's (``.tar``, ``.tar.gz``/``.tgz``,
    ``.tar.xz``), which ``--compress``, when given, must agree with."""
    suffix = archive_suffix(out)
    if suffix is None:
        raise ValidationError(f"--out {out}: the file name must end in "
                              f"{', '.join(ARCHIVE_SUFFIXES)} (the ending names the "
                              "compression)")
    implied = ARCHIVE_SUFFIXES[suffix]
    if compress is not None and compress != implied:
        raise ValidationError(f"--compress {compress}: --out {out.name} ends in {suffix}, "
                              f"which is --compress {implied}; name the file to match")
    return implied


def check_pack_inputs(dataset: Path, out: Path, without: tuple[str, ...], compress: str | None,
                      overwrite: bool) -> str:
    """Every check of the command line's input that needs no reading of the dataset; the
    compression. Nothing is written."""
    if not dataset.is_dir():
        raise ValidationError(f"DATASET {dataset}: "
                              f"{'not a folder' if dataset.exists() else 'no such folder'}")
    if not (dataset / DATASET_JSON).is_file():
        raise ValidationError(f"DATASET {dataset}: holds no {DATASET_JSON} (not a finished "
                              "omnisynth dataset)")
    for kind in without:
        if kind not in LEAVABLE:
            raise ValidationError(f"--without {kind}: must be one of {', '.join(LEAVABLE)}")
    codec = compression_for(out, compress)
    if out.is_dir():
        raise OutputFolderError(f"--out {out}: is a folder; name the archive file to write")
    if out.exists() and not overwrite:
        raise OutputFolderError(f"--out {out}: exists; choose another name or pass "
                                "--overwrite to replace it")
    if out.resolve().is_relative_to(dataset.resolve()):
        raise OutputFolderError(f"--out {out}: inside DATASET {dataset}; write the archive "
                                "beside the dataset, not into it")
    if not out.parent.is_dir():
        raise OutputFolderError(f"--out {out}: its folder {out.parent} does not exist")
    return codec


def pack_dataset(dataset: Path, out: Path, without: tuple[str, ...] = (),
                 compress: str | None = None, overwrite: bool = False,
                 progress: Progress | None = None) -> dict[str, Any]:
    """Verify ``dataset`` and write it to the archive ``out`` (see the module docstring);
    returns {"members", "frames", "left_out", "bytes", "compression", "top"}."""
    dataset, out = Path(dataset), Path(out)
    without = tuple(dict.fromkeys(without))
    codec = check_pack_inputs(dataset, out, without, compress, overwrite)
    raw_bytes = (dataset / DATASET_JSON).read_bytes()
    problems = verify_dataset(dataset, full=False)  # checksums first: quick, no progress
    if not problems:
        problems = verify_dataset(dataset, full=True, progress=None if progress is None else (
            lambda done, total: progress("verifying", done, total)))
    if problems:
        n = len(problems)
        raise ValidationError(f"DATASET {dataset}: failed verification ({n} problem"
                              f"{'s' if n > 1 else ''}; first: {problems[0]}); a pack holds "
                              f"only a dataset that verifies: run 'omnisynth verify {dataset}' "
                              "for all")
    raw = json.loads(raw_bytes)
    top = dataset.resolve().name
    members = _members(dataset, raw, raw_bytes, without)
    _remove_stale_temporaries(out)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    frames = len(raw["frames"])
    try:
        faults.checkpoint(f"write {tmp.name}")
        with open(tmp, "wb") as fh:
            with _compressed(fh, codec) as stream, \
                    tarfile.open(fileobj=stream, mode="w", format=tarfile.PAX_FORMAT) as tar:
                done = -1
                for member in members:
                    _add(tar, dataset, top, member)
                    if progress and member.frame is not None and member.frame > done:
                        done = member.frame
                        progress("packing", done + 1, frames)
            fh.flush()
            os.fsync(fh.fileno())
        size = tmp.stat().st_size
        faults.checkpoint(f"rename {tmp.name} -> {out.name}")
        os.replace(tmp, out)
    except OSError as err:
        if err.errno in (errno.ENOSPC, errno.EDQUOT):
            raise OutputFolderError(f"--out {out}: disk full while packing; free some space "
                                    "or write the archive to another disk") from None
        raise
    finally:
        tmp.unlink(missing_ok=True)
    if progress and frames == 0:
        progress("packing", 0, 0)
    return {"members": len(members), "frames": frames, "left_out": list(without),
            "bytes": size, "compression": codec, "top": top}


def _remove_stale_temporaries(out: Path) -> None:
    """Delete the temporary files killed packs to ``out`` left (their process is gone)."""
    for stale in out.parent.glob(f".{out.name}.*.tmp"):
        pid = stale.name[len(out.name) + 2:-len(".tmp")]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            stale.unlink(missing_ok=True)
        except OSError:
            pass  # alive, another user's


def _members(dataset: Path, raw: dict[str, Any], raw_bytes: bytes, without: tuple[str, ...]
             ) -> list[Member]:
    """The archive's members in their order (the module docstring)."""
    files: dict[str, str] = raw["files"]
    left_out = set(expected_left_out(without, raw["frames"]))
    by_frame: list[list[Member]] = []
    in_frames: set[str] = set()
    for k, frame in enumerate(raw["frames"]):
        group = []
        sidecar = frame_sidecar(frame)  # frames/ID.json, cam0/frames/ID.json for a rig
        for name in (frame["exr"], sidecar, frame["image"]):
            in_frames.add(name)
            if name in left_out:
                continue
            if name == sidecar:
                if (dataset / sidecar).is_file():  # not listed: the writer's resume record
                    group.append(Member(name, frame=k))
                continue
            group.append(Member(name, sha256=files[name], frame=k))
        by_frame.append(group)
    top_files = [Member(DATASET_JSON, data=raw_bytes)]  # first: a stream reader needs it
    if left_out:
        top_files.append(Member(PACK_JSON, data=(json.dumps(
            manifest(without, sorted(left_out)), indent=1) + "\n").encode()))
    top_files += [Member(name, sha256=files[name]) for name in sorted(set(files) - in_frames)]
    everything = top_files + [m for group in by_frame for m in group]
    folders = sorted({str(Path(m.name).parent) for m in everything} - {"."})
    return [Member("", folder=True), *(Member(f, folder=True) for f in folders), *everything]


def _add(tar: tarfile.TarFile, dataset: Path, top: str, member: Member) -> None:
    info = tarfile.TarInfo(f"{top}/{member.name}" if member.name else top)
    info.mtime, info.uid, info.gid, info.uname, info.gname = PACK_MTIME, 0, 0, "", ""
    if member.folder:
        info.type, info.mode = tarfile.DIRTYPE, FOLDER_MODE
        tar.addfile(info)
        return
    info.mode = FILE_MODE
    if member.data is not None:
        info.size = len(member.data)
        tar.addfile(info, io.BytesIO(member.data))
        return
    with open(dataset / member.name, "rb") as fh:
        info.size = os.fstat(fh.fileno()).st_size
        hashing = _Hashing(fh)
        tar.addfile(info, hashing)
    if member.sha256 is not None and hashing.sha256.hexdigest() != member.sha256:
        raise ValidationError(f"DATASET {dataset}: {member.name} changed while it was being "
                              "packed (its sha256 is no longer dataset.json's); nothing was "
                              "written")


class _Hashing:
    """A file read through, its sha256 kept (tarfile reads a member with ``read(n)``)."""

    def __init__(self, fh: IO[bytes]) -> None:
        self.fh, self.sha256 = fh, hashlib.sha256()

    def read(self, size: int = -1) -> bytes:
        data = self.fh.read(size)
        self.sha256.update(data)
        return data


@contextmanager
def _compressed(fh: IO[bytes], codec: str) -> Iterator[IO[bytes]]:
    """``fh`` behind the codec's compressor, with nothing in its header that varies."""
    if codec == "none":
        yield fh
        return
    if codec == "gz":
        stream: Any = gzip.GzipFile(filename="", mode="wb", fileobj=fh, mtime=PACK_MTIME,
                                    compresslevel=GZIP_LEVEL)
    else:
        stream = lzma.LZMAFile(fh, "wb", format=lzma.FORMAT_XZ, check=lzma.CHECK_CRC64,
                               preset=XZ_PRESET)
    with stream:
        yield stream
