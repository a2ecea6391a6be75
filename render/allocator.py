"""Keep freed memory in the process while frames render (glibc's malloc, Linux).

A frame's layers and the response's temporaries are a dozen arrays of 1 to 8 MiB each (at
640x480), allocated and freed once per frame. glibc serves a block of at least
``M_MMAP_THRESHOLD`` (dynamic, at most 32 MiB) with its own ``mmap`` and gives the pages back
to the kernel when it is freed, and trims a heap whose free top exceeds ``M_TRIM_THRESHOLD``;
the next frame's arrays then fault every page back in, zeroed by the kernel. Measured on the
default calibration spec (25 frames, 640x480): 88,000 minor page faults, 0.35-0.45 s of system
time and ``clear_page`` at 1.6 % of the CPU samples; with :func:`retain_freed_memory`, 30,000
faults and 0.12-0.15 s. The pixels are the same: only where the bytes live changes.

The peak stays that of one frame in flight: a block that is freed is reused by the next
frame's array of the same size. Blocks above ``MMAP_THRESHOLD_BYTES`` (frames over about
2 megapixels) still come from ``mmap``.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
"""mallopt(3) parameter numbers (glibc's malloc.h)."""

MMAP_THRESHOLD_BYTES = 64 << 20
"""Blocks below this come from the heap and stay there when freed (a 640x480 float64 RGB
array is 7 MiB; a 4096x4096 float32 channel is 64 MiB)."""
TRIM_THRESHOLD_BYTES = 1 << 30
"""Free memory at the top of a heap that glibc keeps instead of returning it."""


@functools.cache
def retain_freed_memory() -> bool:
    """Set the two thresholds once per process; False where the C library is not glibc (the
    call then changes nothing)."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
                and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
