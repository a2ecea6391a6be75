"""Reading a file a user names, bounded: a regular file of at most a stated size.

``st_size`` is 0 for a FIFO or a device, so a size check alone would read ``/dev/zero`` until
memory runs out; the kind of file is checked first, on the descriptor that is then read (opened
non-blocking, so opening a FIFO with no writer does not hang, and ``fstat`` so a file swapped
between the check and the read is still the one checked), and the read itself stops one byte
past the cap.

Text and JSON readers on top refuse what the parsers behind them would turn into a hang or a
traceback: bytes that are not UTF-8, NUL characters (``ValueError: embedded null byte`` from
every path a NUL reaches) and nesting deeper than a stated depth (``RecursionError`` in
``json``).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

MAX_NESTING = 64
"""Deepest nesting of lists and objects a JSON file omnisynth reads may have (a dataset.json
is 5 deep); deeper is refused before any caller walks it."""


class UnreadableFileError(ValueError):
    """The file cannot be read as asked; the message says why (without the path: the caller
    names the file as its user knows it)."""


def _capped_blocks(path: str | Path, cap: int) -> Iterator[bytes]:
    """The blocks (at most 1 MiB each) of regular file ``path``, read through one descriptor:
    opened non-blocking (a FIFO with no writer does not hang), its kind and size checked on
    that descriptor (``fstat``), and UnreadableFileError (missing, not a regular file, or
    more than ``cap`` bytes, also where the file grows while it is read) instead of a block
    past the cap."""
    if "\x00" in str(path):
        raise UnreadableFileError("its name holds a NUL byte")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as err:
        raise UnreadableFileError(f"cannot be read ({err.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise UnreadableFileError("not a regular file")
        if info.st_size > cap:
            raise UnreadableFileError(f"{info.st_size} bytes, more than {_size(cap)}")
        size = 0
        while chunk := os.read(fd, min(cap + 1 - size, 1 << 20)):
            size += len(chunk)
            if size > cap:
                raise UnreadableFileError(f"more than {_size(cap)}")
            yield chunk
    except OSError as err:
        raise UnreadableFileError(f"cannot be read ({err.strerror})") from None
    finally:
        os.close(fd)


def read_capped(path: str | Path, cap: int) -> bytes:
    """The bytes of regular file ``path`` if it holds at most ``cap`` bytes, else
    UnreadableFileError (missing, not a regular file, or too large)."""
    return b"".join(_capped_blocks(path, cap))


def read_text_capped(path: str | Path, cap: int) -> str:
    """The UTF-8 text of regular file ``path`` (at most ``cap`` bytes), refusing NUL bytes."""
    data = read_capped(path, cap)
    nul = data.find(b"\x00")
    if nul >= 0:
        raise UnreadableFileError(f"holds a NUL byte (at byte {nul})")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise UnreadableFileError(f"not UTF-8 text (byte {err.start})") from None


def load_json_capped(path: str | Path, cap: int, max_depth: int = MAX_NESTING) -> Any:
    """The JSON value of regular file ``path`` (at most ``cap`` bytes, nesting at most
    ``max_depth`` deep), else UnreadableFileError saying which rule it breaks."""
    return parse_json_bounded(read_text_capped(path, cap), max_depth)


def parse_json_bounded(text: str, max_depth: int = MAX_NESTING) -> Any:
    """``json.loads(text)`` refusing nesting deeper than ``max_depth`` (checked on the text
    before parsing, so the parser never recurses that far) and a NUL character."""
    if "\x00" in text:
        raise UnreadableFileError("holds a NUL character")
    if nesting_depth(text) > max_depth:
        raise UnreadableFileError(f"nested more than {max_depth} deep")
    try:
        return json.loads(text)
    except RecursionError:  # not reached after the depth check; kept as the last guard
        raise UnreadableFileError(f"nested more than {max_depth} deep") from None
    except json.JSONDecodeError as err:
        raise UnreadableFileError(
            f"not JSON (line {err.lineno}, column {err.colno}: {err.msg})") from None


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')


def nesting_depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` in JSON text, strings left out: the strings are
    cut by one regular expression and the brackets counted by a cumulative sum (NumPy), so
    a file of hundreds of MiB is measured in about a second, not a Python loop's minutes. A
    malformed text gets some number; its parser refuses it."""
    code = np.frombuffer(_JSON_STRING.sub("", text).encode("utf-8"), dtype=np.uint8)
    if not len(code):
        return 0
    step = (np.isin(code, (ord("["), ord("{"))).astype(np.int64)
            - np.isin(code, (ord("]"), ord("}"))))
    return int(max(0, np.cumsum(step).max()))


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 else f"{n >> 10} KiB"


def sha256_capped(path: str | Path, cap: int) -> tuple[str, int]:
    """(sha256 hex digest, size in bytes) of regular file ``path`` if it holds at most ``cap``
    bytes, else UnreadableFileError; the same checks as :func:`read_capped`, but streamed in
    1 MiB blocks, so a file of gigabytes (a mesh, a texture) is hashed without being held in
    memory."""
    digest, size = hashlib.sha256(), 0
    for chunk in _capped_blocks(path, cap):
        digest.update(chunk)
        size += len(chunk)
    return digest.hexdigest(), size
