"""Verify a dataset packed into one tar archive (``omnisynth pack``; ``omnisynth verify FILE``).

The archive is read once, front to back (plain, gzip or xz: Python's tarfile), and unpacked
into a private temporary folder (``tempfile.TemporaryDirectory``: mode 0700, under TMPDIR),
which is removed when the check ends, whatever its outcome; nothing is written beside the
archive. An archive that cannot be read to its end (truncated, corrupt) is one problem line and
its partial contents are not checked. Before a member is written its name and kind are
checked: a pack holds only folders and regular files, all under one top folder (the dataset's
name), with relative names that stay inside it; a link, a device, an absolute name or ``..``
is a problem line and is never unpacked. The unpacked folder is then checked by
:func:`verify_dataset` (a PNG-only pack's ``pack.json`` included), and every problem line
names the member as ``tar tf`` lists it (``orifl190_calib/images/0003.png: sha256 does not
match ...``); a member that is no file of the dataset (not dataset.json, pack.json, a frame's
sidecar or a file dataset.json lists) is a problem too.
"""

from __future__ import annotations

import errno
import json
import lzma
import shutil
import tarfile
import tempfile
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from omnisynth.core.reporting import one_line
from omnisynth.render.dataset_format import frame_paths
from omnisynth.validate.dataset.pack_manifest import PACK_JSON, read_left_out
from omnisynth.validate.dataset.problems import DATASET_JSON, inside_folder
from omnisynth.validate.dataset.verify import verify_dataset
from omnisynth.validate.errors import ValidationError

ARCHIVE_SUFFIXES = {".tar": "none", ".tar.gz": "gz", ".tgz": "gz", ".tar.xz": "xz"}
"""An archive's file name ending -> its compression (``omnisynth pack --compress``)."""


def archive_suffix(path: Path) -> str | None:
    """The known archive ending of ``path``'s name (``.tar.xz``), or None."""
    name = path.name.lower()
    return next((s for s in sorted(ARCHIVE_SUFFIXES, key=len, reverse=True)
                 if name.endswith(s) and len(name) > len(s)), None)


def is_archive(path: Path) -> bool:
    """True for a file that is a tar archive (plain, gzip or xz; read from its first bytes)."""
    try:
        return path.is_file() and tarfile.is_tarfile(path)
    except OSError:
        return False


@dataclass
class ArchiveCheck:
    """The outcome of :func:`verify_archive`."""

    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    top: str | None = None  # the dataset's folder inside the archive
    members: int = 0
    frames: int = 0
    files: int = 0  # the files dataset.json lists
    left_out: int = 0  # of those, left out of a PNG-only pack (pack.json)


def verify_archive(path: Path, full: bool = True,
                   progress: Callable[[int, int], None] | None = None) -> ArchiveCheck:
    """Unpack the archive ``path`` into a private temporary folder, check its members and
    the dataset in it (``full``: the full check, else the quick one), remove the folder."""
    path = Path(path)
    check = ArchiveCheck()
    with tempfile.TemporaryDirectory(prefix="omnisynth-verify-") as tmp:
        members, complete = _unpack(path, Path(tmp), check)
        if check.top is None or not complete:  # the line that says why is enough
            return check
        root = Path(tmp) / check.top
        found = verify_dataset(root, full=full, progress=progress, notes=check.notes)
        inside = f"{Path(tmp)}/"  # a message quoting a path names the member, not the copy
        check.problems += [f"{check.top}/{line}".replace(inside, "") for line in found]
        raw = _dataset_json(root)
        if raw is not None:
            _check_members(raw, members, check)
            check.frames, check.files = len(raw["frames"]), len(raw["files"])
            check.left_out = len(read_left_out(root, raw, []).names)
    return check


def _unpack(path: Path, into: Path, check: ArchiveCheck) -> tuple[set[str], bool]:
    """Write the archive's folders and regular files under ``into`` (after checking each
    member's name and kind); the names unpacked, relative to the top folder, and whether the
    archive could be read to its end."""
    unpacked: set[str] = set()
    complete = False
    seen: set[str] = set()
    try:
        with tarfile.open(path, "r|*") as tar:
            for member in tar:
                check.members += 1
                name = member.name.rstrip("/")
                where = f"{path.name}: member {name!r}"
                if not inside_folder(name):
                    check.problems.append(f"{where}: not a relative name inside the archive's "
                                          "folder (not unpacked)")
                    continue
                parts = PurePosixPath(name).parts
                if check.top is None:
                    check.top = parts[0]
                if parts[0] != check.top:
                    check.problems.append(f"{where}: outside the dataset's folder "
                                          f"{check.top!r} (a pack holds one folder)")
                    continue
                if name in seen:
                    check.problems.append(f"{name}: appears twice in the archive")
                    continue
                seen.add(name)
                target = into.joinpath(*parts)
                if member.isdir():
                    if target.exists() and not target.is_dir():
                        check.problems.append(f"{name}: both a file and a folder")
                        continue
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                if not member.isfile():
                    check.problems.append(f"{name}: {_kind(member)}; a pack holds only "
                                          "folders and regular files (not unpacked)")
                    continue
                if len(parts) == 1:
                    check.problems.append(f"{name}: a file where the dataset's folder should be")
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                if target.is_dir():
                    check.problems.append(f"{name}: both a file and a folder")
                    continue
                source = tar.extractfile(member)
                with open(target, "wb") as fh:
                    shutil.copyfileobj(source, fh, 1 << 20)
                unpacked.add("/".join(parts[1:]))
        complete = True
    except OSError as err:
        if err.errno in (errno.ENOSPC, errno.EDQUOT):
            raise ValidationError(f"{path}: no space left to unpack it into "
                                  f"{tempfile.gettempdir()} (set TMPDIR to a folder on a "
                                  "larger disk)") from None
        check.problems.append(f"{path.name}: cannot be read ({err.strerror or one_line(err)})")
    except (tarfile.TarError, EOFError, zlib.error, lzma.LZMAError) as err:
        check.problems.append(f"{path.name}: not a complete tar archive "
                              f"({one_line(err) or type(err).__name__})")
    if check.top is None and not check.problems:
        check.problems.append(f"{path.name}: an empty archive (no dataset folder in it)")
    if check.top is not None and not (into / check.top).is_dir():
        check.problems.append(f"{path.name}: holds no dataset folder")
        check.top = None
    return unpacked, complete


def _kind(member: tarfile.TarInfo) -> str:
    if member.issym():
        return f"a symbolic link to {member.linkname!r}"
    if member.islnk():
        return f"a hard link to {member.linkname!r}"
    return "a device, pipe or other special file"


def _dataset_json(root: Path) -> dict | None:
    """dataset.json as the verify found it well formed enough to count, else None."""
    try:
        raw = json.loads((root / DATASET_JSON).read_text())
    except (OSError, ValueError):
        return None
    if (not isinstance(raw, dict) or not isinstance(raw.get("frames"), list)
            or not isinstance(raw.get("files"), dict)):
        return None
    return raw


def frame_sidecar(frame: Any) -> str | None:
    """The writer's resume record of a dataset.json frame entry, ``frames/ID.json``
    (``cam0/frames/ID.json`` for a rig's camera ``cam0``: render.dataset_format.frame_paths);
    None for an entry without a string id and camera."""
    if not isinstance(frame, dict) or not isinstance(frame.get("id"), str):
        return None
    camera = frame.get("camera", "")
    if not isinstance(camera, str):
        return None
    return frame_paths(f"{camera}/" if camera else "", frame["id"])["sidecar"]


def _check_members(raw: dict, unpacked: set[str], check: ArchiveCheck) -> None:
    """Every file member is a file of the dataset: dataset.json, pack.json, a listed file or
    a frame's sidecar (:func:`frame_sidecar`)."""
    ours = {DATASET_JSON, PACK_JSON, *raw["files"]}
    ours |= {name for name in map(frame_sidecar, raw["frames"]) if name is not None}
    for name in sorted(unpacked - ours):
        check.problems.append(f"{check.top}/{name}: not part of the dataset (dataset.json "
                              "does not list it)")
