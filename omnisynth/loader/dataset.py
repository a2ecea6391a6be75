"""A rendered dataset folder as numpy arrays: :func:`load` -> :class:`Dataset` -> :class:`Frame`.

Units and frames (README, "Conventions"): metres, OpenCV pixels (the centre of the top-left
pixel is (0, 0)), OpenCV camera axes (x right, y down, z forward), poses as 4x4 float64
matrices named by the way they map (``T_cam_world`` takes world points into the camera frame),
timestamps in nanoseconds.

:func:`load` reads ``dataset.json`` only, through the validators' reader
(:func:`omnisynth.validate.dataset.load.load_dataset`: the camera, the target truth, the same
one-line :class:`~omnisynth.validate.errors.ValidationError` for a folder that is no dataset).
A :class:`Frame` reads its PNG and its EXR (:func:`omnisynth.render.exr.read_exr`) the first
time one of their arrays is asked for, and keeps them while the frame object lives; every
``ds[i]`` makes a new, empty frame, so a loop over a long sequence holds one frame's arrays at a
time. A frame's target truth is the validators' own
:class:`~omnisynth.validate.dataset.load.TargetView`.
"""

from __future__ import annotations

import operator
from collections.abc import Iterator
from functools import cached_property
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth.core.geometry import invert
from omnisynth.core.reporting import shown
from omnisynth.render.cameras import CameraModelBase
from omnisynth.render.dataset_format import EXR_CHANNELS
from omnisynth.render.exr import read_exr
from omnisynth.render.targets import Target, target_from_record
from omnisynth.validate.dataset.load import Dataset as ValidationDataset
from omnisynth.validate.dataset.load import (
    TargetView,
    check_frame_id,
    dataset_file,
    load_dataset,
)
from omnisynth.validate.errors import ValidationError

CAMERA_NAME = "cam0"
"""The name of a dataset's one camera in :attr:`Dataset.cameras` (Kalibr's first camera)."""

RAY_BLOCK_PX = 1 << 18
"""Pixels lifted at a time for :meth:`Dataset.rays` (the lift's float64 temporaries stay small
on large images; the rays are the same bit for bit)."""


def load(path: str | Path) -> Dataset:
    """The dataset in folder ``path`` (written by ``omnisynth render``); reads dataset.json only.

    A folder without dataset.json, or with one that is no omnisynth dataset, raises
    :class:`~omnisynth.validate.errors.ValidationError` with one line naming the file
    (``DIR/dataset.json: not found``), as ``omnisynth validate`` reports it.
    """
    return Dataset(path)


class Dataset:
    """An omnisynth dataset folder: its camera, its metadata and its frames.

    A sequence of :class:`Frame`: ``len(ds)``, ``ds[i]`` (position; negative from the end; a
    slice gives a list), ``ds["0003"]`` (frame id), ``"0003" in ds``, ``for frame in ds``.

    Attributes: ``root`` (the folder), ``name``, ``description``, ``seed``, ``raw`` (dataset.json
    as a dict), ``spec`` (the spec it was rendered from, as parsed TOML), ``software`` (versions
    by package: python, numpy, mitsuba, drjit, opencv, omnisynth, omnisynth_format), ``camera``
    (a registry model, :class:`~omnisynth.render.cameras.UnifiedCamera`), ``cameras`` (by name:
    ``{"cam0": camera}``), ``frame_ids``, ``targets`` (the boards by target id, with their exact
    geometry), ``T_world_target`` (4x4 float64 by target id), ``views`` (every frame's target
    truth as :class:`~omnisynth.validate.dataset.load.TargetView`, in frame order) and
    ``validation`` (the folder as ``omnisynth.validate`` reads it, for
    ``CalibrationInput(dataset=...)``).
    """

    def __init__(self, path: str | Path) -> None:
        self.root = Path(path)
        base = load_dataset(self.root)
        raw = base.raw
        where = self.root / "dataset.json"
        if raw.get("format") != "omnisynth-dataset":
            raise ValidationError(f"{where}: not an omnisynth dataset (format: expected "
                                  f"'omnisynth-dataset', got {shown(raw.get('format'))})")
        try:
            records = list(raw["frames"])
            ids = [check_frame_id(r["id"], f"frames[{k}].id", self.root)
                   for k, r in enumerate(records)]
            stamps = [r.get("timestamp_ns") for r in records]
            stamps = [None if s is None else int(s) for s in stamps]
            cam_world = np.array([r["T_cam_world"] for r in records], dtype=np.float64)
            world_cam = np.array([r["T_world_cam"] if "T_world_cam" in r
                                  else invert(np.asarray(r["T_cam_world"], dtype=np.float64))
                                  for r in records], dtype=np.float64)
            for poses in (cam_world, world_cam):
                if records and poses.shape[1:] != (4, 4):
                    raise ValueError(f"a frame's pose has shape {poses.shape[1:]}, not 4x4")
            real_root = self.root.resolve()
            files = [(dataset_file(self.root, r["image"], f"frames[{k}].image", real_root),
                      None if r.get("exr") is None else
                      dataset_file(self.root, r["exr"], f"frames[{k}].exr", real_root))
                     for k, r in enumerate(records)]  # inside the folder, links included
            targets = {t["id"]: target_from_record(t) for t in raw["targets"]}
            world_target = {t["id"]: np.asarray(t["T_world_target"], dtype=np.float64)
                            for t in raw["targets"]}
        except ValidationError:
            raise
        except (KeyError, TypeError, IndexError, ValueError) as err:
            raise ValidationError(f"{where}: not an omnisynth dataset ({type(err).__name__}: "
                                  f"{shown(str(err), 120)})") from None
        self._by_id = {fid: k for k, fid in enumerate(ids)}
        if len(self._by_id) != len(ids):
            twice = sorted({fid for fid in ids if ids.count(fid) > 1})
            raise ValidationError(f"{where}: frame ids listed twice: {', '.join(twice)}")
        for poses in (cam_world, world_cam):
            poses.setflags(write=False)  # frames hand out views of these rows
        self._stamps = stamps
        self._files = files
        self._T_cam_world = cam_world
        self._T_world_cam = world_cam
        self._views: dict[str, dict[str, TargetView]] = {fid: {} for fid in ids}
        for view in base.views:
            self._views[view.frame_id][view.target_id] = view
        self._rays: dict[str, np.ndarray] = {}
        self._ray_z: dict[str, np.ndarray] = {}

        self.raw: dict[str, Any] = raw
        self.name: str = base.name
        self.description: str = str(raw.get("description", ""))
        self.seed: int | None = raw.get("seed")
        self.spec: dict[str, Any] = raw.get("spec", {})
        self.software: dict[str, str] = dict(raw.get("software", {}))
        self.camera: CameraModelBase = base.camera
        self.cameras: dict[str, CameraModelBase] = {CAMERA_NAME: base.camera}
        self.frame_ids: list[str] = ids
        self.targets: dict[str, Target] = targets
        self.T_world_target: dict[str, np.ndarray] = world_target
        self.views: list[TargetView] = base.views
        self.validation: ValidationDataset = base

    # -- the sequence -----------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, key: int | str | slice) -> Frame | list[Frame]:
        """``ds[i]`` by position, ``ds["0003"]`` by frame id, ``ds[a:b]`` a list of frames."""
        if isinstance(key, str):
            if key not in self._by_id:
                raise KeyError(f"{self.root}: no frame {key!r} (ids: {self._id_range()})")
            return Frame(self, self._by_id[key])
        if isinstance(key, slice):
            return [Frame(self, k) for k in range(*key.indices(len(self)))]
        if isinstance(key, bool):
            raise TypeError("a frame index is an int, a frame id (str) or a slice, not a bool")
        index = operator.index(key)  # TypeError for floats and other types
        if not -len(self) <= index < len(self):
            raise IndexError(f"{self.root}: frame index {index} out of range ({len(self)} "
                             "frames)")
        return Frame(self, index % len(self))

    def __iter__(self) -> Iterator[Frame]:
        return (Frame(self, k) for k in range(len(self)))

    def __contains__(self, frame_id: object) -> bool:
        return frame_id in self._by_id

    def __repr__(self) -> str:
        kind = "sequence" if self.timestamps_ns is not None else "views"
        return (f"<omnisynth Dataset {self.name!r}: {len(self)} frames ({kind}), "
                f"{self.camera.width}x{self.camera.height} {self.camera.MODEL}, {self.root}>")

    def _id_range(self) -> str:
        if not self.frame_ids:
            return "none"
        return f"{self.frame_ids[0]}..{self.frame_ids[-1]}"

    # -- the whole sequence at once ---------------------------------------------------------

    @property
    def timestamps_ns(self) -> np.ndarray | None:
        """Every frame's timestamp (N,) int64 in nanoseconds, or None unless every frame has
        one (a sequence has them; calibration views do not)."""
        if not self._stamps or any(s is None for s in self._stamps):
            return None
        return np.array(self._stamps, dtype=np.int64)

    @property
    def T_cam_world(self) -> np.ndarray:
        """Every frame's world -> camera pose (N, 4, 4) float64, metres (read-only)."""
        return self._T_cam_world

    @property
    def T_world_cam(self) -> np.ndarray:
        """Every frame's camera -> world pose (N, 4, 4) float64, metres: the camera's position
        is ``T_world_cam[:, :3, 3]`` (read-only)."""
        return self._T_world_cam

    # -- the camera's rays ------------------------------------------------------------------

    def rays(self, camera: str = CAMERA_NAME) -> np.ndarray:
        """Unit rays (H, W, 3) float64 in the camera frame through every pixel centre (the
        model's ``unproject`` of its pixel grid), NaN outside its valid region; computed once
        (read-only)."""
        if camera not in self._rays:
            model = self.cameras[camera]
            rows = max(1, RAY_BLOCK_PX // model.width)
            us = np.arange(model.width, dtype=np.float64)
            out = np.empty((model.height, model.width, 3), dtype=np.float64)
            for r0 in range(0, model.height, rows):
                vs = np.arange(r0, min(model.height, r0 + rows), dtype=np.float64)
                uu, vv = np.meshgrid(us, vs)
                out[r0:r0 + len(vs)] = model.unproject(np.stack([uu, vv], axis=-1))[0]
            out.setflags(write=False)
            self._rays[camera] = out
        return self._rays[camera]

    def _depth_factor(self, camera: str) -> np.ndarray:
        """The z of each pixel's unit ray (H, W) float32, 0 outside the valid region."""
        if camera not in self._ray_z:
            z = self.rays(camera)[..., 2]
            self._ray_z[camera] = np.where(np.isfinite(z), z, 0.0).astype(np.float32)
        return self._ray_z[camera]


class Frame:
    """One rendered frame: its pose and target truth now, its image and EXR layers on demand.

    ``id`` (str, ``"0003"``), ``index`` (position in the dataset), ``timestamp_ns`` (int
    nanoseconds, None for calibration views), ``T_cam_world`` / ``T_world_cam`` (4x4 float64,
    metres, read-only), ``camera_name`` and ``camera`` (its registry model), ``targets`` (by
    target id: :class:`~omnisynth.validate.dataset.load.TargetView` with ``T_cam_target``
    (4x4), ``object_points`` (N, 3) metres in the target's frame, ``corners_px`` (N, 2) pixels,
    NaN where not visible, ``corners_valid`` (N,) bool, ``ids`` (N,) the target tool's corner
    ids, ``target_type``, ``target_id``; empty for a frame that sees no target),
    ``image_path`` and ``exr_path``.

    Read on first use and kept by this frame object: ``image`` (the PNG) and the EXR's layers
    ``rgb``, ``distance``, ``depth``, ``position``, ``normal``, ``valid`` (one EXR read serves
    them all; ``layers``: its channels by name). A missing or unreadable file raises a one-line
    :class:`~omnisynth.validate.errors.ValidationError` naming it.
    """

    def __init__(self, dataset: Dataset, index: int) -> None:
        self.dataset = dataset
        self.index = index
        self.id: str = dataset.frame_ids[index]
        self.timestamp_ns: int | None = dataset._stamps[index]
        self.camera_name: str = CAMERA_NAME
        self.targets: dict[str, TargetView] = dict(dataset._views[self.id])
        self.image_path: Path
        self.exr_path: Path | None
        self.image_path, self.exr_path = dataset._files[index]  # checked: inside the folder

    def __repr__(self) -> str:
        stamp = "" if self.timestamp_ns is None else f", t={self.timestamp_ns} ns"
        return (f"<omnisynth Frame {self.id!r}{stamp}, targets: "
                f"{', '.join(self.targets) or 'none'}>")

    @property
    def camera(self) -> CameraModelBase:
        """The camera that took this frame (a registry model)."""
        return self.dataset.cameras[self.camera_name]

    @property
    def T_cam_world(self) -> np.ndarray:
        """World -> camera (4x4 float64, metres): ``x_cam = T_cam_world @ [x_world, 1]``."""
        return self.dataset._T_cam_world[self.index]

    @property
    def T_world_cam(self) -> np.ndarray:
        """Camera -> world (4x4 float64, metres): the camera's pose in the world, the inverse
        of ``T_cam_world``; the camera's position is ``T_world_cam[:3, 3]``."""
        return self.dataset._T_world_cam[self.index]

    # -- the files, read on first use -------------------------------------------------------

    @cached_property
    def image(self) -> np.ndarray:
        """The 8-bit PNG after the camera response and noise (H, W, 3) uint8, RGB."""
        if not self.image_path.is_file():
            raise ValidationError(f"{self.image_path}: not found")
        bgr = cv2.imread(str(self.image_path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValidationError(f"{self.image_path}: not a readable image")
        return np.ascontiguousarray(bgr[..., ::-1])

    @cached_property
    def layers(self) -> dict[str, np.ndarray]:
        """Every channel of the EXR by its name (``R``, ``distance``, ``position.X``, ...;
        render/dataset_format.py: EXR_CHANNELS), (H, W) float32 each."""
        path = self.exr_path
        if path is None:
            raise ValidationError(f"{self.dataset.root / 'dataset.json'}: frame {self.id} "
                                  "lists no EXR")
        if not path.is_file():
            raise ValidationError(f"{path}: not found")
        try:
            layers = read_exr(path)
        except Exception as err:  # OpenEXR raises RuntimeError, ValueError... on a bad file
            reason = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
            raise ValidationError(f"{path}: not a readable EXR ({reason})") from None
        missing = [name for name in EXR_CHANNELS if name not in layers]
        if missing:
            raise ValidationError(f"{path}: no channel {', '.join(missing)}")
        return layers

    def _stack(self, names: tuple[str, ...]) -> np.ndarray:
        layers = self.layers
        return np.stack([layers[n] for n in names], axis=-1)

    @cached_property
    def rgb(self) -> np.ndarray:
        """Linear radiance (H, W, 3) float32, RGB, before the camera response (path traced,
        box pixel filter, the dataset's spp)."""
        return self._stack(("R", "G", "B"))

    @property
    def distance(self) -> np.ndarray:
        """Distance in metres (H, W) float32 along the ray through each pixel centre, from the
        projection centre to the first hit; 0 where the ray hits nothing or the pixel lies
        outside the camera's valid region (``valid`` False)."""
        return self.layers["distance"]

    @cached_property
    def depth(self) -> np.ndarray:
        """z-depth in metres (H, W) float32: ``distance * z`` of the unit ray through the
        pixel centre (:meth:`Dataset.rays`, the camera's ``unproject``), the hit's z in the
        camera frame. 0 where ``distance`` is 0 (no hit, or outside the valid region);
        negative for hits behind the image plane (rays more than 90 degrees off the axis,
        which a fisheye with xi > 1 sees)."""
        return self.distance * self.dataset._depth_factor(self.camera_name)

    @cached_property
    def position(self) -> np.ndarray:
        """The hit point in world coordinates (H, W, 3) float32, metres; 0 where ``distance``
        is 0."""
        return self._stack(("position.X", "position.Y", "position.Z"))

    @cached_property
    def normal(self) -> np.ndarray:
        """The shading normal at the hit in world coordinates (H, W, 3) float32, unit length;
        0 where ``distance`` is 0."""
        return self._stack(("normal.X", "normal.Y", "normal.Z"))

    @cached_property
    def valid(self) -> np.ndarray:
        """(H, W) bool: the pixel lies inside the camera model's valid region (the EXR's
        ``valid`` layer, the camera's validity mask)."""
        return self.layers["valid"] > 0
