"""A rendered frame's layers -> the bytes of its files (EXR layers, PNG after the response).

The same function serves every executor, so a frame encoded in the driver's writer thread and
one encoded by a Ray worker on another machine are the same bytes, by the rules of the dataset
format ``version`` (render.dataset_format's FORMAT_VERSION unless a caller asks for another):
the EXR is scanlines of float32 channels compressed as the format says
(render.dataset_format.EXR_COMPRESSION: RLE in format 3, ZIP before; OpenEXR, written with
every core: the blocks are compressed independently, so the thread count does not change the
bytes), the PNG the camera response (render.response, by the format's rule,
render.dataset_format.response_rule) with noise seeded by (spec seed, frame index),
encoded by OpenCV: 8-bit RGB, or one 8-bit channel for a raw Bayer sensor. A response with
auto-exposure also gives the frame's record of it (render.response.auto_exposure, over
:func:`board_mask`), as the JSON bytes ``files["record"]`` the writer adds to the frame record.
"""

from __future__ import annotations

import json
import os
import tempfile
from concurrent.futures import Executor, wait
from pathlib import Path

import cv2
import numpy as np

from omnisynth.render.dataset_format import (
    EXR_CHANNELS,
    EXR_COMPRESSION,
    FORMAT_VERSION,
    VIGNETTING_CHANNEL,
    response_rule,
)
from omnisynth.render.exr import write_exr_file
from omnisynth.render.response import apply_response, auto_exposure
from omnisynth.render.spec_types import DatasetSpec

INTERLEAVED_RGB = "RGB"
"""Optional layer (H, W, 3): R, G, B interleaved, as the renderer has them (its R, G and B
layers are views of it); the PNG's response reads it without stacking the three again."""


class EncodeError(RuntimeError):
    """A frame's layers could not be encoded (the message names the frame)."""


BOARD_PLANE_TOL = 1e-3
"""A first hit within this distance (metres) of a target's plane is on the board
(:func:`board_mask`): far above float32's rounding of positions a few metres away (about
1e-6 m), far below any object the board could stand against."""


def board_mask(spec: DatasetSpec, layers: dict[str, np.ndarray]) -> np.ndarray | None:
    """(H, W) bool: the pixels whose first hit (the ``position`` layers, world frame; no hit
    where ``distance`` is 0) lies on a target's plane (within BOARD_PLANE_TOL) inside the box
    of its object points (its corners' convex hull for a grid): the board where it is seen,
    parts another object hides excluded. None without geometry layers."""
    if not all(name in layers for name in ("distance", "position.X", "position.Y",
                                           "position.Z")):
        return None
    position = np.stack([layers["position.X"], layers["position.Y"], layers["position.Z"]],
                        axis=-1).astype(np.float64)
    hit = layers["distance"] > 0
    board = np.zeros(hit.shape, dtype=bool)
    for placed in spec.targets:
        pose = np.asarray(placed.T_world_target, dtype=np.float64)
        local = (position - pose[:3, 3]) @ pose[:3, :3]  # R^T (X - t), row by row
        corners = placed.board.object_points()[:, :2]
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        board |= (hit & (np.abs(local[..., 2]) <= BOARD_PLANE_TOL)
                  & np.all((local[..., :2] >= lo) & (local[..., :2] <= hi), axis=-1))
    return board


def _interleaved(layers: dict[str, np.ndarray]) -> np.ndarray:
    """The frame's (H, W, 3) linear RGB."""
    rgb = layers.get(INTERLEAVED_RGB)
    if rgb is None:
        rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
    return rgb


def frame_exposure(spec: DatasetSpec, layers: dict[str, np.ndarray]
                   ) -> tuple[float | None, dict | None]:
    """With auto-exposure, the frame's k and ``auto_exposure`` record
    (render.response.auto_exposure over :func:`board_mask`); else (None, None)."""
    if spec.response.auto_exposure is None:
        return None, None
    return auto_exposure(_interleaved(layers), board_mask(spec, layers), spec.response)


def png_and_record(spec: DatasetSpec, frame_index: int, layers: dict[str, np.ndarray],
                   version: int = FORMAT_VERSION) -> tuple[bytes, dict | None]:
    """:func:`png_bytes` at the frame's auto-exposure and its record (:func:`frame_exposure`;
    None without auto-exposure)."""
    exposure, record = frame_exposure(spec, layers)
    return png_bytes(spec, frame_index, layers, version, exposure=exposure), record


def png_bytes(spec: DatasetSpec, frame_index: int, layers: dict[str, np.ndarray],
              version: int = FORMAT_VERSION, exposure: float | None = None) -> bytes:
    """The 8-bit PNG of a frame: response(R, G, B) with noise from rng([seed, frame index]),
    by the response rule of dataset format ``version``; ``exposure``: the frame's k instead of
    the response's (its auto-exposure, :func:`frame_exposure`). ``frame_index`` is the frame's
    random stream (render.scene.Frame.stream: pose index x rig size + the camera's place), so
    the camera whose fixed pattern it is, :func:`pattern_camera`, follows from it."""
    image = apply_response(_interleaved(layers), spec.response,
                           np.random.default_rng([spec.seed, frame_index]),
                           response_rule(version),
                           exposure=exposure, pattern_seed=spec.seed,
                           pattern_camera=pattern_camera(spec, frame_index))
    ok, encoded = cv2.imencode(".png", image if image.ndim == 2 else image[..., ::-1])  # BGR
    if not ok:
        raise EncodeError(f"frame {frame_index:04d}: PNG encoding failed")
    return encoded.tobytes()


def pattern_camera(spec: DatasetSpec, stream: int) -> int:
    """The place in the rig (0 for one camera) of the camera whose frame has random stream
    ``stream`` (render.scene.frame_stream: index x rig size + place): stream mod rig size,
    the camera whose own fixed pattern the frame's PNG carries (render.response)."""
    return stream % len(spec.frame_cameras)


def exr_bytes(layers: dict[str, np.ndarray], scratch: str | Path | None = None,
              version: int = FORMAT_VERSION) -> bytes:
    """The EXR file of a frame's layers (EXR_CHANNELS, and ``vignetting`` where the layers
    have it: render.dataset_format.exr_channels), as bytes, compressed as dataset format
    ``version`` says (render.dataset_format.EXR_COMPRESSION).

    OpenEXR's Python binding writes only to a path, so the file goes through a private
    temporary file in ``scratch`` (default: the system's temporary folder), removed at once.
    """
    fd, name = tempfile.mkstemp(suffix=".exr", prefix=".omnisynth-encode-", dir=scratch)
    os.close(fd)
    try:
        names = EXR_CHANNELS + ((VIGNETTING_CHANNEL,) if VIGNETTING_CHANNEL in layers else ())
        write_exr_file(name, {c: layers[c] for c in names}, EXR_COMPRESSION[version])
        return Path(name).read_bytes()
    finally:
        os.unlink(name)


def encode_frame(spec: DatasetSpec, frame_index: int, layers: dict[str, np.ndarray],
                 helper: Executor | None = None, version: int = FORMAT_VERSION
                 ) -> dict[str, bytes]:
    """``{"exr": bytes, "png": bytes}`` of one frame (see the module docstring; with
    auto-exposure also ``"record"``, see :func:`_record_file`); ``version``:
    the dataset format whose rules make the files (the writer's own by default; the bench
    asks for formats 1 and 2 to time the rules before).

    With a ``helper`` thread pool the EXR is written there while this thread makes the PNG
    (both release the GIL for their native work: OpenEXR's writer, numpy's sampling and
    OpenCV's encoder), so a frame takes the longer of the two instead of their sum; the bytes
    are the same either way."""
    if helper is None:
        exposure, record = frame_exposure(spec, layers)
        png = png_bytes(spec, frame_index, layers, version, exposure)
        return {"exr": exr_bytes(layers, version=version), "png": png, **_record_file(record)}
    exr = helper.submit(exr_bytes, layers, None, version)
    try:
        exposure, record = frame_exposure(spec, layers)
        png = png_bytes(spec, frame_index, layers, version, exposure)
    except BaseException:
        wait([exr])  # the EXR's temporary file is gone before the error goes on
        raise
    return {"exr": exr.result(), "png": png, **_record_file(record)}


def _record_file(record: dict | None) -> dict[str, bytes]:
    """``{"record": JSON bytes}`` of the frame record's ``auto_exposure`` entry (bytes like
    the files, so every executor carries it), or nothing."""
    if record is None:
        return {}
    return {"record": json.dumps({"auto_exposure": record}).encode()}
