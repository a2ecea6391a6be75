"""A rendered frame's layers -> the bytes of its files (EXR layers, PNG after the response).

The same function serves every executor, so a frame encoded in the driver's writer thread and
one encoded by a Ray worker on another machine are the same bytes: the EXR is ZIP-compressed
scanlines of float32 channels (OpenEXR, written with every core: the blocks are compressed
independently, so the thread count does not change the bytes), the PNG the camera response
(render.response, by the rule of the dataset format: ``version``, render.dataset_format's
FORMAT_VERSION unless a caller asks for another) with noise seeded by (spec seed, frame index),
encoded by OpenCV.
"""

from __future__ import annotations

import os
import tempfile
from concurrent.futures import Executor, wait
from pathlib import Path

import cv2
import numpy as np

from omnisynth.render.dataset_format import EXR_CHANNELS, FORMAT_VERSION
from omnisynth.render.exr import write_exr_file
from omnisynth.render.response import apply_response
from omnisynth.render.spec_types import DatasetSpec

INTERLEAVED_RGB = "RGB"
"""Optional layer (H, W, 3): R, G, B interleaved, as the renderer has them (its R, G and B
layers are views of it); the PNG's response reads it without stacking the three again."""


class EncodeError(RuntimeError):
    """A frame's layers could not be encoded (the message names the frame)."""


def png_bytes(spec: DatasetSpec, frame_index: int, layers: dict[str, np.ndarray],
              version: int = FORMAT_VERSION) -> bytes:
    """The 8-bit PNG of a frame: response(R, G, B) with noise from rng([seed, frame index]),
    by the response rule of dataset format ``version``."""
    rgb = layers.get(INTERLEAVED_RGB)
    if rgb is None:
        rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
    image = apply_response(rgb, spec.response, np.random.default_rng([spec.seed, frame_index]),
                           version)
    ok, encoded = cv2.imencode(".png", image[..., ::-1])  # OpenCV wants BGR
    if not ok:
        raise EncodeError(f"frame {frame_index:04d}: PNG encoding failed")
    return encoded.tobytes()


def exr_bytes(layers: dict[str, np.ndarray], scratch: str | Path | None = None) -> bytes:
    """The EXR file of a frame's layers (EXR_CHANNELS), as bytes.

    OpenEXR's Python binding writes only to a path, so the file goes through a private
    temporary file in ``scratch`` (default: the system's temporary folder), removed at once.
    """
    fd, name = tempfile.mkstemp(suffix=".exr", prefix=".omnisynth-encode-", dir=scratch)
    os.close(fd)
    try:
        write_exr_file(name, {c: layers[c] for c in EXR_CHANNELS})
        return Path(name).read_bytes()
    finally:
        os.unlink(name)


def encode_frame(spec: DatasetSpec, frame_index: int, layers: dict[str, np.ndarray],
                 helper: Executor | None = None, version: int = FORMAT_VERSION
                 ) -> dict[str, bytes]:
    """``{"exr": bytes, "png": bytes}`` of one frame (see the module docstring); ``version``:
    the dataset format whose response rule makes the PNG (the writer's own by default; the
    bench asks for format 1 to time the rule before).

    With a ``helper`` thread pool the EXR is written there while this thread makes the PNG
    (both release the GIL for their native work: OpenEXR's writer, numpy's sampling and
    OpenCV's encoder), so a frame takes the longer of the two instead of their sum; the bytes
    are the same either way."""
    if helper is None:
        return {"exr": exr_bytes(layers), "png": png_bytes(spec, frame_index, layers, version)}
    exr = helper.submit(exr_bytes, layers)
    try:
        png = png_bytes(spec, frame_index, layers, version)
    except BaseException:
        wait([exr])  # the EXR's temporary file is gone before the error goes on
        raise
    return {"exr": exr.result(), "png": png}
