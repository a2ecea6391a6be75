"""Reading a file a user names, bounded: a regular file of at most a stated size.

``st_size`` is 0 for a FIFO or a device, so a size check alone would read ``/dev/zero`` until
memory runs out; the kind of file is checked first, and the read itself stops one byte past
the cap.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


class UnreadableFileError(ValueError):
    """The file cannot be read as asked; the message says why (without the path: the caller
    names the file as its user knows it)."""


def read_capped(path: str | Path, cap: int) -> bytes:
    """The bytes of regular file ``path`` if it holds at most ``cap`` bytes, else
    UnreadableFileError (missing, not a regular file, or too large)."""
    try:
        info = os.stat(path)
    except OSError as err:
        raise UnreadableFileError(f"cannot be read ({err.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        raise UnreadableFileError("not a regular file")
    if info.st_size > cap:
        raise UnreadableFileError(f"{info.st_size} bytes, more than {_size(cap)}")
    try:
        with open(path, "rb") as f:
            data = f.read(cap + 1)
    except OSError as err:
        raise UnreadableFileError(f"cannot be read ({err.strerror})") from None
    if len(data) > cap:
        raise UnreadableFileError(f"more than {_size(cap)}")
    return data


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 else f"{n >> 10} KiB"
