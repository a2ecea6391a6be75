"""Multi-layer OpenEXR files: write atomically (ZIP or RLE scanlines), read back as named
float32 channels."""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

import numpy as np
import OpenEXR

from omnisynth.core import faults

COMPRESSIONS = {"zip": OpenEXR.ZIP_COMPRESSION, "rle": OpenEXR.RLE_COMPRESSION}
"""The compressions a dataset's EXRs use, by name (render.dataset_format.EXR_COMPRESSION gives
each format's): both lossless and readable by every OpenEXR since 1.0."""


def use_all_cores() -> None:
    """Let OpenEXR compress with one thread per core (it defaults to none: the caller's thread
    does all the work). Blocks are compressed independently and written in order, so the
    file's bytes do not depend on the thread count (tests/render/test_executors.py checks it)."""
    n = os.cpu_count() or 1
    if OpenEXR.global_thread_count() != n:
        OpenEXR.set_global_thread_count(n)


def write_exr_file(path: str | Path, channels: dict[str, np.ndarray],
                   compression: str = "zip") -> None:
    """Write float32 channels (H, W) as scanlines compressed by ``compression`` (a name of
    :data:`COMPRESSIONS`), straight to ``path``.

    A full disk, which OpenEXR reports as a generic error, is raised as OSError(ENOSPC).
    """
    use_all_cores()
    header = {"compression": COMPRESSIONS[compression], "type": OpenEXR.scanlineimage}
    data = {name: np.ascontiguousarray(arr, dtype=np.float32) for name, arr in channels.items()}
    try:
        OpenEXR.File(header, data).write(str(path))
    except Exception as err:  # OpenEXR reports a full disk as a generic error
        raw = sum(a.nbytes for a in data.values())
        if shutil.disk_usage(Path(path).parent).free < raw:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from err
        raise


def write_exr(path: Path, channels: dict[str, np.ndarray], compression: str = "zip") -> None:
    """Write float32 channels (H, W) to ``path`` through a temporary file and a rename
    (:func:`write_exr_file`)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.exr")
    try:
        faults.checkpoint(f"write {tmp.name}")
        write_exr_file(tmp, channels, compression)
        faults.checkpoint(f"rename {tmp.name} -> {path.name}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def exr_compression(path: str | Path) -> str:
    """The name (:data:`COMPRESSIONS`) of an EXR file's compression, or OpenEXR's own name of
    another one (lower case, ``_compression`` left off)."""
    with OpenEXR.File(str(path), header_only=True) as exr:
        compression = exr.header()["compression"]
    for name, value in COMPRESSIONS.items():
        if compression == value:
            return name
    return str(getattr(compression, "name", compression)).lower().removesuffix("_compression")


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """All channels of an EXR file as float32 arrays (H, W), by their own names.

    The OpenEXR bindings group R, G, B (and A) into one (H, W, 3) entry named "RGB"; it is
    split back into single channels here (views of it: :func:`read_exr_rgb` gives it whole).
    """
    return read_exr_rgb(path)[0]


def read_exr_rgb(path: str | Path) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
    """:func:`read_exr`'s channels and, where the file's R, G, B came as OpenEXR's one "RGB"
    entry, that (H, W, 3) float32 array (R, G, B interleaved, as the renderer has them; the
    R, G, B channels are its views), else None: a caller that wants them interleaved (the
    camera response) need not stack them again."""
    out, rgb = {}, None
    with OpenEXR.File(str(path)) as exr:
        for name, ch in exr.channels().items():
            pixels = np.asarray(ch.pixels, dtype=np.float32)
            if pixels.ndim == 3 and len(name) == pixels.shape[2]:
                out.update({letter: pixels[..., k] for k, letter in enumerate(name)})
                if name == "RGB":
                    rgb = pixels
            else:
                out[name] = pixels
    return out, rgb
