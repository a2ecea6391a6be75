"""What a dataset folder holds: its layout, dataset.json's records, the run key, the EXR's layers.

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
    README.md             the dataset card (render/dataset_card.py): what the dataset is, its
                          camera, counts, licence and authors, how to verify and load it
    contact_sheet.png     thumbnails of the frames, each labelled with its id; both card files
                          are written just before dataset.json, which lists their sha256
    imu0/data.csv         with an ``[imu]`` (render/spec_imu.py): the measured IMU samples in
                          EuRoC's columns (t ns, gyroscope xyz rad/s, accelerometer xyz m/s^2)
    imu0/truth.csv        their truth (IMU_TRUTH_HEADER): angular velocity, specific force,
                          the IMU's position, orientation and velocity, both biases; both
                          written after the frames, listed in ``files`` and ``imu``

The writer (render/dataset.py) makes these records and the validators
(omnisynth.validate.dataset.verify) and the exports read them back, so both sides take the
format version, the EXR's channels, the run key and the ``valid`` layer from here.
:class:`DatasetError` is what the writer raises when a dataset cannot be written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth.core.files import UnreadableFileError, sha256_capped
from omnisynth.core.version import __version__
from omnisynth.render.cameras import CameraModelBase, UnifiedCamera
from omnisynth.render.lens import Lens, board_blur
from omnisynth.render.mitsuba_file import read_scene_inputs
from omnisynth.render.scene import Frame, frame_poses, motion_records
from omnisynth.render.spec import MAX_ASSET_BYTES
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import CameraTiming, DatasetSpec
from omnisynth.render.targets.deformation import deformation_record

FORMAT_VERSION = 3
"""dataset.json's ``format_version`` (``software.omnisynth_format``): the layout and records
above. 3: the EXRs are RLE-compressed scanlines (:data:`EXR_COMPRESSION`; about 0.4x the CPU of
ZIP's deflate, the same values), the PNGs format 2's; 2: the PNG's noise is one normal draw per
value from a table (render/response.py, about a fifth of the cost of format 1's Poisson and
normal draws), ZIP EXRs; 1: Poisson and normal, ZIP EXRs."""
FORMAT_VERSIONS = (1, 2, 3)
"""The versions this omnisynth reads and verifies (each by its own rules: the camera response
of its PNGs is render.response's rule :func:`response_rule`, its EXRs' compression
:data:`EXR_COMPRESSION`); it writes FORMAT_VERSION."""
EXR_COMPRESSION = {1: "zip", 2: "zip", 3: "rle"}
"""Each format's EXR compression (render.exr.COMPRESSIONS): lossless both, standard since
OpenEXR 1.0 (every reader decodes them). ZIP: zlib over 16 scanlines; RLE: runs of equal bytes,
no dictionary, after the same byte split and delta."""


def response_rule(version: int) -> int:
    """The camera response rule (render.response.RESPONSE_VERSIONS) of format ``version``'s
    PNGs: 1 for format 1, 2 for formats 2 and 3 (3 changed only the EXRs)."""
    return 1 if version == 1 else 2


EXR_CHANNELS = ("R", "G", "B", "distance", "position.X", "position.Y", "position.Z",
                "normal.X", "normal.Y", "normal.Z", "valid")
"""The EXR's channels, in the order they are written (dataset.json ``render.exr_channels``)."""
VIGNETTING_CHANNEL = "vignetting"
"""The layer a dataset has after EXR_CHANNELS where a camera of its spec has vignetting
(render/lens.py: V(theta) of each pixel centre's chief ray, 0 where invalid; 1 inside the valid
region for a rig's camera without vignetting)."""


def exr_channels(spec: DatasetSpec) -> tuple[str, ...]:
    """The EXR's channels of a dataset of ``spec``: EXR_CHANNELS, then VIGNETTING_CHANNEL
    where a camera has vignetting (so every dataset without keeps its layers)."""
    vignetted = any(m.lens.has_vignetting for m in spec.frame_cameras)
    return EXR_CHANNELS + ((VIGNETTING_CHANNEL,) if vignetted else ())

CARD_README = "README.md"
CARD_CONTACT_SHEET = "contact_sheet.png"
CARD_FILES = (CARD_README, CARD_CONTACT_SHEET)
"""The dataset card's files, at the top of the folder (listed in dataset.json ``files``; a
dataset written before the card existed has neither, and verifies as it did)."""
CARD_TABLE = "dataset"
"""The spec's table the card's licence, authors and description come from (``[dataset]``):
left out of the run key, so a spec without it keeps its key and editing it re-renders nothing."""


class DatasetError(RuntimeError):
    """The dataset cannot be written (folder, resume conflict); the message says why."""


def camera_record(camera: CameraModelBase) -> dict[str, Any]:
    """The ``camera`` entry of dataset.json: the registry model's name and its parameters by
    name; for the unified model also its OpenCV form (K, D, xi) and Kalibr's."""
    record: dict[str, Any] = {"model": camera.MODEL, "width": camera.width,
                              "height": camera.height}
    if isinstance(camera, UnifiedCamera):
        record.update({"K": camera.K.tolist(), "D": camera.D.tolist(), "xi": camera.xi})
    record.update({
        "parameters": camera.to_dict(),
        "pixel_convention": "OpenCV: (0, 0) is the centre of the top-left pixel",
        "frame_convention": "OpenCV: x right, y down, z forward; metres",
    })
    if isinstance(camera, UnifiedCamera):
        record["kalibr"] = camera.to_kalibr() if camera.s == 0.0 else None
    return record


TIMING_CONVENTION = ("seconds; t_imu = t_cam + time_offset (Kalibr's timeshift_cam_imu); a "
                     "frame's t_frame = timestamp_ns + time_offset is row 0's mid-exposure, "
                     "row r's is t_frame + r line_delay (rolling), each row exposed for "
                     "exposure centred on it; the truth is each row's mid-exposure pose")


def timing_record(timing: CameraTiming) -> dict[str, Any]:
    """A camera's ``timing`` entry (only where it is not the default): time_offset, exposure,
    shutter, line_delay (rolling only), in seconds, and the convention."""
    return {"time_offset": timing.time_offset, "exposure": timing.exposure,
            "shutter": timing.shutter,
            **({"line_delay": timing.line_delay} if timing.rolling else {}),
            "convention": TIMING_CONVENTION}


def _timed(record: dict[str, Any], timing: CameraTiming, lens: Lens | None = None
           ) -> dict[str, Any]:
    """``record`` with ``timing`` where the timing is not the default and ``lens``
    (render/lens.py: Lens.record) where the lens is not (a default camera's record keeps its
    bytes)."""
    out = record if timing.trivial else {**record, "timing": timing_record(timing)}
    return out if lens is None or lens.trivial else {**out, "lens": lens.record()}


def rig_record(spec: DatasetSpec) -> dict[str, Any]:
    """dataset.json's ``rig`` entry of a rig: each camera's name (its folder), its camera
    record and T_rig_cam, and the convention."""
    assert spec.rig is not None
    return {"cameras": [_timed({"name": m.name, "folder": m.name,
                                "camera": camera_record(m.camera),
                                "T_rig_cam": m.T_rig_cam.tolist()}, m.timing, m.lens)
                        for m in spec.rig],
            "convention": "X_rig = T_rig_cam X_cam; a frame's T_world_cam = T_world_rig "
                          "T_rig_cam; views are the rig's poses"}


def frame_paths(folder: str, frame_id: str) -> dict[str, str]:
    """A frame's files relative to the dataset: ``image``, ``exr`` and its ``sidecar``, under
    ``folder`` ("" or a rig camera's ``cam0/``)."""
    return {"image": f"{folder}images/{frame_id}.png", "exr": f"{folder}exr/{frame_id}.exr",
            "sidecar": f"{folder}frames/{frame_id}.json"}


def frame_record(frame: Frame, rendered: dict[str, Any] | None = None) -> dict[str, Any]:
    """A frame's entry in dataset.json (and its sidecar); ``timestamp_ns`` for a sequence;
    ``t_frame_ns`` for a camera with a timing (render/spec_cameras.py): the IMU-clock time of
    row 0's mid-exposure, T_world_cam's time; ``corner_times_ns`` for a rolling shutter: each
    valid corner's time after t_frame (ns, its row v times the line delay; null where invalid);
    ``rendered``: what only the render knows, added at the end (``auto_exposure``: the
    exposure render.response chose for the frame, render.encode)."""
    stamp = {} if frame.timestamp_ns is None else {"timestamp_ns": frame.timestamp_ns}
    if frame.time_ns is not None:  # a timed camera's t_frame (IMU clock: row 0, mid-exposure)
        stamp["t_frame_ns"] = frame.time_ns
    paths = frame_paths(frame.folder, frame.id)
    rig = ({} if not frame.camera or frame.T_world_rig is None else
           {"camera": frame.camera, "T_world_rig": frame.T_world_rig.tolist()})
    return {
        "id": frame.id,
        **stamp,
        **rig,
        "image": paths["image"],
        "exr": paths["exr"],
        "T_cam_world": frame.T_cam_world.tolist(),
        "T_world_cam": frame.T_world_cam.tolist(),
        "targets": [
            {"id": t.id, "T_cam_target": t.T_cam_target.tolist(),
             "object_points": t.object_points.tolist(),
             "corners_px": [[None, None] if not ok else p.tolist()
                            for p, ok in zip(t.corners_px, t.corners_valid, strict=True)],
             "corners_valid": t.corners_valid.tolist(),
             **hidden_record(t),
             **({} if t.corner_times_ns is None else {"corner_times_ns": [
                 None if not ok else float(x)
                 for x, ok in zip(t.corner_times_ns, t.corners_valid, strict=True)]}),
             **target_blur(frame, t)}
            for t in frame.targets
        ],
        **(rendered or {}),
    }


def hidden_record(truth: Any) -> dict[str, Any]:
    """A target's ``corners_hidden`` entry (N bools: the corners another object hides,
    render/occlusion.py) where the frame has one; none otherwise, so a frame without
    occlusion keeps its bytes."""
    hidden = truth.corners_hidden
    return {} if hidden is None or not hidden.any() else {"corners_hidden": hidden.tolist()}


def target_blur(frame: Frame, truth: Any) -> dict[str, Any]:
    """A target's ``blur`` entry where the frame's lens has an aperture or a PSF: the
    predicted blur at the board (render/lens.py: board_blur of its valid corners: distance_m,
    f_local_px_per_rad, coc_radius_px = R |1/F - 1/D| f_local, psf_sigma_px); none otherwise
    (a frame without lens keeps its bytes)."""
    if frame.camera_model is None or not (frame.lens.has_aperture or frame.lens.has_psf):
        return {}
    points = truth.object_points[truth.corners_valid]
    cam = points @ truth.T_cam_target[:3, :3].T + truth.T_cam_target[:3, 3]
    blur = board_blur(frame.camera_model, frame.lens, cam)
    return {} if blur is None else {"blur": blur}


def software_versions() -> dict[str, str]:
    import drjit  # heavy: the format's readers (verify, the exports) never import Mitsuba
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


POSE_KEY_DECIMALS = 6
"""Poses enter the run key rounded to 1e-6 (m, and rotation-matrix entries): finer than any
change of route or height that matters, coarse enough that another machine's last-bit
differences in sin/cos (about 1e-16) flip a rounding with a chance of about 1e-10 per value,
so a dataset written on one machine keeps its key on another."""


def run_key(spec: DatasetSpec, versions: dict[str, str],
            poses: list[np.ndarray] | None = None) -> str:
    """Hash of everything that determines a frame: the whole spec as written, the effective
    settings after command-line overrides (camera, render, seed), every frame's pose (so that a
    navigation memory's key changes with its route and camera height, which only the poses
    carry), the sha256 of the files the spec names (a Mitsuba scene, a trajectory; only when
    it names some, so older keys stay) and the software versions that make the pixels; the
    spec's ``[dataset]`` table (the card's licence, authors, description) is left out: it makes
    no pixel, and a spec without it keeps the key it had before the table existed.
    ``poses``: every frame's T_world_cam where the caller has them (``frame_poses(spec)``)."""
    if poses is None:
        poses = frame_poses(spec)
    source = {k: v for k, v in spec.source.items() if k != CARD_TABLE}  # makes no pixel
    payload = {"spec": _json_safe(source), "camera": spec.camera.to_dict(),
               "render": dataclasses.asdict(spec.render), "seed": spec.seed,
               "poses": [np.round(p, POSE_KEY_DECIMALS).tolist() for p in poses],
               "versions": versions}
    if spec.rig is not None:  # a rig's cameras as rendered (after --resolution); a one-camera
        # spec's key has no such entry, so it keeps the key it had before rigs existed
        payload["rig"] = [{"name": m.name, "model": m.camera.MODEL, **m.camera.to_dict(),
                           "T_rig_cam": np.round(m.T_rig_cam, POSE_KEY_DECIMALS).tolist()}
                          for m in spec.rig]
    if spec.inputs:
        payload["inputs"] = {name: entry["sha256"] for name, entry in spec.inputs.items()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def dataset_record(spec: DatasetSpec, records: list[dict[str, Any]], versions: dict[str, str],
                   key: str, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """dataset.json's content from the frames' entries (see the module docstring)."""
    return {
        "format": "omnisynth-dataset", "format_version": FORMAT_VERSION,
        "name": spec.name, "description": spec.description, "seed": spec.seed,
        **({CARD_TABLE: spec.info.record()} if spec.info is not None else {}),
        "camera": _timed(camera_record(spec.camera), spec.frame_cameras[0].timing,
                         spec.frame_cameras[0].lens),
        **({"rig": rig_record(spec)} if spec.rig is not None else {}),
        "render": {**dataclasses.asdict(spec.render),
                   "rgb": "path tracer, box pixel filter, independent sampler",
                   "geometry_layers": "one ray through each pixel centre",
                   "exr_channels": list(exr_channels(spec))},
        "response": dataclasses.asdict(spec.response),
        # per target: its type and fields (Target.record(): for an AprilGrid also Kalibr's
        # numbering and basalt's id of each corner), mirrored by validate/dataset/verify_full.py
        "targets": [{"id": t.board.id, **t.board.record(),
                     "T_world_target": t.T_world_target.tolist(), **deformation_record(t)}
                    for t in spec.targets],
        "frames": [{k: v for k, v in r.items() if k not in ("sha256", "run_key")}
                   for r in records],
        "motions": [m for m in motion_records(spec)
                    if {m["first"], m["second"]} <= {r["id"] for r in records}],
        "files": {name: digest for r in records for name, digest in r["sha256"].items()},
        "spec": _json_safe(spec.source),
        **({"inputs": spec.inputs} if spec.inputs else {}),
        "software": versions,
        "command": " ".join(sys.argv),
        "run_key": key,
        **(extra or {}),
    }


# ---------------------------------------------------------------------------------------------
# The IMU (a spec's [imu]: render/spec_imu.py, simulated by render/imu.py)
# ---------------------------------------------------------------------------------------------

IMU_FOLDER = "imu0"
IMU_DATA = f"{IMU_FOLDER}/data.csv"
IMU_TRUTH = f"{IMU_FOLDER}/truth.csv"
IMU_FILES = (IMU_DATA, IMU_TRUTH)
IMU_DATA_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],"
                   "w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
"""imu0/data.csv's header: EuRoC's (its mav0/imu0/data.csv), the measured samples."""
IMU_TRUTH_HEADER = (
    "#timestamp [ns],w_x [rad s^-1],w_y [rad s^-1],w_z [rad s^-1],f_x [m s^-2],f_y [m s^-2],"
    "f_z [m s^-2],p_WI_x [m],p_WI_y [m],p_WI_z [m],q_WI_w [],q_WI_x [],q_WI_y [],q_WI_z [],"
    "v_WI_x [m s^-1],v_WI_y [m s^-1],v_WI_z [m s^-1],b_w_x [rad s^-1],b_w_y [rad s^-1],"
    "b_w_z [rad s^-1],b_a_x [m s^-2],b_a_y [m s^-2],b_a_z [m s^-2]")
"""imu0/truth.csv's header: per sample the true angular velocity w and specific force f (IMU
frame), the IMU's position p_WI, orientation q_WI (R_world_imu, Hamilton, w first) and velocity
v_WI in the world, the gyroscope's and the accelerometer's bias (IMU frame)."""
IMU_STREAM = 0x494D55
"""The IMU noise's stream: its seed is SeedSequence([spec seed, IMU_STREAM]) (:func:`imu_seed`),
apart from every camera frame's stream."""


def imu_seed(seed: int) -> int:
    """The IMU noise's PCG64 seed from the spec's seed: the first 63 bits of
    ``SeedSequence([seed, IMU_STREAM])``'s state, so --seed reseeds the IMU too."""
    state = np.random.SeedSequence([int(seed), IMU_STREAM]).generate_state(1, np.uint64)[0]
    return int(state) & ((1 << 63) - 1)


def _quaternions(rotations: np.ndarray) -> np.ndarray:
    """Unit quaternions (M, 4) as (w, x, y, z), w >= 0, of rotation matrices (M, 3, 3)
    (render.spline.so3_log's rotation vector r: (cos |r|/2, sin(|r|/2) r / |r|))."""
    from omnisynth.render.spline import so3_log

    r = so3_log(rotations)
    angle = np.linalg.norm(r, axis=1)
    safe = np.where(angle < 1e-12, 1.0, angle)
    half = np.where(angle < 1e-12, 0.5, np.sin(angle / 2) / safe)
    return np.column_stack([np.cos(angle / 2), half[:, None] * r])


def _csv(header: str, stamps: np.ndarray, values: np.ndarray) -> bytes:
    """CSV text: the header, then per row the integer stamp and every value with 17
    significant digits (float64 reads back bit for bit)."""
    body = np.char.mod("%.17g", values)
    lines = [header, *(f"{t}," + ",".join(row) for t, row in zip(stamps.tolist(), body,
                                                                     strict=True))]
    return ("\n".join(lines) + "\n").encode()


def imu_samples(spec: DatasetSpec) -> tuple[Any, Any]:
    """(render.imu.ImuSamples, render.imu.ImuKinematics) of the spec's IMU: samples at
    ``rate_hz`` from the sequence's first frame to its last (every frame of the spec, whatever
    --frames renders, so the IMU's files do not depend on it), along the views' spline, on
    T_rig_imu, noise seeded by :func:`imu_seed`."""
    from omnisynth.render.imu import ImuNoise, imu_kinematics, simulate_imu

    imu, spline = spec.imu, spec.views.spline
    stamps = spec.views.timestamps_ns
    noise = ImuNoise(imu.accelerometer_noise_density, imu.accelerometer_random_walk,
                     imu.gyroscope_noise_density, imu.gyroscope_random_walk)
    samples = simulate_imu(spline, imu.rate_hz, duration_s=(stamps[-1] - stamps[0]) / 1e9,
                           T_body_imu=imu.T_rig_imu, gravity=imu.gravity, noise=noise,
                           accel_bias0=imu.accel_bias, gyro_bias0=imu.gyro_bias,
                           seed=imu_seed(spec.seed))
    return samples, imu_kinematics(spline, samples.timestamps_ns, imu.T_rig_imu, imu.gravity)


def imu_files(spec: DatasetSpec) -> tuple[dict[str, bytes], dict[str, int]]:
    """The IMU's files by name (IMU_FILES): ``imu0/data.csv`` (EuRoC's columns: t, gyroscope
    xyz rad/s, accelerometer xyz m/s^2, measured) and ``imu0/truth.csv`` (IMU_TRUTH_HEADER);
    and their span: ``samples``, ``first_ns``, ``last_ns``."""
    samples, truth = imu_samples(spec)
    t = samples.timestamps_ns
    data = _csv(IMU_DATA_HEADER, t, np.hstack([samples.gyro, samples.accel]))
    exact = _csv(IMU_TRUTH_HEADER, t, np.hstack([
        samples.gyro_true, samples.accel_true, truth.position, _quaternions(truth.rotation),
        truth.velocity, samples.gyro_bias, samples.accel_bias]))
    return ({IMU_DATA: data, IMU_TRUTH: exact},
            {"samples": len(t), "first_ns": int(t[0]), "last_ns": int(t[-1])})


def imu_record(spec: DatasetSpec, digests: dict[str, str], span: dict[str, int]
               ) -> dict[str, Any]:
    """dataset.json's ``imu`` entry: rate, T_rig_imu, gravity, Kalibr's noise values, the
    initial biases, the noise's seed, the samples' ``span`` (:func:`imu_files`), the spline's
    knots, the files with their sha256 and the conventions."""
    imu, spline = spec.imu, spec.views.spline
    return {
        "folder": IMU_FOLDER, "rate_hz": imu.rate_hz, "T_rig_imu": imu.T_rig_imu.tolist(),
        "gravity": list(imu.gravity),
        "noise": {"accelerometer_noise_density": imu.accelerometer_noise_density,
                  "accelerometer_random_walk": imu.accelerometer_random_walk,
                  "gyroscope_noise_density": imu.gyroscope_noise_density,
                  "gyroscope_random_walk": imu.gyroscope_random_walk,
                  "units": "Kalibr's continuous-time: m/s^2/sqrt(Hz), m/s^3/sqrt(Hz), "
                           "rad/s/sqrt(Hz), rad/s^2/sqrt(Hz)",
                  "discretisation": "Kalibr's IMU noise model at dt = 1 / rate_hz: white "
                                    "sigma / sqrt(dt), bias steps sigma_b sqrt(dt)"},
        "accel_bias0": list(imu.accel_bias), "gyro_bias0": list(imu.gyro_bias),
        "seed": imu_seed(spec.seed), **span,
        "spline": {"start_ns": spline.start_ns, "knot_ns": spline.knot_ns,
                   "end_ns": spline.end_ns},
        "files": {"data": IMU_DATA, "truth": IMU_TRUTH},
        "sha256": {name: digests[name] for name in IMU_FILES},
        "conventions": {
            "frames": "X_rig = T_rig_imu X_imu; the rig's pose T_world_rig is the spline's",
            "gravity": "world coordinates, m/s^2 (omnisynth's worlds: y down, so +9.80665 y)",
            "data": "EuRoC's imu0/data.csv: measured gyroscope (rad/s) then accelerometer "
                    "(m/s^2), IMU frame",
            "truth": "true angular velocity and specific force f = R_world_imu^T (a - g) "
                     "(IMU frame), p_WI, q_WI (w, x, y, z), v_WI (world), biases (IMU frame)",
            "timestamps": "integer ns on the frames' clock: sample k at first_ns + round(k "
                          "1e9 / rate_hz), first_ns the first frame's timestamp_ns"},
    }


def frame_motion(spec: DatasetSpec) -> dict[int, dict[str, Any]]:
    """By timestamp_ns, the rig's velocity (world, m/s) and angular velocity (rig frame,
    rad/s) at each frame of a spline sequence (views.interpolation = "bspline"); empty for
    any other views."""
    from omnisynth.render.spec_types import TrajectoryViews

    views = spec.views
    if not isinstance(views, TrajectoryViews) or views.spline is None:
        return {}
    state = views.spline.evaluate(np.array(views.timestamps_ns, dtype=np.int64))
    return {t: {"v_world_rig": state.velocity[k].tolist(),
                "omega_rig": state.omega_body[k].tolist()}
            for k, t in enumerate(views.timestamps_ns)}


VALID_MASK_BLOCK_PX = 1 << 18
"""Pixels lifted at a time by :func:`valid_mask`: the lift's float64 temporaries (about 115 B a
pixel: a full 4096x4096 grid at once peaked at 1.9 GB) stay under 30 MB."""


def valid_mask(camera: CameraModelBase) -> np.ndarray:
    """The camera's validity mask (H, W): ``camera.unproject(camera.pixel_grid())[1]``,
    computed in bands of rows (the lift is per pixel, so the mask is the same bit for bit)."""
    rows = max(1, VALID_MASK_BLOCK_PX // camera.width)
    us = np.arange(camera.width, dtype=np.float64)
    out = np.empty((camera.height, camera.width), dtype=bool)
    for r0 in range(0, camera.height, rows):
        vs = np.arange(r0, min(camera.height, r0 + rows), dtype=np.float64)
        uu, vv = np.meshgrid(us, vs)
        out[r0:r0 + len(vs)] = camera.unproject(np.stack([uu, vv], axis=-1))[1]
    return out



@dataclass(frozen=True)
class InputFile:
    """One file a dataset was made from, as dataset.json's ``inputs`` records it."""

    name: str
    """Its name relative to the spec's folder (``scene.xml``, ``parts/mesh.obj``)."""
    sha256: str | None
    """The recorded digest (None where the entry is malformed or there is none)."""
    embedded: bool
    """Whether its text is in dataset.json (spec-named text files and included scene files);
    otherwise only its sha256 (and size) is (meshes, textures)."""
    checkable: bool
    """Whether these bytes can be checked against ``sha256``: embedded text can, a hashed file
    only where it is found (``base``) with the same digest."""
    note: str
    """One line saying what was or cannot be checked."""


def input_files(record: Any, base: Path | None = None) -> list[InputFile]:
    """The files dataset.json's ``record`` says it was made from, and what of each can be
    checked (never raises: the record is untrusted). ``base``: a folder to look for the hashed
    files in (the spec's folder, where the user has it); without it a hashed file is listed as
    not checkable. A Mitsuba scene's files that the record does not list (a dataset rendered
    before omnisynth recorded them) are listed with ``sha256`` None."""
    inputs = record.get("inputs") if isinstance(record, dict) else None
    inputs = inputs if isinstance(inputs, dict) else {}
    out = []
    for name, entry in inputs.items():
        digest = entry.get("sha256") if isinstance(entry, dict) else None
        if not isinstance(digest, str) or not isinstance(name, str):
            out.append(InputFile(str(name)[:200], None, False, False,
                                 "malformed inputs entry (no sha256)"))
            continue
        text = entry.get("text")
        if isinstance(text, str):
            same = hashlib.sha256(text.encode()).hexdigest() == digest
            out.append(InputFile(name, digest, True, same,
                                 "text embedded in dataset.json" if same else
                                 "text embedded in dataset.json does not match its sha256"))
            continue
        what = entry.get("what") if isinstance(entry.get("what"), str) else "a file"
        checkable, note = False, (f"{what[:80]}: only its sha256 is in dataset.json (the run key "
                                  "covers it); the file itself is not, so it cannot be checked")
        if base is not None:
            try:
                now = sha256_capped(base / name, MAX_ASSET_BYTES)[0]
            except (UnreadableFileError, OSError) as err:
                note = f"{what[:80]}: not checked ({base / name}: {err})"
            else:
                checkable = now == digest
                note = (f"{what[:80]}: {base / name} matches its sha256" if checkable else
                        f"{what[:80]}: {base / name} differs from the file the dataset was made "
                        "from")
        out.append(InputFile(name, digest, False, checkable, note))
    out.extend(InputFile(name, None, False, False, "named by the scene file but not recorded "
                         "(rendered before omnisynth recorded a scene's files): not checked")
               for name in _unrecorded_scene_files(record, inputs))
    return out


def _unrecorded_scene_files(record: Any, inputs: dict[str, Any]) -> list[str]:
    """Files the embedded Mitsuba scene names that ``inputs`` does not list."""
    spec = record.get("spec") if isinstance(record, dict) else None
    scene = spec.get("scene") if isinstance(spec, dict) else None
    name = scene.get("mitsuba") if isinstance(scene, dict) else None
    if not isinstance(name, str):
        return []
    missing: list[str] = []

    class Collect:
        def text(self, key: Any, where: str) -> str:
            entry = inputs.get(key)
            if not isinstance(entry, dict) or not isinstance(entry.get("text"), str):
                if key != name:
                    missing.append(key)
                raise SpecError(f"{where}: {key} not recorded")
            return entry["text"]

        def asset(self, key: str, where: str, what: str, magic: tuple[bytes, ...] = ()) -> None:
            if key not in inputs:
                missing.append(key)

        def confined(self, key: str, folder: str, where: str) -> None:
            pass

    try:
        read_scene_inputs(Collect(), name, "scene.mitsuba")
    except (SpecError, ValueError, RecursionError):
        pass  # verify reports a spec that does not parse; what was found is listed
    return missing
