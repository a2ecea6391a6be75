"""``pack.json``: what a pack made with ``omnisynth pack --without exr`` left out of a dataset.

A pack (omnisynth/exports/pack.py) is the dataset folder in one tar archive. A whole pack holds
exactly the folder's files and no manifest. A pack without some of them (``--without exr``, a
PNG-only set) holds the dataset's own, unchanged ``dataset.json`` and beside it ``pack.json``::

    {"format": "omnisynth-pack", "pack_version": 1, "left_out": ["exr"],
     "files_left_out": ["exr/0000.exr", ...], "note": "..."}

so every checksum and the run key still hold, and verify (omnisynth.validate.dataset.verify)
checks every file that is there, that the files missing are exactly ``files_left_out`` (every
frame's EXR, none present), and says which checks it skipped because their input was left out.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omnisynth.core.reporting import one_line
from omnisynth.validate.dataset.problems import kind_of, short

PACK_JSON = "pack.json"
PACK_FORMAT = "omnisynth-pack"
PACK_VERSION = 1
LEAVABLE = ("exr",)
"""What a pack may leave out: ``exr``, every frame's EXR (a PNG-only set)."""


@dataclass
class LeftOut:
    """The files a folder's pack.json says were left out (none without a pack.json)."""

    names: set[str] = field(default_factory=set)
    kinds: tuple[str, ...] = ()

    def __contains__(self, name: str) -> bool:
        return name in self.names


def manifest(kinds: tuple[str, ...], names: list[str]) -> dict[str, Any]:
    """pack.json's content for a pack that left out ``names`` (the files of ``kinds``)."""
    return {"format": PACK_FORMAT, "pack_version": PACK_VERSION, "left_out": list(kinds),
            "files_left_out": sorted(names),
            "note": "made by omnisynth pack: dataset.json is the dataset's own; the files "
                    "listed here were left out, so the checks that need them are skipped "
                    "(omnisynth verify says which)"}


def expected_left_out(kinds: tuple[str, ...], frames: list[dict[str, Any]]) -> list[str]:
    """The files ``kinds`` leave out of a dataset with these frames (dataset.json entries)."""
    return sorted(f["exr"] for f in frames if "exr" in kinds and isinstance(f, dict)
                  and isinstance(f.get("exr"), str))


def read_left_out(root: Path, raw: dict[str, Any], problems: list[str]) -> LeftOut:
    """What ``root/pack.json`` says was left out, checked against dataset.json's frames and
    the folder (a left-out file must be absent); none when there is no pack.json, or when it
    is malformed (then reported, and every listed file is expected)."""
    path = root / PACK_JSON
    if not path.exists():
        return LeftOut()
    try:
        data = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as err:
        problems.append(f"{PACK_JSON}: cannot read ({err.strerror})")
        return LeftOut()
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        problems.append(f"{PACK_JSON}: not JSON ({one_line(err)})")
        return LeftOut()
    if not isinstance(data, dict) or data.get("format") != PACK_FORMAT:
        got = short(data.get("format")) if isinstance(data, dict) else kind_of(data)
        problems.append(f"{PACK_JSON}: format: expected {PACK_FORMAT!r}, got {got}")
        return LeftOut()
    version = data.get("pack_version")
    if version != PACK_VERSION or isinstance(version, bool):
        problems.append(f"{PACK_JSON}: pack_version: {short(version)} is not a version this "
                        f"omnisynth reads (it reads {PACK_VERSION})")
        return LeftOut()
    kinds, names = data.get("left_out"), data.get("files_left_out")
    if (not isinstance(kinds, list) or not kinds or len(set(map(str, kinds))) != len(kinds)
            or not set(kinds) <= set(LEAVABLE)):
        problems.append(f"{PACK_JSON}: left_out: must list what was left out, of "
                        f"{', '.join(LEAVABLE)}; got {short(kinds)}")
        return LeftOut()
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        problems.append(f"{PACK_JSON}: files_left_out: must be a list of file names, got "
                        f"{short(names)}")
        return LeftOut()
    frames = raw.get("frames") if isinstance(raw.get("frames"), list) else []
    expected = set(expected_left_out(tuple(kinds), frames))
    extra, missing = sorted(set(names) - expected), sorted(expected - set(names))
    if extra or missing:
        parts = ([f"{len(extra)} that are no frame's EXR (first {extra[0]!r})"] if extra
                 else []) + ([f"{len(missing)} frame EXR(s) not named (first {missing[0]!r})"]
                             if missing else [])
        problems.append(f"{PACK_JSON}: files_left_out: must be exactly every frame's EXR "
                        f"({len(expected)}); it names {' and '.join(parts)}")
    left = LeftOut(names=set(names) & expected, kinds=tuple(kinds))
    for name in sorted(left.names):
        if (root / name).exists():
            problems.append(f"{name}: present, but {PACK_JSON} says it was left out")
    return left


def skipped_notes(left: LeftOut, full: bool) -> list[str]:
    """The lines that say which checks did not run because their files were left out."""
    if not left.names:
        return []
    n = len(left.names)
    what = ("the EXR checks (layers, size, finite values, the valid mask) and the check that "
            "each PNG is the camera response of its EXR" if full else
            "the EXR header checks (size, layers)")
    return [f"skipped for {n} frame{'s' if n > 1 else ''}: {what}, because {PACK_JSON} says "
            f"the EXRs were left out (a PNG-only pack); every file that is here was checked"]
