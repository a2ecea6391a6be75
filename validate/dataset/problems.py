"""How verify finds and says a problem: the values of dataset.json read without raising
(:func:`get_field`, :func:`matrix_of`), a stored value against the expected one
(:func:`first_difference`, numbers within :data:`POSE_ATOL`), file names inside the folder
(:func:`inside_folder`, :func:`safe_name`), an EXR's layers and OpenEXR's own error text.
Every problem is one line that starts with the file it concerns, as a path inside the dataset.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import PurePosixPath
from typing import Any

import numpy as np

from omnisynth.core.reporting import one_line, shown
from omnisynth.render.dataset_format import EXR_CHANNELS, VIGNETTING_CHANNEL

DATASET_JSON = "dataset.json"


POSE_ATOL = 1e-9
"""Tolerance on pose entries (rotation entries unitless, translations in metres) and object
points (metres). The stored poses are the spec's poses round-tripped through JSON (exact to
float64); recomputing them runs the same float64 arithmetic, which another BLAS or libm may
order differently (~1e-15), so 1e-9 forgives only that."""


@dataclasses.dataclass
class FrameEntry:
    """One entry of dataset.json's ``frames`` (``id`` None when it has none). ``camera``: the
    rig camera it names ("" in a one-camera dataset, None when a rig frame names none of the
    rig's cameras)."""

    index: int
    id: str | None
    raw: dict[str, Any]
    camera: str | None = ""

    @property
    def where(self) -> str:
        """``dataset.json: frames[k] (ID)``, ``frames[k] (cam0/ID)`` for a rig's frame."""
        shown = f"{self.camera}/{self.id}" if self.camera and self.id else self.id
        return f"{DATASET_JSON}: frames[{self.index}]" + (f" ({shown})" if shown else "")


def recorded_channels(raw: Any) -> tuple[str, ...]:
    """The EXR layers dataset.json's ``render.exr_channels`` records where it is a layout a
    dataset can have (render.dataset_format: EXR_CHANNELS, or EXR_CHANNELS and
    VIGNETTING_CHANNEL for a spec with vignetting); EXR_CHANNELS otherwise (the record's own
    check reports it)."""
    render = raw.get("render") if isinstance(raw, dict) else None
    channels = render.get("exr_channels") if isinstance(render, dict) else None
    vignetted = (*EXR_CHANNELS, VIGNETTING_CHANNEL)
    return vignetted if channels == list(vignetted) else EXR_CHANNELS


def check_layers(name: str, channels: list[str], problems: list[str],
                 expected: tuple[str, ...] = EXR_CHANNELS) -> bool:

    missing = [c for c in expected if c not in channels]
    extra = sorted(set(channels) - set(expected))
    if missing:
        problems.append(f"{name}: missing layer(s) {', '.join(missing)}")
    if extra:
        problems.append(f"{name}: unexpected layer(s) {', '.join(extra)}")
    return not missing and not extra


NATIVE_STDERR_LOCK = threading.RLock()
"""Held by :func:`native_stderr` while fd 2 is redirected (one thread at a time: fd 2 is the
process's); a thread that writes to stderr meanwhile (verify's progress) takes it too."""


@contextlib.contextmanager
def native_stderr() -> Iterator[list[str]]:
    """Keep what native code (OpenEXR's C core) prints on file descriptor 2 off the terminal
    and hand its lines back, so that a bad file is one problem line, not a screenful (under
    :data:`NATIVE_STDERR_LOCK`)."""
    with NATIVE_STDERR_LOCK:
        with _native_stderr() as said:
            yield said


@contextlib.contextmanager
def _native_stderr() -> Iterator[list[str]]:
    said: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        saved = None
    if saved is None:
        yield said
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            said += [line.strip() for line in tmp.read().decode(errors="replace").splitlines()
                     if line.strip()]


def exr_reason(err: Exception, said: list[str]) -> str:
    """The exception's message and OpenEXR's first own complaint (its path prefix dropped)."""
    reason = one_line(err) or type(err).__name__
    for line in said:
        detail = line.split(": ", 1)[-1] if line.startswith("/") else line
        if detail and detail not in reason:
            return f"{reason}; {detail}"
    return reason


KINDS = {dict: "an object", list: "a list", str: "a string", int: "an integer",
          float: "a number", bool: "a boolean", type(None): "null"}


def kind_of(value: Any) -> str:
    """What a JSON value is, with its article: ``an object``, ``a list``, ``null``..."""
    return KINDS.get(type(value), f"a {type(value).__name__}")


def get_field(obj: dict[str, Any], key: str, kind: type, where: str, problems: list[str]) -> Any:
    """``obj[key]`` if present and of ``kind`` (bool is not an int here), else None with a
    problem naming dataset.json and ``where``."""
    if key not in obj:
        problems.append(f"{DATASET_JSON}: {where}: missing")
        return None
    value = obj[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        problems.append(f"{DATASET_JSON}: {where}: must be {KINDS[kind]}, got {kind_of(value)}")
        return None
    return value


def matrix_of(value: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """``value`` as a float64 array of ``shape`` with finite entries, else None."""
    if not numbers_only(value):
        return None
    try:
        array = np.array(value, dtype=np.float64)
    except ValueError:  # ragged nesting
        return None
    if array.shape != shape or not np.isfinite(array).all():
        return None
    return array


def numbers_only(value: Any) -> bool:
    """True for a (nested) list whose leaves are all JSON numbers (no bool, string, null)."""
    if isinstance(value, list):
        return all(numbers_only(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def jsonable(value: Any) -> Any:
    """``value`` as dataset.json holds it (tuples become lists, arrays nested lists)."""
    return json.loads(json.dumps(value, default=lambda v: v.tolist()))


def first_difference(stored: Any, expected: Any, where: str, atol: float = POSE_ATOL
                     ) -> str | None:
    """``where.path: stored vs expected`` at the first difference (numbers within ``atol``,
    by default POSE_ATOL, the tolerance of the float64 arithmetic that made them; 0 for values
    copied from the spec, which JSON round-trips exactly), None when they agree."""
    if isinstance(expected, dict):
        if not isinstance(stored, dict) or set(stored) != set(expected):
            return f"{where}: {short(stored)}"
        for key in expected:
            found = first_difference(stored[key], expected[key], f"{where}.{key}", atol)
            if found:
                return found
        return None
    if isinstance(expected, list):
        if not isinstance(stored, list) or len(stored) != len(expected):
            return f"{where}: {short(stored)}"
        for k, (a, b) in enumerate(zip(stored, expected, strict=True)):
            found = first_difference(a, b, f"{where}[{k}]", atol)
            if found:
                return found
        return None
    numbers = (int, float)
    if (isinstance(expected, numbers) and not isinstance(expected, bool)
            and isinstance(stored, numbers) and not isinstance(stored, bool)):
        return None if abs(stored - expected) <= atol else f"{where}: {stored!r}"
    return None if stored == expected and type(stored) is type(expected) else (
        f"{where}: {short(stored)}")


def inside_folder(name: Any) -> bool:
    """True for a relative POSIX path that stays inside the dataset folder."""
    if not isinstance(name, str) or not name or "\\" in name or "\0" in name:
        return False
    path = PurePosixPath(name)
    return not path.is_absolute() and ".." not in path.parts and name == str(path)


def safe_name(name: Any) -> bool:
    """True for one file name (a frame id, which names ``images/<id>.png``): a non-empty
    string that :func:`inside_folder` accepts and that holds no ``/`` (so not ``.`` or
    ``..`` either)."""
    return inside_folder(name) and "/" not in name and name not in (".", "..")


short = shown
"""A value as a problem's message shows it (:func:`omnisynth.core.reporting.shown`)."""
