"""Render a spec into a dataset folder: EXR layers, PNG images and exact ground truth.

Layout of a dataset folder::

    dataset.json          camera (OpenCV and Kalibr forms), frames with poses and target truth,
                          spec, seed, software versions, sha256 of every file; written last
    images/NNNN.png       8-bit image after the camera response (render.response)
    exr/NNNN.exr          linear layers: R, G, B (radiance, box-filtered, ``spp`` samples);
                          distance (metres along the ray from the projection centre),
                          position.X/Y/Z (world, metres), normal.X/Y/Z (world, shading normal),
                          valid (1 inside the model's valid region, else 0). The geometry layers
                          are the hit of the ray through each pixel's centre (one sample);
                          0 where the ray hits nothing or the pixel is invalid.
    frames/NNNN.json      the frame's entry with its files' sha256, written after both files

Every file is written to a temporary name and renamed, and a frame's JSON is written only
after its images, so an interrupted run never leaves a frame that looks complete. Running the
same command again skips frames whose JSON matches the run's key and whose files match their
checksums; ``dataset.json`` appears only when every frame is done.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth import __version__
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.exr import write_exr
from omnisynth.render.response import apply_response
from omnisynth.render.scene import (
    Frame,
    build_frames,
    centre_sampler,
    motion_records,
    omnidir_sensor_dict,
    scene_dict,
)
from omnisynth.render.spec import VARIANTS, DatasetSpec, SpecError
from omnisynth.reporting import prepare_output_folder

FORMAT_VERSION = 1
EXR_CHANNELS = ("R", "G", "B", "distance", "position.X", "position.Y", "position.Z",
                "normal.X", "normal.Y", "normal.Z", "valid")


class DatasetError(RuntimeError):
    """The dataset cannot be written (folder, resume conflict); the message says why."""


@dataclasses.dataclass(frozen=True)
class Overrides:
    """Command-line overrides of a spec (None keeps the spec's value)."""

    frames: int | None = None
    spp: int | None = None
    seed: int | None = None
    resolution: tuple[int, int] | None = None
    variant: str | None = None


def apply_overrides(spec: DatasetSpec, o: Overrides) -> DatasetSpec:
    """The spec with the command line's values; a resolution scales the intrinsics."""
    render = spec.render
    if o.spp is not None:
        if o.spp < 1:
            raise SpecError(f"--spp: must be an integer >= 1, got {o.spp}")
        render = dataclasses.replace(render, spp=o.spp)
    if o.variant is not None:
        if o.variant not in VARIANTS:
            raise SpecError(f"--variant: must be one of {', '.join(VARIANTS)}, got {o.variant!r}")
        render = dataclasses.replace(render, variant=o.variant)
    camera = spec.camera
    if o.resolution is not None:
        w, h = o.resolution
        if w < 1 or h < 1:
            raise SpecError(f"--resolution: width and height must be >= 1, got {w}x{h}")
        camera = camera.scaled(w, h)
    seed = spec.seed if o.seed is None else o.seed
    if seed < 0:
        raise SpecError(f"--seed: must be >= 0, got {seed}")
    return dataclasses.replace(spec, render=render, camera=camera, seed=seed)


# ---------------------------------------------------------------------------------------------
# files
# ---------------------------------------------------------------------------------------------


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


def _prepare_folder(out: Path) -> None:
    prepare_output_folder(out, subfolders=("images", "exr", "frames"))


# ---------------------------------------------------------------------------------------------
# ground truth
# ---------------------------------------------------------------------------------------------


def camera_record(camera: UnifiedCamera) -> dict[str, Any]:
    """The ``camera`` entry of dataset.json (OpenCV form, parameters by name, Kalibr form)."""
    record: dict[str, Any] = {
        "model": UnifiedCamera.MODEL, "width": camera.width, "height": camera.height,
        "K": camera.K.tolist(), "D": camera.D.tolist(), "xi": camera.xi,
        "parameters": camera.to_dict(),
        "pixel_convention": "OpenCV: (0, 0) is the centre of the top-left pixel",
        "frame_convention": "OpenCV: x right, y down, z forward; metres",
    }
    record["kalibr"] = camera.to_kalibr() if camera.s == 0.0 else None
    return record


def frame_record(frame: Frame) -> dict[str, Any]:
    return {
        "id": frame.id,
        "image": f"images/{frame.id}.png",
        "exr": f"exr/{frame.id}.exr",
        "T_cam_world": frame.T_cam_world.tolist(),
        "T_world_cam": frame.T_world_cam.tolist(),
        "targets": [
            {"id": t.id, "T_cam_target": t.T_cam_target.tolist(),
             "object_points": t.object_points.tolist(),
             "corners_px": [[None, None] if not ok else p.tolist()
                            for p, ok in zip(t.corners_px, t.corners_valid, strict=True)],
             "corners_valid": t.corners_valid.tolist()}
            for t in frame.targets
        ],
    }


def software_versions() -> dict[str, str]:
    import drjit
    import mitsuba

    return {"python": platform.python_version(), "numpy": np.__version__,
            "mitsuba": mitsuba.__version__, "drjit": drjit.__version__, "opencv": cv2.__version__,
            "omnisynth": __version__, "omnisynth_format": str(FORMAT_VERSION)}


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


def run_key(spec: DatasetSpec, versions: dict[str, str]) -> str:
    """Hash of everything that determines the images: spec, effective settings, software."""
    payload = {"spec": _json_safe(spec.source), "camera": spec.camera.to_dict(),
               "render": dataclasses.asdict(spec.render), "seed": spec.seed,
               "versions": versions}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------------


class FrameRenderer:
    """Holds the loaded scene and renders one frame's RGB and geometry layers."""

    def __init__(self, spec: DatasetSpec) -> None:
        import mitsuba as mi

        if spec.render.variant not in mi.variants():
            raise DatasetError(f"render.variant: {spec.render.variant!r} is not available in this "
                               f"Mitsuba build; available: {', '.join(mi.variants())}")
        try:
            mi.set_variant(spec.render.variant)
        except Exception as err:  # a CUDA variant without a GPU, for instance
            raise DatasetError(f"render.variant: cannot use {spec.render.variant!r} ({err})"
                               ) from None
        from omnisynth import render

        render.register()
        self.mi = mi
        self.spec = spec
        self.scene = mi.load_dict(scene_dict(spec))
        self.geometry = mi.load_dict({"type": "aov",
                                      "aovs": "dd:depth,pp:position,nn:sh_normal"})
        grid = spec.camera.pixel_grid()
        self.valid = spec.camera.unproject(grid)[1].astype(np.float32)

    def render(self, frame: Frame, geometry: bool = True) -> dict[str, np.ndarray]:
        """RGB (and, unless ``geometry`` is False, the geometry layers) of one frame."""
        mi, spec = self.mi, self.spec
        sampler = {"type": "independent", "sample_count": spec.render.spp}
        sensor = mi.load_dict(omnidir_sensor_dict(spec.camera, frame.T_world_cam, sampler))
        seed = (spec.seed * 100003 + frame.index) % 2**32  # Mitsuba takes a 32-bit seed
        rgb = np.array(mi.render(self.scene, sensor=sensor, seed=seed))
        if not geometry:
            return {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2]}
        centre = mi.load_dict(omnidir_sensor_dict(spec.camera, frame.T_world_cam,
                                                  centre_sampler()))
        geo = np.array(mi.render(self.scene, sensor=centre, integrator=self.geometry))
        layers = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2], "distance": geo[..., 0]}
        for k, axis in enumerate("XYZ"):
            layers[f"position.{axis}"] = geo[..., 1 + k]
            layers[f"normal.{axis}"] = geo[..., 4 + k]
        layers["valid"] = self.valid
        return layers


def _complete_frame(out: Path, frame_id: str, key: str) -> dict[str, Any] | None:
    """The frame's sidecar entry if it belongs to this run and its files match their sha256."""
    sidecar = out / "frames" / f"{frame_id}.json"
    try:
        entry = json.loads(sidecar.read_text())
    except (OSError, ValueError):
        return None
    if entry.get("run_key") != key:
        return None
    for name in ("image", "exr"):
        path = out / entry[name]
        if not path.is_file() or sha256_file(path) != entry["sha256"][entry[name]]:
            return None
    return entry


def _check_not_other_dataset(out: Path, key: str, overwrite: bool) -> None:
    """Refuse to mix frames of another run into ``out`` unless told to overwrite."""
    if overwrite:
        return
    for sidecar in sorted((out / "frames").glob("*.json")):
        try:
            other = json.loads(sidecar.read_text()).get("run_key")
        except (OSError, ValueError):
            continue
        if other != key:
            raise DatasetError(
                f"--out {out}: holds frames of a different spec or settings ({sidecar.name}); "
                "choose another folder or pass --overwrite to replace them")


def write_frame(out: Path, spec: DatasetSpec, renderer: FrameRenderer, frame: Frame, key: str
                ) -> dict[str, Any]:
    """Render one frame and write its EXR, its PNG and (last) its sidecar; returns the entry.

    The PNG carries the camera response with noise seeded by (spec seed, frame index).
    """
    layers = renderer.render(frame)
    record = frame_record(frame)
    write_exr(out / record["exr"], {name: layers[name] for name in EXR_CHANNELS})
    rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
    png = apply_response(rgb, spec.response, np.random.default_rng([spec.seed, frame.index]))
    ok, encoded = cv2.imencode(".png", png[..., ::-1])
    if not ok:
        raise DatasetError(f"frame {frame.id}: PNG encoding failed")
    atomic_write_bytes(out / record["image"], encoded.tobytes())
    record["sha256"] = {record[n]: sha256_file(out / record[n]) for n in ("image", "exr")}
    record["run_key"] = key
    atomic_write_json(out / "frames" / f"{frame.id}.json", record)
    return record


def dataset_record(spec: DatasetSpec, records: list[dict[str, Any]], versions: dict[str, str],
                   key: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """dataset.json's content from the frames' entries (see the module docstring)."""
    return {
        "format": "omnisynth-dataset", "format_version": FORMAT_VERSION,
        "name": spec.name, "description": spec.description, "seed": spec.seed,
        "camera": camera_record(spec.camera),
        "render": {**dataclasses.asdict(spec.render),
                   "rgb": "path tracer, box pixel filter, independent sampler",
                   "geometry_layers": "one ray through each pixel centre",
                   "exr_channels": list(EXR_CHANNELS)},
        "response": dataclasses.asdict(spec.response),
        "targets": [{"id": t.board.id, "type": "checkerboard",
                     "inner_corners": list(t.board.inner_corners),
                     "square_size": t.board.square_size, "border": t.board.border,
                     "T_world_target": t.T_world_target.tolist()} for t in spec.targets],
        "frames": [{k: v for k, v in r.items() if k not in ("sha256", "run_key")}
                   for r in records],
        "motions": [m for m in motion_records(spec)
                    if {m["first"], m["second"]} <= {r["id"] for r in records}],
        "files": {name: digest for r in records for name, digest in r["sha256"].items()},
        "spec": _json_safe(spec.source),
        "software": versions,
        "command": " ".join(sys.argv),
        "run_key": key,
        **(extra or {}),
    }


def write_dataset(spec: DatasetSpec, out: Path, frame_limit: int | None = None,
                  overwrite: bool = False,
                  progress: Callable[[int, int, str], None] | None = None,
                  extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Render ``spec`` into ``out`` (resumable) and return the dataset.json content.

    ``progress(done, total, status)`` is called after each frame (status: rendered/skipped);
    ``extra`` entries are added to dataset.json (a navigation memory's key images, say).
    """
    frames = build_frames(spec)
    if frame_limit is not None:
        if frame_limit < 1:
            raise SpecError(f"--frames: must be an integer >= 1, got {frame_limit}")
        frames = frames[:frame_limit]
    out = Path(out)
    _prepare_folder(out)
    versions = software_versions()
    key = run_key(spec, versions)
    _check_not_other_dataset(out, key, overwrite)
    (out / "dataset.json").unlink(missing_ok=True)  # only a finished run has one

    renderer: FrameRenderer | None = None
    records = []
    for done, frame in enumerate(frames, start=1):
        entry = _complete_frame(out, frame.id, key)
        status = "skipped"
        if entry is None:
            (out / "frames" / f"{frame.id}.json").unlink(missing_ok=True)
            renderer = renderer or FrameRenderer(spec)
            entry, status = write_frame(out, spec, renderer, frame, key), "rendered"
        records.append(entry)
        if progress:
            progress(done, len(frames), status)
    dataset = dataset_record(spec, records, versions, key, extra)
    atomic_write_json(out / "dataset.json", dataset)
    return dataset
