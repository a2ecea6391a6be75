"""Checks before a render touches a file: does a frame fit the free memory, can the variant run.

A W x H frame needs about BASE_MEMORY + BYTES_PER_PIXEL W H bytes rendering in one thread and
BASE_MEMORY + PIPELINE_BYTES_PER_PIXEL W H with the writer thread (measured, below); the free
memory is /proc/meminfo's MemAvailable. The disk's free space is reported, not predicted: when
a write fails with ENOSPC the message gives what the remaining frames need.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core import interrupts
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.dataset_format import EXR_CHANNELS, DatasetError

BYTES_PER_PIXEL = 280
"""Peak memory a frame needs per pixel while rendering in one thread, bytes. Measured here
(llvm_ad_rgb, scenes/orifl190_calib.toml, peak RSS less that at 640x480): 225 B/px at
2048x2048 with 1 and with 32 spp (the same: Dr.Jit keeps the path state of a sample in
registers, not per sample in memory); 280 leaves 25 % for other scenes."""

PIPELINE_BYTES_PER_PIXEL = 390
"""The same with the writer thread (up to three frames in flight: one rendering, one queued,
one encoded): measured 310 B/px at 4096x4096 (5.3 GB peak); 390 leaves 25 %. Where that does
not fit the free memory the local executor writes in the rendering thread instead (the bytes
are the same either way)."""

BASE_MEMORY = 400 * 2**20
"""Memory a render needs besides its pixels (Mitsuba, Dr.Jit and the LLVM JIT): measured peak
RSS 192 MB at 640x480, rounded up to cover other variants."""


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes (None where there is no such file)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def fits_pipelined(width: int, height: int) -> bool:
    """Whether a W x H frame fits the free memory with the writer thread (three in flight)."""
    free = available_memory()
    return free is None or BASE_MEMORY + PIPELINE_BYTES_PER_PIXEL * width * height <= free


def check_memory(width: int, height: int, where: str = "camera.width x camera.height") -> None:
    """DatasetError before allocating when a W x H frame cannot fit the free memory."""
    need = BASE_MEMORY + BYTES_PER_PIXEL * width * height
    free = available_memory()
    if free is not None and need > free:
        raise DatasetError(
            f"{where}: a {width}x{height} frame needs about {need / 2**30:.1f} GiB of memory to "
            f"render, {free / 2**30:.1f} GiB is available; choose a smaller resolution")


def disk_full_message(out: Path, name: str, frame_bytes: float, remaining: int) -> str:
    """The one line for ENOSPC: what was being written and how much space the rest needs."""
    free = shutil.disk_usage(out).free
    need = frame_bytes * remaining
    return (f"--out {out}: disk full while writing {name}; the {remaining} remaining frame(s) "
            f"need about {need / 2**20:.0f} MiB ({frame_bytes / 2**20:.1f} MiB a frame), "
            f"{free / 2**20:.0f} MiB is free; free space and run the same command again "
            "(finished frames are kept)")


def frame_bytes_estimate(camera: UnifiedCamera, records: list[dict[str, Any]], out: Path
                         ) -> float:
    """Bytes of one frame's files: the mean of the frames written so far, else uncompressed
    EXR layers (4 bytes x 11 channels) plus an uncompressed PNG (3 bytes) per pixel."""
    sizes = []
    for r in records[-5:]:
        try:
            sizes.append(sum((out / n).stat().st_size for n in (r["image"], r["exr"])))
        except OSError:
            pass
    return float(np.mean(sizes)) if sizes else camera.width * camera.height * (
        4 * len(EXR_CHANNELS) + 3)


def cuda_available() -> bool:
    """Whether Dr.Jit can use a CUDA device here (a GPU, its driver and libcuda)."""
    import drjit as dr  # heavy: only when a variant is checked

    try:
        return bool(dr.has_backend(dr.JitBackend.CUDA))
    except Exception:  # an old or broken driver: no usable GPU
        return False


def check_variant(variant: str) -> None:
    """DatasetError unless Mitsuba offers ``variant`` here and it can be set (a CUDA variant
    needs a GPU and driver); imports Mitsuba."""
    with interrupts.native_section():
        import mitsuba as mi  # heavy: only when a variant is checked

        if variant not in mi.variants():
            raise DatasetError(f"render.variant: {variant!r} is not available in this Mitsuba "
                               f"build; available: {', '.join(mi.variants())}")
        if variant.startswith("cuda_") and not cuda_available():
            raise DatasetError(
                f"render.variant: {variant!r} needs an NVIDIA GPU with a CUDA driver, and "
                "none is available here (Dr.Jit finds no CUDA device); use 'llvm_ad_rgb' "
                "(the CPU, the default)")
        try:
            mi.set_variant(variant)
        except Exception as err:  # a CUDA variant without a GPU, for instance
            message = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
            raise DatasetError(f"render.variant: cannot use {variant!r} here ({message})"
                               ) from None

