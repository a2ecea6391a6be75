"""The full check of a dataset folder (items 5 to 11 of
:mod:`omnisynth.validate.dataset.verify`):
every EXR and PNG decoded and checked against the camera and the response, the camera record
against itself, and the embedded spec against everything it made (run key, poses, truth, the
cameras' ``timing`` records, the frames' ``t_frame_ns`` and a rolling shutter's
``corner_times_ns``, the IMU's record and the frames' velocities; :meth:`FullCheck.imu_files`:
the IMU's files re-derived from the spec and compared byte for byte).

:class:`FullCheck` with ``images=False`` runs the records' checks only (items 7 to 10: no file
is decoded), which every validation runs before it compares with the truth; its per-frame
checks (:meth:`FullCheck.frame`) keep no state but what construction made, so verify runs them
for several frames at once, in threads (each frame's lines come back in its own list).

A rig's dataset (``rig`` in dataset.json) is checked camera by camera with the same rules: each
rig camera's record like the ``camera`` record (which must be the first rig camera's), every
frame against its own camera (size, validity mask, the truth through its model) and the PNG
noise drawn from the frame's own stream (render.scene.frame_stream: pose index x rig size +
the camera's place in ``rig.cameras``); the spec's ``[[cameras]]`` must be the rig's cameras
(names, models scaled to the recorded sizes, T_rig_cam, each entry's ``timing``) and its
frames, pose-major, every frame's ``camera``, ``T_world_rig``, poses and targets. The
``camera`` record is the first rig camera's record with that camera's ``timing`` (the
writer's rule: a rig camera's own record holds none, its entry does).

A camera with a timing (render/spec_cameras.py: time_offset, exposure, a rolling shutter) is
checked like any other, plus its records: ``timing`` equal to render.dataset_format
.timing_record of the spec's, ``t_frame_ns`` and ``corner_times_ns`` equal to
render.scene.build_frames' (:data:`CORNER_TIME_TOL_ROWS`); the EXR and PNG checks need no
change (the valid mask and the response do not depend on time).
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

from omnisynth.core.files import UnreadableFileError, read_capped
from omnisynth.core.reporting import one_line, shown
from omnisynth.core.version import __version__
from omnisynth.render.cameras import MODELS, CameraParameterError, UnifiedCamera
from omnisynth.render.cameras.scaling import scaled
from omnisynth.render.dataset_format import (
    CARD_TABLE,
    EXR_CHANNELS,
    IMU_DATA_HEADER,
    IMU_FILES,
    IMU_TRUTH_HEADER,
    VIGNETTING_CHANNEL,
    camera_record,
    exr_channels,
    frame_motion,
    hidden_record,
    imu_files,
    imu_record,
    run_key,
    target_blur,
    timing_record,
    valid_mask,
)
from omnisynth.render.encode import frame_exposure
from omnisynth.render.exr import read_exr_rgb
from omnisynth.render.lens import Lens, vignetting_layer
from omnisynth.render.response import RESPONSE_VERSIONS, apply_response, response_tables
from omnisynth.render.scene import build_frames, frame_stream, motion_records, timing_ns
from omnisynth.render.spec import VARIANTS, parse_spec
from omnisynth.render.spec_types import CameraTiming, RenderSettings, Response, RigCamera
from omnisynth.render.targets.deformation import deformation_record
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
    recorded_channels,
    short,
)

CAMERA_RTOL = 1e-9
VIGNETTING_ATOL = 1e-6
"""Tolerance on the ``vignetting`` layer (V in [0, 1], float32: its rounding is 6e-8; another
machine's last-bit differences in float64 trigonometry stay far below)."""
"""Relative tolerance between the spec's camera scaled to the dataset's size and the dataset's
camera. The writer stores ``spec.camera.scaled(W, H)`` (or the spec's own camera), and JSON
round-trips float64 exactly; ``scaled`` to the same size recomputes u0 as (u0 + 0.5) - 0.5,
which may move it by an ulp (~1e-16 relative), so 1e-9 only forgives arithmetic order."""


CORNER_TOL_PX = 1e-6
"""Tolerance on corners_px in pixels. A float64 round trip through JSON is exact to ~1e-12 px,
so 1e-6 px is generous against arithmetic order differences only; an edited corner, pose or
intrinsic moves corners by far more."""

CORNER_TIME_TOL_ROWS = CORNER_TOL_PX
"""Tolerance on a rolling shutter's ``corner_times_ns``, in rows: the writer stores v x
line_delay_ns (float64, render/scene.py: rolling_target_truth) with v the corner's row, the
same v as its ``corners_px`` v, so the time's tolerance is CORNER_TOL_PX rows x the line delay
(3e-2 ns at 30 us a row; an edit of a nanosecond is caught)."""


RESPONSE_TOL_LEVELS = 1
"""The PNG may differ from the recomputed camera response by one 8-bit level: pow, exp and
log (the curve, and format 1's Poisson and normal draws) are vectorised differently on other
CPUs (a few ulps), enough to cross a rounding boundary."""


AUTO_EXPOSURE_RTOL = 1e-9
"""Relative tolerance between a frame's recorded auto-exposure (``exposure``, ``statistic``,
``exposure_s``) and the one re-derived from its EXR. Both are the same float64 formulas
(render.response.auto_exposure) of the same float32 values (the EXR stores the renderer's
layers losslessly, JSON round-trips float64 exactly); only the order of the float64 sums
(the luminance's dot product, the mean: numpy's pairwise and SIMD summation on another CPU)
may differ, by at most about log2(n) x 1.1e-16 relative for n board pixels, under 3e-15 for
any image; 1e-9 leaves a wide margin and still catches any edit that changes the PNG (a level
of 255 is 4e-3)."""

MOTION_ATOL = 1e-9
"""Tolerance on a frame's ``v_world_rig`` (m/s) and ``omega_rig`` (rad/s) against
render.dataset_format.frame_motion of the spec. The writer stores that very function's float64
values, which JSON round-trips exactly; recomputing it runs the same spline arithmetic (exp,
log, products), which another libm or BLAS may round differently by a few ulps of values of
order 1 (~1e-15), so 1e-9 forgives only that; an edit of a printed digit moves far more."""

IMU_COPIED_ATOL = 0.0
"""Tolerance on the ``imu`` record's values copied from the spec (rate, gravity, the noise
values, the biases, the seed, the span, the spline's knots): none, the writer stores the
parsed numbers themselves and JSON round-trips float64 exactly. Only ``T_rig_imu``, made from
``rotation_deg`` by sin and cos, is compared within POSE_ATOL (the poses' rule)."""

IMU_FILE_SLACK = 1 << 20
"""Bytes an IMU file may hold beyond the re-derived file's and still be read to find its first
difference (a larger one is said to be larger: it is not the spec's IMU either way)."""

GEOMETRY_LAYERS = ("distance", "position.X", "position.Y", "position.Z", "normal.X",
                   "normal.Y", "normal.Z")
"""EXR layers that are 0 where the pixel is outside the valid region (render/dataset.py)."""


def raw_bayer(response: Response) -> bool:
    """True when the response's PNG is the raw Bayer mosaic (8-bit, one channel)."""
    return response.bayer is not None and response.bayer.output == "raw"


def raw_bayer_record(record: Any) -> bool:
    """True when dataset.json's ``response`` record says the PNGs are raw Bayer mosaics
    (``bayer.output`` = "raw"; anything else, a malformed record included, says RGB: the
    records' check compares the record with the spec's response)."""
    bayer = record.get("bayer") if isinstance(record, dict) else None
    return isinstance(bayer, dict) and bayer.get("output") == "raw"


def _seen_or_hidden(valid: Any, hidden: Any) -> Any:
    """corners_valid OR corners_hidden, element-wise, where both are equally long lists of
    booleans (hidden absent: valid as it is); anything else is returned as it is, for the
    caller's own check to refuse."""
    if hidden is None:
        return valid
    if (isinstance(valid, list) and isinstance(hidden, list) and len(valid) == len(hidden)
            and all(isinstance(v, bool) for v in valid + hidden)):
        if any(v and h for v, h in zip(valid, hidden, strict=True)):
            return None  # a corner both seen and hidden
        return [v or h for v, h in zip(valid, hidden, strict=True)]
    return None


class FullCheck:
    """Spec-level checks on construction, then :meth:`frame` for each frame's contents
    (``images`` False: the records only, no file decoded). ``sizes``: each frame folder's
    camera size as the quick check read it (``{"": (W, H)}`` for one camera, a rig's camera
    names for a rig). ``version``: the dataset's format version, whose response rule its PNGs
    follow (render.response)."""

    def __init__(self, raw: dict[str, Any], sizes: dict[str, tuple[int, int] | None],
                 problems: list[str], n_frames: int, version: int = 1, images: bool = True
                 ) -> None:
        self.raw = raw
        self.sizes = sizes
        self.problems = problems
        self.version = version if version in RESPONSE_VERSIONS else RESPONSE_VERSIONS[-1]
        self.images = images
        self.camera = _record_camera(raw.get("camera"), "camera", problems)
        self.rig = _rig_cameras(raw, problems)  # None: one camera
        # each frame folder's camera ("" for one camera); None where its record is bad
        self.cameras: dict[str, Any] = ({"": self.camera} if self.rig is None else
                                        {m.name: m.camera for m in self.rig})
        # the camera and size of the frame being checked (set per frame by :meth:`frame`)
        self.size = next(iter(sizes.values()), None) if sizes else None
        self.spec = None  # the effective spec (dataset's cameras, render settings and seed)
        self.reference: list[Any] | None = None  # frames the spec makes, None if unknown
        self.motion: dict[int, dict[str, Any]] | None = None  # frame_motion; None: unknown
        self._valids: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._valid: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.notes: list[str] = []  # what could not be checked (verify's ``notes``)
        self.occlusion_checked = True  # False: the scene file's shapes cannot be loaded here
        self._spec_checks(n_frames)
        # the PNGs are raw Bayer mosaics: by the record (what the quick check's header check
        # reads) and by the spec where it parses (what the response check computes)
        self.mono_record = raw_bayer_record(raw.get("response"))
        self.mono = self.mono_record if self.spec is None else raw_bayer(self.spec.response)
        for name, camera in self.cameras.items():
            if images and camera is not None and camera.size == sizes.get(name):
                self._valids[name] = _masks(valid_mask(camera))  # before the threads start
        if images and self.spec is not None:
            response_tables(self.spec.response, self.version)  # likewise: built once

    # -- spec level ---------------------------------------------------------------------------

    def _spec_checks(self, n_frames: int) -> None:

        raw, problems = self.raw, self.problems
        render = get_field(raw, "render", dict, "render", problems)
        settings = None
        if render is not None:
            channels = render.get("exr_channels")
            if channels != list(recorded_channels(raw)):
                problems.append(f"{DATASET_JSON}: render.exr_channels: expected the documented "
                                f"layers {', '.join(EXR_CHANNELS)} (and {VIGNETTING_CHANNEL} "
                                f"with vignetting), got {short(channels)}")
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
        if self.rig is not None or spec.rig is not None:
            self._compare_rigs(spec.rig)
        elif self.camera is not None:
            self._compare_cameras(spec.camera, self.camera, "camera", "spec's camera")
        self._check_timing(spec)
        self._compare(raw.get("response"), dataclasses.asdict(spec.response), "response",
                      "the spec's [response]")
        self._compare(raw.get("targets"), _target_records(spec), "targets",
                      "the spec's [[targets]]")
        info = None if spec.info is None else spec.info.record()  # the card's licence...
        if raw.get(CARD_TABLE) is not None or info is not None:
            self._compare(raw.get(CARD_TABLE), info, CARD_TABLE, "the spec's [dataset]")
        if (self.camera is None or settings is None or seed is None
                or (spec.rig is None) != (self.rig is None)
                or any(c is None for c in self.cameras.values())):
            return  # the effective spec cannot be built; the reasons are reported above
        rig = None
        if spec.rig is not None:
            if [m.name for m in spec.rig] != [m.name for m in self.rig]:
                return  # reported by _compare_rigs
            rig = tuple(dataclasses.replace(theirs, camera=mine.camera)
                        for mine, theirs in zip(self.rig, spec.rig, strict=True))
        self.spec = dataclasses.replace(spec, camera=self.camera, render=settings, seed=seed,
                                        rig=rig)
        if render is not None and render.get("exr_channels") != list(exr_channels(self.spec)):
            problems.append(f"{DATASET_JSON}: render.exr_channels: the spec's layers are "
                            f"{', '.join(exr_channels(self.spec))}, got "
                            f"{short(render.get('exr_channels'))}")
        self._reference_frames(n_frames)
        self._check_run_key()
        self._check_imu_record()

    def _compare_cameras(self, spec_camera: Any, camera: Any, where: str, what: str) -> None:
        """``camera`` (dataset.json's, at ``where``) against the spec's camera scaled to its
        size (render/cameras/scaling.py: what ``--resolution`` does), to CAMERA_RTOL."""
        if spec_camera.MODEL != camera.MODEL:
            self.problems.append(f"{DATASET_JSON}: {where}.model: {camera.MODEL!r}, but the "
                                 f"{what} is {spec_camera.MODEL!r}")
            return
        try:
            expected = scaled(spec_camera, camera.width, camera.height)
        except CameraParameterError as err:
            self.problems.append(f"{DATASET_JSON}: spec.{where}: cannot be scaled to the "
                                 f"dataset's size ({err})")
            return
        mine, theirs = camera.to_dict(), expected.to_dict()
        for key, value in mine.items():
            other = theirs[key]
            if abs(value - other) > CAMERA_RTOL * max(abs(value), abs(other)):
                self.problems.append(
                    f"{DATASET_JSON}: {where}.{key}: {value!r}, but the {what} at "
                    f"{camera.width}x{camera.height} has {other!r}")

    def _compare_rigs(self, spec_rig: tuple[RigCamera, ...] | None) -> None:
        """dataset.json's ``rig`` against the spec's ``[[cameras]]``: the same names in the
        same order, each camera the spec's (scaled to its size), the same T_rig_cam."""
        if spec_rig is None or self.rig is None:
            self.problems.append(
                f"{DATASET_JSON}: rig: " + ("the dataset has a rig but the spec has one "
                                            "[camera]" if spec_rig is None else
                                            "missing, but the spec has [[cameras]] (a rig)"))
            return
        names, theirs = [m.name for m in self.rig], [m.name for m in spec_rig]
        if names != theirs:
            self.problems.append(f"{DATASET_JSON}: rig.cameras: {', '.join(names) or 'none'}, "
                                 f"but the spec's [[cameras]] are {', '.join(theirs)}")
            return
        for k, (mine, spec_member) in enumerate(zip(self.rig, spec_rig, strict=True)):
            where = f"rig.cameras[{k}]"
            if mine.camera is not None:
                self._compare_cameras(spec_member.camera, mine.camera, f"{where}.camera",
                                      f"spec's cameras[{k}]")
            if not np.isfinite(mine.T_rig_cam).all():
                continue  # not a matrix: the quick check said so
            self._close(mine.T_rig_cam.tolist(), spec_member.T_rig_cam, f"{DATASET_JSON}: "
                        f"{where}.T_rig_cam", POSE_ATOL, f"the spec's cameras[{k}] pose")

    def _check_timing(self, spec: Any) -> None:
        """Item 8's timing records: the ``camera`` record's ``timing`` is
        render.dataset_format.timing_record of the spec's (first) camera, each rig entry's
        ``timing`` its camera's, and each is there exactly when that camera's timing is not the
        default (the writer's rule); values copied from the spec, so compared exactly. The
        ``lens`` records likewise (render/lens.py: Lens.record, there exactly when the lens is
        not the default; before, an edited or removed lens record passed)."""
        first = "the spec's camera" if spec.rig is None else "the spec's cameras[0]"
        self._compare_timing(self.raw.get("camera"), spec.frame_cameras[0].timing, "camera",
                             first)
        self._compare_lens(self.raw.get("camera"), spec.frame_cameras[0].lens, "camera", first)
        rig = self.raw.get("rig")
        entries = rig.get("cameras") if isinstance(rig, dict) else None
        if spec.rig is None or not isinstance(entries, list) or len(entries) != len(spec.rig):
            return  # no rig, or not the spec's cameras: _compare_rigs said so
        for k, (entry, member) in enumerate(zip(entries, spec.rig, strict=True)):
            if isinstance(entry, dict) and entry.get("name") == member.name:
                self._compare_timing(entry, member.timing, f"rig.cameras[{k}]",
                                     f"the spec's cameras[{k}]")
                self._compare_lens(entry, member.lens, f"rig.cameras[{k}]",
                                   f"the spec's cameras[{k}]")

    def _compare_timing(self, record: Any, timing: CameraTiming, where: str, what: str
                        ) -> None:
        """``record``'s ``timing`` (at ``where``) against timing_record(``timing``): absent
        for the default timing, equal (exactly) otherwise; one line."""
        if not isinstance(record, dict):
            return  # reported with the size
        if timing.trivial:
            if "timing" in record:
                self.problems.append(
                    f"{DATASET_JSON}: {where}.timing: {what} has the default timing (global "
                    "shutter, instant exposure, no time offset), so its record has none")
            return
        if "timing" not in record:
            self.problems.append(f"{DATASET_JSON}: {where}.timing: missing, but {what} has a "
                                 f"timing (render.dataset_format.timing_record)")
            return
        difference = first_difference(record["timing"], jsonable(timing_record(timing)),
                                      f"{where}.timing", 0.0)
        if difference:
            self.problems.append(f"{DATASET_JSON}: {difference}, unlike {what}'s timing")

    def _compare_lens(self, record: Any, lens: Lens, where: str, what: str) -> None:
        """``record``'s ``lens`` (at ``where``) against ``lens.record()``: absent for the
        default lens, equal (exactly: the values are the spec's) otherwise; one line."""
        if not isinstance(record, dict):
            return  # reported with the size
        if lens.trivial:
            if "lens" in record:
                self.problems.append(f"{DATASET_JSON}: {where}.lens: {what} has the default "
                                     "lens (no vignetting, aperture or PSF), so its record "
                                     "has none")
            return
        if "lens" not in record:
            self.problems.append(f"{DATASET_JSON}: {where}.lens: missing, but {what} has a lens "
                                 "(render/lens.py: Lens.record)")
            return
        difference = first_difference(record["lens"], jsonable(lens.record()), f"{where}.lens",
                                      0.0)
        if difference:
            self.problems.append(f"{DATASET_JSON}: {difference}, unlike {what}'s lens")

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
        poses = None if self.reference is None else [  # the poses of the spec's views
            f.T_world_rig for f in self.reference if f.ordinal == 0]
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

    def _check_imu_record(self) -> None:
        """Item 10: dataset.json's ``imu`` record is render.dataset_format.imu_record of the
        spec (rate, T_rig_imu, gravity, noise values, biases, seed, span, spline knots, file
        names, conventions): one line at the first difference. Its ``sha256`` is the quick
        check's (the files' digests); its presence too (one line for a missing record). Also
        computes the frames' motion (render.dataset_format.frame_motion) checked per frame."""
        try:
            self.motion = frame_motion(self.spec)
        except Exception as err:  # the spec's spline cannot be evaluated
            self.problems.append(f"{DATASET_JSON}: spec: its frames' velocities cannot be "
                                 f"computed ({one_line(err)})")
        stored = self.raw.get("imu")
        if self.spec.imu is None or not isinstance(stored, dict):
            return  # absent where the spec has none, or reported by the quick check
        digests = stored.get("sha256")
        try:
            expected = jsonable(imu_record(self.spec, dict.fromkeys(IMU_FILES, ""),
                                           imu_span(self.spec)))
        except Exception as err:  # the spec's IMU cannot be sampled
            self.problems.append(f"{DATASET_JSON}: imu: cannot be recomputed from the spec "
                                 f"({one_line(err)})")
            return
        expected["sha256"] = digests  # the quick check's: equal to files' digests
        pose = expected.pop("T_rig_imu")
        mine = {k: v for k, v in stored.items() if k != "T_rig_imu"}
        difference = first_difference(mine, expected, "imu", IMU_COPIED_ATOL)
        if difference is None:
            difference = first_difference(stored.get("T_rig_imu"), pose, "imu.T_rig_imu")
        if difference:
            self.problems.append(f"{DATASET_JSON}: {difference}, unlike the spec's [imu]")

    def imu_files(self, root: Path) -> list[str]:
        """Item 11 (the full check): the IMU's files re-derived from the spec
        (render.dataset_format.imu_files, what the writer wrote) against the folder's, byte for
        byte; one line per file that differs, at its first differing line and column. A file
        that is missing or unreadable is the checksum's line, not this one's."""
        if self.spec is None or self.spec.imu is None:
            return []
        try:
            derived, _ = imu_files(self.spec)
        except Exception as err:  # the spec's IMU cannot be simulated
            return [f"{DATASET_JSON}: imu: its files cannot be re-derived from the spec "
                    f"({one_line(err)})"]
        lines = []
        for name, data in derived.items():
            path = root / name
            try:
                found = read_capped(path, len(data) + IMU_FILE_SLACK)
            except (OSError, UnreadableFileError):
                if path.is_file() and not path.is_symlink():  # larger than the cap
                    lines.append(f"{name}: is not the IMU the spec makes "
                                 f"(render.dataset_format.imu_files): more than "
                                 f"{len(data) + IMU_FILE_SLACK} bytes, the spec's IMU makes "
                                 f"{len(data)}")
                continue  # missing or not a file: the checksum's line says so
            if found != data:
                where = _first_line_difference(name, found, data)
                lines.append(f"{name}: is not the IMU the spec makes "
                             f"(render.dataset_format.imu_files): {where}")
        return lines

    def _frames_without_the_scene_file(self, err: Exception) -> list[Any] | None:
        """The spec's frames without the occlusion test, where only that needs what is not
        here: a Mitsuba scene file's meshes or textures (dataset.json embeds the XML, but the
        files it loads are only sha256s, so a moved dataset cannot load the scene). Which
        corners its shapes hide is then not re-derived, and a note says so; None where the
        frames cannot be made for another reason (or the scene has no scene file)."""
        if self.spec is None or self.spec.scene.mitsuba is None:
            return None
        try:
            frames = build_frames(self.spec, occlusion=False)
        except Exception:
            return None
        self.occlusion_checked = False
        self.notes.append(f"corners_hidden: not re-derived, the Mitsuba scene file cannot be "
                          f"loaded here ({one_line(err)[:160]}); each frame's seen and hidden "
                          "corners together are checked against the spec's")
        return frames

    def _reference_frames(self, n_frames: int) -> None:

        try:
            frames = build_frames(self.spec)
        except Exception as err:  # a spec whose views cannot be made
            frames = self._frames_without_the_scene_file(err)
            if frames is None:
                self.problems.append(f"{DATASET_JSON}: spec: its frames cannot be made "
                                     f"({one_line(err)})")
                return
        if n_frames > len(frames):
            self.problems.append(f"{DATASET_JSON}: frames: {n_frames} frames, the spec makes "
                                 f"only {len(frames)}")
        rig_size = len(self.spec.frame_cameras)
        if n_frames % rig_size:  # --frames counts poses: every camera of each pose is there
            self.problems.append(f"{DATASET_JSON}: frames: {n_frames} frames is not a whole "
                                 f"number of rig poses (each pose has {rig_size} cameras)")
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
        if frame.camera is not None:  # the frame's own camera (a rig's); None: unknown
            own.camera = self.cameras.get(frame.camera)
            own.size = self.sizes.get(frame.camera)
            own._valid = self._valids.get(frame.camera)
        else:
            own.camera = own.size = own._valid = None
        own._frame(root, frame, names)
        return own.problems

    def _frame(self, root: Path, frame: FrameEntry, names: dict[str, str]) -> None:
        reference = self._reference_frame(frame)
        if reference is not None:
            self._check_truth(frame, reference)
        known, exposure = self._recorded_exposure(frame)
        if not self.images:
            return
        read = None
        if "exr" in names:
            read = self._check_exr(root / names["exr"], names["exr"])
        if read is not None and exposure is not None:
            exposure = self._check_auto_exposure(frame, read[0], exposure, names["exr"])
        if read is not None and reference is not None and VIGNETTING_CHANNEL in read[0]:
            self._check_vignetting(read[0][VIGNETTING_CHANNEL], reference, names["exr"])
        if "image" in names:
            png = self._decode_png(root / names["image"], names["image"])
            if png is not None and read is not None and reference is not None and known:
                stream = frame_stream(reference.index, reference.ordinal, reference.rig_size)
                self._check_response(png, read[1], stream, reference.ordinal, names["image"],
                                     names["exr"], exposure)

    def _check_vignetting(self, layer: np.ndarray, ref: Any, name: str) -> None:
        """The ``vignetting`` layer against render/lens.py's vignetting_layer of the frame's
        camera and lens, within VIGNETTING_ATOL."""
        if ref.camera_model is None or ref.camera_model.size != layer.shape[::-1]:
            return
        error = np.abs(layer - vignetting_layer(ref.camera_model, ref.lens))
        if error.max() > VIGNETTING_ATOL:
            self.problems.append(f"{name}: vignetting layer differs from the lens's V(theta) "
                                 f"by up to {float(error.max()):.3g} at "
                                 f"{int(np.count_nonzero(error > VIGNETTING_ATOL))} pixel(s) "
                                 f"(tolerance {VIGNETTING_ATOL:g})")

    def _recorded_exposure(self, frame: FrameEntry) -> tuple[bool, float | None]:
        """The frame's recorded auto-exposure k (``auto_exposure.exposure``): (True, k) with
        auto-exposure, (True, None) without (the spec's k applies; or the spec is unknown),
        (False, None) with a problem line when the spec has auto-exposure and the record is
        missing or malformed (the response cannot be checked then), or when a frame records
        one the spec's response does not make."""
        if self.spec is None:
            return True, None
        record = frame.raw.get("auto_exposure")
        if self.spec.response.auto_exposure is None:
            if "auto_exposure" in frame.raw:
                self.problems.append(f"{frame.where}.auto_exposure: the spec's response has no "
                                     "auto-exposure, so its frames record none")
            return True, None
        if not isinstance(record, dict):
            self.problems.append(
                f"{frame.where}.auto_exposure: " + ("missing" if record is None else
                                                   f"must be an object, got {kind_of(record)}")
                + " (the spec's response has auto-exposure: every frame records its exposure)")
            return False, None
        value = record.get("exposure")
        if isinstance(value, bool) or not isinstance(value, int | float) or not (
                0.0 < value < math.inf):
            self.problems.append(f"{frame.where}.auto_exposure.exposure: must be a positive "
                                 f"finite number (the frame's chosen exposure), got "
                                 f"{short(value)}")
            return False, None
        return True, float(value)

    def _check_auto_exposure(self, frame: FrameEntry, layers: dict[str, np.ndarray],
                             exposure: float, exr: str) -> float:
        """The frame's ``auto_exposure`` record against the one re-derived from its EXR's
        layers (render.encode.frame_exposure: the board mask, the luminance statistic, k):
        ``exposure``, ``statistic`` and ``exposure_s`` to AUTO_EXPOSURE_RTOL, ``board_pixels``
        exactly; one line at the first difference. Returns the k the PNG is checked at: the
        recorded one, or the EXR's where the record differs (the line says so, and the PNG,
        made at the EXR's k, is not blamed for the record's edit)."""
        derived_k, derived = frame_exposure(self.spec, layers)
        stored = frame.raw["auto_exposure"]
        for key in ("exposure", "board_pixels", "statistic", "exposure_s"):
            mine, theirs = stored.get(key), derived.get(key)
            if key not in derived and key not in stored:
                continue
            if key == "board_pixels" or theirs is None or mine is None:
                same = mine == theirs and not isinstance(mine, bool)
            else:
                same = (isinstance(mine, int | float) and not isinstance(mine, bool)
                        and abs(mine - theirs) <= AUTO_EXPOSURE_RTOL * abs(theirs))
            if not same:
                self.problems.append(
                    f"{frame.where}.auto_exposure.{key}: {short(mine)}, but {exr}'s board "
                    f"gives {theirs!r}" + ("" if key == "board_pixels" else
                                           f" (relative tolerance {AUTO_EXPOSURE_RTOL:g})"))
                return float(derived_k)
        return exposure

    def _reference_frame(self, frame: FrameEntry) -> Any | None:
        """The frame the spec makes at this position, or None when it cannot be known."""
        if self.spec is None:
            return None
        if self.reference is None or frame.index >= len(self.reference):
            return None
        reference = self.reference[frame.index]
        if frame.id is not None and frame.camera is not None and (
                frame.id, frame.camera) != (reference.id, reference.camera):
            shown = reference.key if reference.camera else reference.id
            self.problems.append(f"{frame.where}.{'id' if frame.id != reference.id else 'camera'}"
                                 f": the spec's frame {frame.index} is {shown!r} (frames "
                                 "missing or out of order)")
        return reference

    def _check_truth(self, frame: FrameEntry, ref: Any) -> None:
        where, problems = frame.where, self.problems
        stamp = frame.raw.get("timestamp_ns")
        if stamp != ref.timestamp_ns or isinstance(stamp, bool):
            expected = "none" if ref.timestamp_ns is None else f"{ref.timestamp_ns} ns"
            problems.append(f"{where}.timestamp_ns: {short(stamp)} is not the spec's "
                            f"timestamp ({expected})")
        t_frame = frame.raw.get("t_frame_ns")
        if ref.time_ns is None:
            if "t_frame_ns" in frame.raw:
                problems.append(f"{where}.t_frame_ns: only the frames of a camera with a "
                                "timing (time_offset, exposure or a rolling shutter) carry one")
        elif t_frame != ref.time_ns or isinstance(t_frame, bool):
            found = "missing" if "t_frame_ns" not in frame.raw else short(t_frame)
            problems.append(f"{where}.t_frame_ns: {found}, not the spec's t_frame "
                            f"({ref.time_ns} ns: timestamp_ns + the camera's time_offset)")
        poses = [("T_cam_world", ref.T_cam_world), ("T_world_cam", ref.T_world_cam)]
        if ref.camera:  # a rig's frame: its camera and the rig's pose too
            poses.append(("T_world_rig", ref.T_world_rig))
        elif "T_world_rig" in frame.raw:
            problems.append(f"{where}.T_world_rig: a one-camera dataset's frames have none "
                            "(there is no rig)")
        for key, expected in poses:
            self._close(frame.raw.get(key), expected, f"{where}.{key}", POSE_ATOL,
                        "the spec's pose")
        if self.motion is not None:  # a spline sequence's velocities (item 10)
            motion = self.motion.get(ref.timestamp_ns)
            for key in ("v_world_rig", "omega_rig"):
                if motion is not None:
                    self._close(frame.raw.get(key), np.array(motion[key]), f"{where}.{key}",
                                MOTION_ATOL, "the spec's spline")
                elif key in frame.raw:
                    problems.append(f"{where}.{key}: only the frames of a spline sequence "
                                    "(views.interpolation = 'bspline') carry one")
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
            if not self.occlusion_checked:  # seen + hidden against the unoccluded truth
                valid = _seen_or_hidden(valid, stored.get("corners_hidden"))
            if (not isinstance(valid, list) or not all(isinstance(v, bool) for v in valid)
                    or valid != truth.corners_valid.tolist()):
                problems.append(f"{at}.corners_valid: differs from the spec's visibility")
            if self.occlusion_checked and (stored.get("corners_hidden")
                                           != hidden_record(truth).get("corners_hidden")):
                problems.append(f"{at}.corners_hidden: differs from the corners the spec's "
                                "scene hides (render/occlusion.py)")
            self._check_corners(stored.get("corners_px"), truth, at)
            self._check_corner_times(stored, truth, at, timing_ns(ref.timing)[2])
            self._check_blur(stored, ref, truth, at)

    def _check_blur(self, stored: dict[str, Any], ref: Any, truth: Any, at: str) -> None:
        """A lens's predicted ``blur`` at the board (render.dataset_format.target_blur):
        there exactly when the camera's lens has an aperture or a PSF, each value within
        CAMERA_RTOL (relative) of the spec's."""
        expected = target_blur(ref, truth).get("blur")
        blur = stored.get("blur")
        if expected is None:
            if "blur" in stored:
                self.problems.append(f"{at}.blur: only a camera with an aperture or a PSF "
                                     "(its lens) has a predicted blur")
            return
        for key, value in expected.items():
            got = blur.get(key) if isinstance(blur, dict) else None
            ok = (isinstance(got, int | float) and not isinstance(got, bool)
                  and math.isclose(got, value, rel_tol=CAMERA_RTOL, abs_tol=1e-12))
            if not ok:
                self.problems.append(f"{at}.blur.{key}: {short(got)}, not the lens's "
                                     f"prediction {value:.6g} (render/lens.py: board_blur)")
                return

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

    def _check_corner_times(self, stored: dict[str, Any], truth: Any, at: str,
                            line_delay_ns: int) -> None:
        """A rolling shutter's ``corner_times_ns`` (each corner's time after t_frame, null
        where invalid): there exactly when the spec's truth has them, each within
        CORNER_TIME_TOL_ROWS x ``line_delay_ns``; one line at the worst corner."""
        times = stored.get("corner_times_ns")
        if truth.corner_times_ns is None:
            if "corner_times_ns" in stored:
                self.problems.append(f"{at}.corner_times_ns: only a rolling shutter's targets "
                                     "carry one (each corner's row time)")
            return
        n = len(truth.corners_valid)
        if not isinstance(times, list) or len(times) != n:
            self.problems.append(f"{at}.corner_times_ns: must list {n} times (ns after "
                                 "t_frame, null where the corner is not visible)")
            return
        tol = CORNER_TIME_TOL_ROWS * line_delay_ns
        worst, worst_k = 0.0, None
        for k, (value, ok, exact) in enumerate(zip(times, truth.corners_valid,
                                                   truth.corner_times_ns, strict=True)):
            if not ok:
                if value is not None:
                    self.problems.append(f"{at}.corner_times_ns[{k}]: must be null (the "
                                         "corner is not visible)")
                    return
                continue
            number = (isinstance(value, int | float) and not isinstance(value, bool)
                      and math.isfinite(value))
            error = abs(value - float(exact)) if number else math.inf
            if error > worst:
                worst, worst_k = error, k
        if worst > tol:
            shown_error = "not a finite number" if worst == math.inf else f"{worst:.3g} ns"
            self.problems.append(f"{at}.corner_times_ns[{worst_k}]: {shown_error} from the "
                                 f"spec's row time (tolerance {tol:.3g} ns: "
                                 f"{CORNER_TIME_TOL_ROWS:g} rows x the line delay)")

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

    def _check_exr(self, path: Path, name: str
                   ) -> tuple[dict[str, np.ndarray], np.ndarray] | None:
        """Layers, sizes, finiteness, the valid mask; the layers and their RGB (H, W, 3) when
        all is well."""

        if not path.is_file():
            return None
        try:
            with native_stderr() as said:
                layers, rgb = read_exr_rgb(path)
        except Exception as err:  # OpenEXR raises RuntimeError, ValueError... on a bad file
            self.problems.append(f"{name}: not a readable EXR ({exr_reason(err, said)})")
            return None
        ok = check_layers(name, list(layers), self.problems, recorded_channels(self.raw))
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
            return layers, rgb  # the file's R, G, B interleaved, as the writer's response read
        return layers, np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)

    def _valid_mask(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The camera's validity mask (H, W), as float32 (the EXR's layer) and its complement,
        computed once (only for a size an EXR has)."""
        if self._valid is None:  # the writer's rule, lifted in bands of rows (large frames)
            self._valid = _masks(valid_mask(self.camera))
        return self._valid

    def _decode_png(self, path: Path, name: str) -> np.ndarray | None:
        """The decoded 8-bit RGB image (H, W, 3), or 8-bit grayscale (H, W) where the PNGs are
        raw Bayer mosaics (:attr:`mono`), or None with a problem."""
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
        mode_wanted, ndim = ("L", 2) if self.mono else ("RGB", 3)
        if mode != mode_wanted or pixels.dtype != np.uint8 or pixels.ndim != ndim:
            # the header check (verify._check_png_header, run wherever the size is known)
            # said so already when it expected the same kind: one line for one fault
            if self.size is None or self.mono != self.mono_record:
                self.problems.append(
                    f"{name}: decodes as {mode}, not " + (
                        "8-bit grayscale (the raw Bayer mosaic of the spec's response.bayer)"
                        if self.mono else "8-bit RGB"))
            return None
        if self.size is None or pixels.shape[:2] != (self.size[1], self.size[0]):
            return None  # the header check reported the size
        return pixels

    def _check_response(self, png: np.ndarray, rgb: np.ndarray, stream: int, ordinal: int,
                        name: str, exr: str, exposure: float | None = None) -> None:
        """The PNG against the spec's response of the EXR's RGB with the noise of the frame's
        random ``stream`` (render.encode.png_bytes: PCG64 seeded [seed, stream]), the fixed
        pattern of the rig's camera ``ordinal`` (seeded by the spec seed, passed as such) and
        the frame's auto-exposure k ``exposure`` (None: the spec's). A PNG of another shape
        than the response's image (RGB against a raw mosaic) is a problem too."""
        try:
            expected = apply_response(rgb, self.spec.response,
                                      np.random.default_rng([self.spec.seed, stream]),
                                      self.version,  # the rule of the dataset's format
                                      exposure=exposure, pattern_seed=self.spec.seed,
                                      pattern_camera=ordinal)
        except ValueError as err:  # an absurd noise model (numpy refuses the Poisson mean)
            self.problems.append(f"{name}: the spec's camera response cannot be applied to "
                                 f"{exr} ({one_line(err)})")
            return
        if png.shape != expected.shape:
            def kind(shape: tuple[int, ...]) -> str:
                return "one channel" if len(shape) == 2 else f"{shape[2]} channels"
            self.problems.append(f"{name}: {kind(png.shape)}, but the spec's camera response "
                                 f"of {exr} has {kind(expected.shape)}")
            return
        error = int(np.max(np.abs(expected.astype(np.int16) - png.astype(np.int16))))
        if error > RESPONSE_TOL_LEVELS:
            self.problems.append(f"{name}: is not the camera response of {exr}'s R, G, B "
                                 f"(off by up to {error} levels of 255)")


def imu_span(spec: Any) -> dict[str, int]:
    """The ``imu`` record's span (``samples``, ``first_ns``, ``last_ns``) without simulating
    the IMU: render.imu.sample_times at the duration render.dataset_format.imu_samples
    passes (the sequence's first frame to its last), so the records' check stays cheap."""
    from omnisynth.render.imu import sample_times

    stamps = spec.views.timestamps_ns
    t = sample_times(spec.views.spline, spec.imu.rate_hz, (stamps[-1] - stamps[0]) / 1e9)
    return {"samples": len(t), "first_ns": int(t[0]), "last_ns": int(t[-1])}


def _first_line_difference(name: str, found: bytes, expected: bytes) -> str:
    """Where ``found`` (an IMU CSV file) first differs from ``expected``: its line (1-based),
    the sample's timestamp and the column's header name, the value found and the expected."""
    mine, theirs = found.splitlines(), expected.splitlines()
    k = next((i for i, (a, b) in enumerate(zip(mine, theirs, strict=False)) if a != b),
             min(len(mine), len(theirs)))
    if len(mine) == len(theirs) == k:
        return "the same lines with other line endings (the writer's: one '\\n' after each)"
    if k >= len(mine) or k >= len(theirs):
        return f"{len(mine)} lines, the spec's IMU has {len(theirs)}"
    if k == 0:
        return f"line 1 (the header): {shown(mine[0].decode(errors='replace'))}"
    header = (IMU_DATA_HEADER if name == IMU_FILES[0] else IMU_TRUTH_HEADER).split(",")
    a = mine[k].decode(errors="replace").split(",")
    b = theirs[k].decode(errors="replace").split(",")
    j = next((i for i, (x, y) in enumerate(zip(a, b, strict=False))
              if x != y), min(len(a), len(b)))
    if j >= len(a) or j >= len(b):
        return f"line {k + 1}: {len(a)} columns, the spec's IMU has {len(b)}"
    return (f"line {k + 1} (t = {b[0]} ns), column {header[j]!r}: {shown(a[j])}, the "
            f"spec's IMU gives {b[j]}")


def _masks(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The validity mask, as float32 (the EXR's ``valid`` layer) and its complement."""
    return valid, valid.astype(np.float32), ~valid


def _record_camera(record: Any, where: str, problems: list[str]) -> Any | None:
    """The camera of a dataset.json camera record (``camera``, or a rig camera's at
    ``where``) from its ``model`` and ``parameters``, checked against its width/height and
    its other forms (exactly: every form is written from the same float64 values): the
    unified model's K/D/xi and Kalibr form; another model's record has exactly the keys
    render.dataset_format.camera_record writes for it (no K/D/xi: they would misstate it),
    beside ``timing``, a timed camera's, and ``lens``, a camera's with a lens
    (FullCheck._check_timing compares both with the spec's; a rig entry's camera record holds
    neither, :func:`_rig_cameras`)."""
    if not isinstance(record, dict):
        return None  # reported with the size
    model = record.get("model")
    if not isinstance(model, str) or model not in MODELS:
        problems.append(f"{DATASET_JSON}: {where}.model: must be one of {', '.join(MODELS)}, "
                        f"got {short(model)}")
        return None
    try:
        camera = MODELS[model].from_dict(get_field(record, "parameters", dict,
                                                   f"{where}.parameters", problems) or {},
                                         where=f"{where}.parameters")
    except Exception as err:  # garbage parameters: a problem line, not an exception
        if isinstance(record.get("parameters"), dict):  # the model names fields camera.NAME
            message = re.sub(r"^camera\.(?!parameters)", f"{where}.parameters.", one_line(err))
            problems.append(f"{DATASET_JSON}: {message}")
        return None
    for key in ("width", "height"):
        if record.get(key) != getattr(camera, key):
            problems.append(f"{DATASET_JSON}: {where}.{key}: {short(record.get(key))}, but "
                            f"{where}.parameters.{key} is {getattr(camera, key)}")
    if isinstance(camera, UnifiedCamera):
        _unified_forms(record, camera, where, problems)
    else:
        expected, found = set(camera_record(camera)), set(record) - {"timing", "lens"}
        if found - expected:
            problems.append(f"{DATASET_JSON}: {where}: {', '.join(sorted(found - expected))} "
                            f"not part of a {model} camera's record (K, D, xi and kalibr are "
                            "the omnidir model's forms)")
        if expected - found:
            problems.append(f"{DATASET_JSON}: {where}: missing "
                            f"{', '.join(sorted(expected - found))}")
    return camera


def _unified_forms(record: dict[str, Any], camera: UnifiedCamera, where: str,
                   problems: list[str]) -> None:
    """The unified camera's OpenCV form (K, D, xi) and Kalibr form (None exactly when there
    is skew) against its parameters."""
    K, D = matrix_of(record.get("K"), (3, 3)), matrix_of(record.get("D"), (4,))
    xi = record.get("xi")
    if K is None or D is None or isinstance(xi, bool) or not isinstance(xi, int | float):
        problems.append(f"{DATASET_JSON}: {where}.K/D/xi: must be a 3x3 matrix, 4 numbers and "
                        "a number")
    else:
        try:
            opencv = UnifiedCamera.from_opencv(K, D, xi, camera.width, camera.height)
        except CameraParameterError as err:
            problems.append(f"{DATASET_JSON}: {where}.K/D/xi: not a camera ({one_line(err)})")
        else:
            _same_camera(opencv, camera, f"{where}.K/D/xi", problems, where)
    kalibr = record.get("kalibr", "missing")
    if camera.s != 0.0:
        if kalibr is not None:
            problems.append(f"{DATASET_JSON}: {where}.kalibr: must be null for a camera with "
                            "skew (Kalibr's omni model has none)")
    elif not isinstance(kalibr, dict):
        problems.append(f"{DATASET_JSON}: {where}.kalibr: must be an object (the Kalibr omni "
                        f"form of a camera without skew), got {kind_of(kalibr)}")
    else:
        try:
            other = UnifiedCamera.from_kalibr(kalibr)
        except Exception as err:  # malformed Kalibr form
            problems.append(f"{DATASET_JSON}: {where}.kalibr: not a camera ({one_line(err)})")
        else:
            _same_camera(other, camera, f"{where}.kalibr", problems, where)


def _rig_cameras(raw: dict[str, Any], problems: list[str]
                 ) -> tuple[RigCamera, ...] | None:
    """dataset.json's ``rig`` cameras (camera None where its record is bad; the structure's
    faults are the quick check's, verify._camera_sizes), each record checked like
    ``camera``, which must be the first one's record; None for a one-camera dataset."""
    rig = raw.get("rig")
    if rig is None:
        return None
    entries = rig.get("cameras") if isinstance(rig, dict) else None
    out: list[RigCamera] = []
    for k, entry in enumerate(entries if isinstance(entries, list) else []):
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
            continue  # reported by the quick check
        where = f"rig.cameras[{k}].camera"
        member = _record_camera(entry.get("camera"), where, problems)
        for key in ("timing", "lens"):
            if isinstance(entry.get("camera"), dict) and key in entry["camera"]:
                problems.append(f"{DATASET_JSON}: {where}.{key}: a rig camera's {key} is its "
                                f"entry's (rig.cameras[{k}].{key}), not part of its camera "
                                "record")
        pose = matrix_of(entry.get("T_rig_cam"), (4, 4))
        out.append(RigCamera(name=entry["name"], camera=member,
                             T_rig_cam=np.full((4, 4), np.nan) if pose is None else pose))
        if k == 0 and isinstance(raw.get("camera"), dict):  # its timing: the spec's (item 8)
            untimed = {key: v for key, v in raw["camera"].items()
                       if key not in ("timing", "lens")}
            difference = first_difference(untimed, entry.get("camera"), "camera")
            if difference:
                problems.append(f"{DATASET_JSON}: {difference}, unlike rig.cameras[0].camera "
                                "(the first camera's record)")
    return tuple(out)


def _same_camera(other: Any, camera: Any, where: str, problems: list[str],
                 record: str = "camera") -> None:
    """A problem when ``other`` (a form of the record ``record``, at ``where``) is not
    ``camera`` parameter for parameter (exactly)."""
    mine, theirs = camera.to_dict(), other.to_dict()
    differ = [k for k in mine if mine[k] != theirs[k]]
    if differ:
        k = differ[0]
        problems.append(f"{DATASET_JSON}: {where}: gives {k} = {theirs[k]!r}, but "
                        f"{record}.parameters.{k} is {mine[k]!r}")


def _target_records(spec: Any) -> list[dict[str, Any]]:
    """dataset.json's ``targets`` as the writer makes them from ``spec``."""
    return [{"id": t.board.id, **t.board.record(), "T_world_target": t.T_world_target.tolist(),
             **deformation_record(t)} for t in spec.targets]
