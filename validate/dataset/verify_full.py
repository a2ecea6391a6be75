"""The full check of a dataset folder (items 5 to 9 of
:mod:`omnisynth.validate.dataset.verify`):
every EXR and PNG decoded and checked against the camera and the response, the camera record
against itself, and the embedded spec against everything it made (run key, poses, truth).

:class:`FullCheck` with ``images=False`` runs the records' checks only (items 7 to 9: no file
is decoded), which every validation runs before it compares with the truth; its per-frame
checks (:meth:`FullCheck.frame`) keep no state but what construction made, so verify runs them
for several frames at once, in threads (each frame's lines come back in its own list).
"""

from __future__ import annotations

import copy
import dataclasses
import io
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.reporting import one_line
from omnisynth.core.version import __version__
from omnisynth.render.cameras import CameraParameterError, UnifiedCamera
from omnisynth.render.dataset_format import CARD_TABLE, EXR_CHANNELS, run_key, valid_mask
from omnisynth.render.exr import read_exr_rgb
from omnisynth.render.response import RESPONSE_VERSIONS, apply_response, response_tables
from omnisynth.render.scene import build_frames, motion_records
from omnisynth.render.spec import VARIANTS, parse_spec
from omnisynth.render.spec_types import RenderSettings
from omnisynth.validate.dataset.problems import (
    DATASET_JSON,
    POSE_ATOL,
    FrameEntry,
    check_layers,
    exr_reason,
    first_difference,
    get_field,
    jsonable,
    kind_of,
    matrix_of,
    native_stderr,
    short,
)

CAMERA_RTOL = 1e-9
"""Relative tolerance between the spec's camera scaled to the dataset's size and the dataset's
camera. The writer stores ``spec.camera.scaled(W, H)`` (or the spec's own camera), and JSON
round-trips float64 exactly; ``scaled`` to the same size recomputes u0 as (u0 + 0.5) - 0.5,
which may move it by an ulp (~1e-16 relative), so 1e-9 only forgives arithmetic order."""


CORNER_TOL_PX = 1e-6
"""Tolerance on corners_px in pixels. A float64 round trip through JSON is exact to ~1e-12 px,
so 1e-6 px is generous against arithmetic order differences only; an edited corner, pose or
intrinsic moves corners by far more."""


RESPONSE_TOL_LEVELS = 1
"""The PNG may differ from the recomputed camera response by one 8-bit level: pow, exp and
log (the curve, and format 1's Poisson and normal draws) are vectorised differently on other
CPUs (a few ulps), enough to cross a rounding boundary."""


GEOMETRY_LAYERS = ("distance", "position.X", "position.Y", "position.Z", "normal.X",
                   "normal.Y", "normal.Z")
"""EXR layers that are 0 where the pixel is outside the valid region (render/dataset.py)."""


class FullCheck:
    """Spec-level checks on construction, then :meth:`frame` for each frame's contents
    (``images`` False: the records only, no file decoded). ``version``: the dataset's format
    version, whose response rule its PNGs follow (render.response)."""

    def __init__(self, raw: dict[str, Any], size: tuple[int, int] | None, problems: list[str],
                 n_frames: int, version: int = 1, images: bool = True) -> None:
        self.raw = raw
        self.size = size
        self.problems = problems
        self.version = version if version in RESPONSE_VERSIONS else RESPONSE_VERSIONS[-1]
        self.images = images
        self.camera = _dataset_camera(raw, problems)
        self.spec = None  # the effective spec (dataset's camera, render settings and seed)
        self.reference: list[Any] | None = None  # frames the spec makes, None if unknown
        self._valid: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._spec_checks(n_frames)
        if images and self.camera is not None and self.camera.size == size:
            self._valid = _masks(valid_mask(self.camera))  # once, before the threads start
        if images and self.spec is not None:
            response_tables(self.spec.response, self.version)  # likewise: built once

    # -- spec level ---------------------------------------------------------------------------

    def _spec_checks(self, n_frames: int) -> None:

        raw, problems = self.raw, self.problems
        render = get_field(raw, "render", dict, "render", problems)
        settings = None
        if render is not None:
            channels = render.get("exr_channels")
            if channels != list(EXR_CHANNELS):
                problems.append(f"{DATASET_JSON}: render.exr_channels: expected the documented "
                                f"layers {', '.join(EXR_CHANNELS)}, got {short(channels)}")
            spp = get_field(render, "spp", int, "render.spp", problems)
            variant = get_field(render, "variant", str, "render.variant", problems)
            depth = get_field(render, "max_depth", int, "render.max_depth", problems)
            if variant is not None and variant not in VARIANTS:
                problems.append(f"{DATASET_JSON}: render.variant: {variant!r} is not one of "
                                f"{', '.join(VARIANTS)}")
                variant = None
            for key, value in (("spp", spp), ("max_depth", depth)):
                if value is not None and value < 1:
                    problems.append(f"{DATASET_JSON}: render.{key}: must be >= 1, got {value}")
            if None not in (spp, variant, depth) and spp >= 1 and depth >= 1:
                settings = RenderSettings(spp=spp, variant=variant, max_depth=depth)
        seed = get_field(raw, "seed", int, "seed", problems)
        if seed is not None and seed < 0:
            problems.append(f"{DATASET_JSON}: seed: must be >= 0, got {seed}")
            seed = None

        source = get_field(raw, "spec", dict, "spec", problems)
        if source is None:
            return
        inputs = raw.get("inputs", {})  # the files the spec names, as the render read them
        try:
            spec = parse_spec(source, inputs=inputs if isinstance(inputs, dict) else {})
        except Exception as err:  # the spec is untrusted data: any failure is a problem line
            problems.append(f"{DATASET_JSON}: spec: does not parse ({one_line(err)})")
            return
        if self.camera is not None:
            self._compare_cameras(spec.camera)
        self._compare(raw.get("response"), dataclasses.asdict(spec.response), "response",
                      "the spec's [response]")
        self._compare(raw.get("targets"), _target_records(spec), "targets",
                      "the spec's [[targets]]")
        info = None if spec.info is None else spec.info.record()  # the card's licence...
        if raw.get(CARD_TABLE) is not None or info is not None:
            self._compare(raw.get(CARD_TABLE), info, CARD_TABLE, "the spec's [dataset]")
        if self.camera is None or settings is None or seed is None:
            return  # the effective spec cannot be built; the reasons are reported above
        self.spec = dataclasses.replace(spec, camera=self.camera, render=settings, seed=seed)
        self._reference_frames(n_frames)
        self._check_run_key()

    def _compare_cameras(self, spec_camera: Any) -> None:

        try:
            expected = spec_camera.scaled(self.camera.width, self.camera.height)
        except CameraParameterError as err:
            self.problems.append(f"{DATASET_JSON}: spec.camera: cannot be scaled to the "
                                 f"dataset's size ({err})")
            return
        mine, theirs = self.camera.to_dict(), expected.to_dict()
        for key, value in mine.items():
            other = theirs[key]
            if abs(value - other) > CAMERA_RTOL * max(abs(value), abs(other)):
                self.problems.append(
                    f"{DATASET_JSON}: camera.{key}: {value!r}, but the spec's camera at "
                    f"{self.camera.width}x{self.camera.height} has {other!r}")

    def _compare(self, stored: Any, expected: Any, key: str, what: str) -> None:
        difference = first_difference(stored, jsonable(expected), key)
        if difference:
            self.problems.append(f"{DATASET_JSON}: {difference}, unlike {what}")

    def _check_run_key(self) -> None:

        raw, problems = self.raw, self.problems
        stored = get_field(raw, "run_key", str, "run_key", problems)
        software = get_field(raw, "software", dict, "software", problems)
        if stored is None or software is None:
            return
        if not all(isinstance(v, str) for v in software.values()):
            problems.append(f"{DATASET_JSON}: software: every version must be a string")
            return
        poses = None if self.reference is None else [f.T_world_cam for f in self.reference]
        try:
            key = run_key(self.spec, software, poses)  # poses: the frames just built
        except Exception as err:  # the spec's views may fail to generate
            problems.append(f"{DATASET_JSON}: run_key: cannot be recomputed ({one_line(err)})")
            return
        if key != stored:

            writer = software.get("omnisynth")
            why = (f"written by omnisynth {writer}, this is {__version__}, whose run key may "
                   "differ" if writer != __version__ else "a setting, the spec or a pose was "
                   "edited")
            problems.append(f"{DATASET_JSON}: run_key: does not match the spec, the render "
                            f"settings, the seed and the software recorded in dataset.json "
                            f"({why})")

    def _reference_frames(self, n_frames: int) -> None:

        try:
            frames = build_frames(self.spec)
        except Exception as err:  # a spec whose views cannot be made
            self.problems.append(f"{DATASET_JSON}: spec: its frames cannot be made "
                                 f"({one_line(err)})")
            return
        if n_frames > len(frames):
            self.problems.append(f"{DATASET_JSON}: frames: {n_frames} frames, the spec makes "
                                 f"only {len(frames)}")
        self.reference = frames
        listed = self.raw.get("frames")
        present = {f.get("id") for f in (listed if isinstance(listed, list) else [])
                   if isinstance(f, dict) and isinstance(f.get("id"), str)}
        expected = [m for m in motion_records(self.spec) if {m["first"], m["second"]} <= present]
        self._compare(self.raw.get("motions", []), expected, "motions", "the spec's motions")

    # -- frame level --------------------------------------------------------------------------

    def frame(self, root: Path, frame: FrameEntry, names: dict[str, str]) -> list[str]:
        """The frame's problems: its truth against the spec and (``images``) its files'
        contents. Safe to call for several frames at once: the lines go to a list of this
        call's own, returned (the constructor's list is left alone)."""
        own = copy.copy(self)
        own.problems = []
        own._frame(root, frame, names)
        return own.problems

    def _frame(self, root: Path, frame: FrameEntry, names: dict[str, str]) -> None:
        reference = self._reference_frame(frame)
        if reference is not None:
            self._check_truth(frame, reference)
        if not self.images:
            return
        rgb = None
        if "exr" in names:
            rgb = self._check_exr(root / names["exr"], names["exr"])
        if "image" in names:
            png = self._decode_png(root / names["image"], names["image"])
            if png is not None and rgb is not None and reference is not None:
                self._check_response(png, rgb, reference.index, names["image"], names["exr"])

    def _reference_frame(self, frame: FrameEntry) -> Any | None:
        """The frame the spec makes at this position, or None when it cannot be known."""
        if self.spec is None:
            return None
        if self.reference is None or frame.index >= len(self.reference):
            return None
        reference = self.reference[frame.index]
        if frame.id is not None and frame.id != reference.id:
            self.problems.append(f"{frame.where}.id: the spec's frame {frame.index} is "
                                 f"{reference.id!r} (frames missing or out of order)")
        return reference

    def _check_truth(self, frame: FrameEntry, ref: Any) -> None:
        where, problems = frame.where, self.problems
        stamp = frame.raw.get("timestamp_ns")
        if stamp != ref.timestamp_ns or isinstance(stamp, bool):
            expected = "none" if ref.timestamp_ns is None else f"{ref.timestamp_ns} ns"
            problems.append(f"{where}.timestamp_ns: {short(stamp)} is not the spec's "
                            f"timestamp ({expected})")
        for key, expected in (("T_cam_world", ref.T_cam_world),
                              ("T_world_cam", ref.T_world_cam)):
            self._close(frame.raw.get(key), expected, f"{where}.{key}", POSE_ATOL,
                        "the spec's pose")
        targets = frame.raw.get("targets")
        if not isinstance(targets, list) or len(targets) != len(ref.targets):
            problems.append(f"{where}.targets: must list the spec's {len(ref.targets)} "
                            f"target(s), got {short(targets)}")
            return
        for k, (stored, truth) in enumerate(zip(targets, ref.targets, strict=True)):
            at = f"{where}.targets[{k}]"
            if not isinstance(stored, dict) or stored.get("id") != truth.id:
                problems.append(f"{at}: must be the spec's target {truth.id!r}")
                continue
            at = f"{at} ({truth.id})"
            self._close(stored.get("T_cam_target"), truth.T_cam_target, f"{at}.T_cam_target",
                        POSE_ATOL, "the spec's pose")
            self._close(stored.get("object_points"), truth.object_points,
                        f"{at}.object_points", POSE_ATOL, "the spec's board")
            valid = stored.get("corners_valid")
            if (not isinstance(valid, list) or not all(isinstance(v, bool) for v in valid)
                    or valid != truth.corners_valid.tolist()):
                problems.append(f"{at}.corners_valid: differs from the spec's visibility")
            self._check_corners(stored.get("corners_px"), truth, at)

    def _check_corners(self, stored: Any, truth: Any, at: str) -> None:
        n = len(truth.corners_valid)
        if not isinstance(stored, list) or len(stored) != n:
            self.problems.append(f"{at}.corners_px: must list {n} corners")
            return
        worst, worst_k = 0.0, None
        for k, (corner, ok, exact) in enumerate(zip(stored, truth.corners_valid,
                                                    truth.corners_px, strict=True)):
            if not ok:
                if corner != [None, None]:
                    self.problems.append(f"{at}.corners_px[{k}]: must be [null, null] (the "
                                         "corner is not visible)")
                    return
                continue
            value = matrix_of(corner, (2,))
            error = math.inf if value is None else float(np.max(np.abs(value - exact)))
            if error > worst:
                worst, worst_k = error, k
        if worst > CORNER_TOL_PX:
            self.problems.append(f"{at}.corners_px[{worst_k}]: {worst:.3g} px from the spec's "
                                 f"projection (tolerance {CORNER_TOL_PX:g} px)")

    def _close(self, stored: Any, expected: np.ndarray, where: str, tol: float, what: str
               ) -> None:
        value = matrix_of(stored, expected.shape)
        if value is None:
            self.problems.append(f"{where}: must be a {'x'.join(map(str, expected.shape))} "
                                 "array of finite numbers")
            return
        error = float(np.max(np.abs(value - expected))) if value.size else 0.0
        if error > tol:
            self.problems.append(f"{where}: differs from {what} by {error:.3g} (tolerance "
                                 f"{tol:g})")

    # -- files --------------------------------------------------------------------------------

    def _check_exr(self, path: Path, name: str) -> np.ndarray | None:
        """Layers, sizes, finiteness, the valid mask; the RGB (H, W, 3) when all is well."""

        if not path.is_file():
            return None
        try:
            with native_stderr() as said:
                layers, rgb = read_exr_rgb(path)
        except Exception as err:  # OpenEXR raises RuntimeError, ValueError... on a bad file
            self.problems.append(f"{name}: not a readable EXR ({exr_reason(err, said)})")
            return None
        ok = check_layers(name, list(layers), self.problems)
        if self.size is None:
            return None
        shape = (self.size[1], self.size[0])
        wrong = sorted(k for k, v in layers.items() if v.shape != shape)
        if wrong:
            got = layers[wrong[0]].shape
            self.problems.append(f"{name}: layer(s) {', '.join(wrong)} are "
                                 f"{got[1] if len(got) > 1 else '?'}x{got[0]} pixels, the "
                                 f"camera's size is {self.size[0]}x{self.size[1]}")
            return None
        bad = sorted(k for k, v in layers.items() if not np.isfinite(v).all())
        if bad:
            self.problems.append(f"{name}: layer(s) {', '.join(bad)} hold NaN or infinity")
        if "valid" in layers and self.camera is not None and self.camera.size == self.size:
            valid, as_float, invalid = self._valid_mask()
            if not np.array_equal(layers["valid"], as_float):
                wrong_px = int(np.count_nonzero(layers["valid"] != valid))
                self.problems.append(f"{name}: valid layer differs from the camera's validity "
                                     f"mask at {wrong_px} pixel(s)")
            outside = [k for k in GEOMETRY_LAYERS if k in layers
                       and np.any(layers[k][invalid] != 0.0)]
            if outside:
                self.problems.append(f"{name}: layer(s) {', '.join(outside)} are not 0 "
                                     "outside the valid region")
        if not ok or bad:
            return None
        if rgb is not None and rgb.shape == (*shape, 3):
            return rgb  # the file's R, G, B interleaved, as the writer's response read them
        return np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)

    def _valid_mask(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The camera's validity mask (H, W), as float32 (the EXR's layer) and its complement,
        computed once (only for a size an EXR has)."""
        if self._valid is None:  # the writer's rule, lifted in bands of rows (large frames)
            self._valid = _masks(valid_mask(self.camera))
        return self._valid

    def _decode_png(self, path: Path, name: str) -> np.ndarray | None:
        """The decoded 8-bit RGB image (H, W, 3), or None with a problem."""
        from PIL import Image

        try:
            data = path.read_bytes()
            with Image.open(io.BytesIO(data)) as img:
                img.load()
                mode, pixels = img.mode, np.asarray(img)
        except OSError:
            if path.is_file():
                self.problems.append(f"{name}: does not decode as a PNG image")
            return None
        except Exception as err:  # Pillow's decoders raise several kinds on a bad file
            self.problems.append(f"{name}: does not decode as a PNG image ({one_line(err)})")
            return None
        if mode != "RGB" or pixels.dtype != np.uint8 or pixels.ndim != 3:
            self.problems.append(f"{name}: decodes as {mode}, not 8-bit RGB")
            return None
        if self.size is None or pixels.shape[:2] != (self.size[1], self.size[0]):
            return None  # the header check reported the size
        return pixels

    def _check_response(self, png: np.ndarray, rgb: np.ndarray, index: int, name: str,
                        exr: str) -> None:

        if png.shape != rgb.shape:
            return
        try:
            expected = apply_response(rgb, self.spec.response,
                                      np.random.default_rng([self.spec.seed, index]),
                                      self.version)  # the rule of the dataset's format
        except ValueError as err:  # an absurd noise model (numpy refuses the Poisson mean)
            self.problems.append(f"{name}: the spec's camera response cannot be applied to "
                                 f"{exr} ({one_line(err)})")
            return
        error = int(np.max(np.abs(expected.astype(np.int16) - png.astype(np.int16))))
        if error > RESPONSE_TOL_LEVELS:
            self.problems.append(f"{name}: is not the camera response of {exr}'s R, G, B "
                                 f"(off by up to {error} levels of 255)")


def _masks(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The validity mask, as float32 (the EXR's ``valid`` layer) and its complement."""
    return valid, valid.astype(np.float32), ~valid


def _dataset_camera(raw: dict[str, Any], problems: list[str]) -> Any | None:
    """The camera of dataset.json's ``parameters``, checked against K/D/xi, width/height and
    the Kalibr form (exactly: every form is written from the same float64 values)."""

    record = raw.get("camera")
    if not isinstance(record, dict):
        return None  # reported with the size
    try:
        camera = UnifiedCamera.from_dict(get_field(record, "parameters", dict, "camera.parameters",
                                              problems) or {}, where="camera.parameters")
    except Exception as err:  # garbage parameters: a problem line, not an exception
        if isinstance(record.get("parameters"), dict):  # the model names fields camera.NAME
            message = re.sub(r"^camera\.(?!parameters)", "camera.parameters.", one_line(err))
            problems.append(f"{DATASET_JSON}: {message}")
        return None
    if record.get("model") != UnifiedCamera.MODEL:
        problems.append(f"{DATASET_JSON}: camera.model: expected {UnifiedCamera.MODEL!r}, got "
                        f"{short(record.get('model'))}")
    for key in ("width", "height"):
        if record.get(key) != getattr(camera, key):
            problems.append(f"{DATASET_JSON}: camera.{key}: {short(record.get(key))}, but "
                            f"camera.parameters.{key} is {getattr(camera, key)}")
    K, D = matrix_of(record.get("K"), (3, 3)), matrix_of(record.get("D"), (4,))
    xi = record.get("xi")
    if K is None or D is None or isinstance(xi, bool) or not isinstance(xi, int | float):
        problems.append(f"{DATASET_JSON}: camera.K/D/xi: must be a 3x3 matrix, 4 numbers and "
                        "a number")
    else:
        try:
            opencv = UnifiedCamera.from_opencv(K, D, xi, camera.width, camera.height)
        except CameraParameterError as err:
            problems.append(f"{DATASET_JSON}: camera.K/D/xi: not a camera ({one_line(err)})")
        else:
            _same_camera(opencv, camera, "camera.K/D/xi", problems)
    kalibr = record.get("kalibr", "missing")
    if camera.s != 0.0:
        if kalibr is not None:
            problems.append(f"{DATASET_JSON}: camera.kalibr: must be null for a camera with "
                            "skew (Kalibr's omni model has none)")
    elif not isinstance(kalibr, dict):
        problems.append(f"{DATASET_JSON}: camera.kalibr: must be an object (the Kalibr omni "
                        f"form of a camera without skew), got {kind_of(kalibr)}")
    else:
        try:
            other = UnifiedCamera.from_kalibr(kalibr)
        except Exception as err:  # malformed Kalibr form
            problems.append(f"{DATASET_JSON}: camera.kalibr: not a camera ({one_line(err)})")
        else:
            _same_camera(other, camera, "camera.kalibr", problems)
    return camera


def _same_camera(other: Any, camera: Any, where: str, problems: list[str]) -> None:
    mine, theirs = camera.to_dict(), other.to_dict()
    differ = [k for k in mine if mine[k] != theirs[k]]
    if differ:
        k = differ[0]
        problems.append(f"{DATASET_JSON}: {where}: gives {k} = {theirs[k]!r}, but "
                        f"camera.parameters.{k} is {mine[k]!r}")


def _target_records(spec: Any) -> list[dict[str, Any]]:
    """dataset.json's ``targets`` as the writer makes them from ``spec``."""
    return [{"id": t.board.id, **t.board.record(), "T_world_target": t.T_world_target.tolist()}
            for t in spec.targets]
