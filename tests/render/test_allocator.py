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


def test_retain_freed_memory_sets_both_thresholds_once_per_process(monkeypatch):
    """The first call sets M_MMAP_THRESHOLD and M_TRIM_THRESHOLD through mallopt; later calls
    do not call mallopt again (a fake libc counts the calls), and a failed mallopt says so."""
    calls = []

    class FakeMallopt:  # a ctypes function: argtypes and restype are set on it
        def __init__(self, result):
            self.result = result

        def __call__(self, parameter, value):
            calls.append((parameter, value))
            return self.result

    class FakeLibc:
        def __init__(self, result):
            self.mallopt = FakeMallopt(result)

    class FakeLibcLoader:
        def __init__(self, result):
            self.libc = FakeLibc(result)

        def __call__(self, name):
            return self.libc

    from omnisynth.render import allocator

    monkeypatch.setattr(allocator.ctypes, "CDLL", FakeLibcLoader(1))
    retain_freed_memory.cache_clear()
    try:
        assert retain_freed_memory() is True
        assert retain_freed_memory() is True
        assert calls == [(allocator.M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
                         (allocator.M_TRIM_THRESHOLD, allocator.TRIM_THRESHOLD_BYTES)]
        monkeypatch.setattr(allocator.ctypes, "CDLL", FakeLibcLoader(0))  # mallopt refuses
        retain_freed_memory.cache_clear()
        assert retain_freed_memory() is False
    finally:
        monkeypatch.undo()
        retain_freed_memory.cache_clear()
        retain_freed_memory()  # the real thresholds again, as the rest of the process expects
