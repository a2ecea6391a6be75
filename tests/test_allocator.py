"""render/allocator.py: freed frame-sized blocks stay in the process (glibc only)."""

from __future__ import annotations

import platform
import resource

import numpy as np
import pytest

from omnisynth.render.allocator import MMAP_THRESHOLD_BYTES, retain_freed_memory

glibc_only = pytest.mark.skipif(platform.libc_ver()[0] != "glibc",
                                reason="mallopt thresholds are glibc's")


def _faults_of_frames(megabytes: int, frames: int = 5) -> int:
    """Minor page faults of ``frames`` allocate-touch-free cycles of one array."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(frames):
        block = np.ones(megabytes << 17)  # float64: megabytes MiB, every page touched
        del block
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


@glibc_only
def test_a_freed_frame_array_is_reused_without_page_faults():
    retain_freed_memory()
    size_mb = 40  # above glibc's largest dynamic mmap threshold (32 MiB), below ours
    assert size_mb << 20 < MMAP_THRESHOLD_BYTES
    _faults_of_frames(size_mb, 1)  # the first allocation faults its pages in once
    # 40 MiB of 4 KiB pages is 10240 faults a cycle when glibc gives the block back; reused,
    # the cycles fault (almost) nothing. Half a cycle's faults is the bound.
    assert _faults_of_frames(size_mb) < (size_mb << 20) // 4096 // 2


@glibc_only
def test_retain_freed_memory_is_set_once_and_says_so():
    assert retain_freed_memory() is True
    assert retain_freed_memory() is True  # cached: one mallopt per process
