"""basalt calibration.json (cereal JSON): ``{"value0": {"T_imu_cam": [...], "intrinsics":
[{"camera_type": ..., "intrinsics": {...}}, ...], "resolution": [[w, h], ...], IMU fields}}``,
one entry per camera (named cam0, cam1, ... here, in file order).

Checked against: VladyslavUsenko/basalt-headers include/basalt/serialization/
headers_serialization.h @48d8a00 (the keys and their order; noise values as 3-element
arrays), include/basalt/calibration/calibration.hpp @12b6290, include/basalt/camera/
generic_camera.hpp @18bb94b (the camera types), extended_camera.hpp @749d96d (eucm's keys
fx, fy, cx, cy, alpha, beta), and the shipped examples VladyslavUsenko/basalt
data/euroc_ds_calib.json @0cef943 and data/t265_kb4_calib.json @796d3a5 (notes:
/tmp/research/issue10.md section 4).

Mapping (basalt camera_type -> omnisynth registry; the keys are the same names):

* ``ucm`` fx, fy, cx, cy, alpha -> ucm (basalt's alpha form);
* ``eucm`` fx, fy, cx, cy, alpha, beta -> eucm;
* ``ds`` fx, fy, cx, cy, xi, alpha -> ds;
* ``kb4`` fx, fy, cx, cy, k1, k2, k3, k4 -> kb4;
* ``pinhole`` fx, fy, cx, cy -> omnidir with xi = 0 (fu = fx, fv = fy, u0 = cx, v0 = cy).

``T_imu_cam`` (px, py, pz, qx, qy, qz, qw: camera -> IMU) gives the poses in the IMU frame. A
file this module writes has the IMU fields of the file it was read from when that was a
basalt file, else basalt's defaults (zero biases, rate 200 Hz, noise arrays of the defaults,
a flat vignette of 15 knots of 1.0 per camera; identity T_imu_cam for a camera without a pose).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.render.cameras import (
    CameraModelBase,
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    UcmCamera,
    UnifiedCamera,
)
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import (
    NamedCamera,
    Parsed,
    ParsedCamera,
    fields_of,
    from_quaternion,
    load_json,
    mapping,
    shown,
    size,
    to_quaternion,
)

NAME = "basalt"
DESCRIPTION = "basalt calibration.json"
SEVERAL = True
TARGETS = (("ucm", {}), ("eucm", {}), ("ds", {}), ("kb4", {}))

TYPES: dict[str, tuple[type[CameraModelBase], tuple[str, ...]]] = {
    "ucm": (UcmCamera, ("fx", "fy", "cx", "cy", "alpha")),
    "eucm": (EucmCamera, ("fx", "fy", "cx", "cy", "alpha", "beta")),
    "ds": (DoubleSphereCamera, ("fx", "fy", "cx", "cy", "xi", "alpha")),
    "kb4": (KannalaBrandtCamera, ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4")),
    "pinhole": (UnifiedCamera, ("fx", "fy", "cx", "cy")),
}
IMU_DEFAULTS: dict[str, Any] = {
    "calib_accel_bias": [0.0] * 9, "calib_gyro_bias": [0.0] * 12, "imu_update_rate": 200.0,
    "accel_noise_std": [0.016] * 3, "gyro_noise_std": [0.000282] * 3,
    "accel_bias_std": [0.001] * 3, "gyro_bias_std": [0.0001] * 3, "cam_time_offset_ns": 0,
}
"""basalt's defaults (calib_bias.hpp, calibration.hpp), noise values as 3-element arrays."""
FLAT_VIGNETTE = {"value0": 0, "value1": 50000000000, "value2": [[1.0]] * 15}


def detect(text: str, path: Path) -> bool:
    return '"value0"' in text and '"intrinsics"' in text and '"camera_type"' in text


def _factory(cls: type[CameraModelBase], values: list[float]):
    def build(w: int, h: int) -> CameraModelBase:
        if cls is UnifiedCamera:
            fx, fy, cx, cy = values
            return UnifiedCamera(width=w, height=h, fu=fx, fv=fy, u0=cx, v0=cy, xi=0.0)
        return cls(w, h, *values)
    return build


def read(text: str, path: Path) -> Parsed:
    data = load_json(text)
    root = mapping(mapping(data, "the file").get("value0"), "value0")
    cams = root.get("intrinsics")
    if not isinstance(cams, list) or not cams:
        raise ValidationError(f"value0.intrinsics: expected a list of cameras, got "
                              f"{shown(cams)}")
    resolution = root.get("resolution")
    if resolution is not None and (not isinstance(resolution, list)
                                   or len(resolution) != len(cams)):
        raise ValidationError(f"value0.resolution: expected one [width, height] per camera "
                              f"({len(cams)}), got {shown(resolution)}")
    poses = root.get("T_imu_cam")
    if poses is not None and (not isinstance(poses, list) or len(poses) != len(cams)):
        raise ValidationError(f"value0.T_imu_cam: expected one pose per camera ({len(cams)}), "
                              f"got {shown(poses)}")
    parsed = []
    for i, cam in enumerate(cams):
        where = f"value0.intrinsics[{i}]"
        cam = mapping(cam, where)
        kind = cam.get("camera_type")
        if kind not in TYPES:
            raise ValidationError(f"{where}.camera_type: expected one of "
                                  f"{', '.join(map(repr, TYPES))}, got {shown(kind)}")
        cls, keys = TYPES[kind]
        values = fields_of(cam.get("intrinsics"), f"{where}.intrinsics", keys)
        stated = None
        if resolution is not None:
            res = resolution[i]
            if not isinstance(res, list) or len(res) != 2:
                raise ValidationError(f"value0.resolution[{i}]: expected [width, height], got "
                                      f"{shown(res)}")
            stated = size(*res, (f"value0.resolution[{i}][0]", f"value0.resolution[{i}][1]"))
        pose = None
        if poses is not None:
            pose = from_quaternion(*fields_of(poses[i], f"value0.T_imu_cam[{i}]",
                                              ("px", "py", "pz", "qx", "qy", "qz", "qw")),
                                   name=f"value0.T_imu_cam[{i}]")
        held = f"camera_type {kind}: intrinsics {', '.join(keys)}"
        parsed.append(ParsedCamera(f"cam{i}", _factory(cls, values), stated, pose, held))
    extras = {k: v for k, v in root.items() if k not in ("T_imu_cam", "intrinsics",
                                                         "resolution", "vignette")}
    if isinstance(root.get("vignette"), list) and len(root["vignette"]) == len(cams):
        extras["vignette"] = root["vignette"]
    return Parsed(parsed, "imu" if poses is not None else None, {"basalt": extras})


def holds(camera: CameraModelBase) -> str | None:
    if isinstance(camera, UnifiedCamera):
        if camera.xi == 0.0 and camera.s == 0.0 and not camera.has_distortion:
            return None
        return "basalt's models have no Mei distortion or skew (its ucm holds Mei without them)"
    if camera.MODEL not in TYPES:
        return f"basalt has no {camera.MODEL} model"
    return None


def _entry(camera: CameraModelBase) -> dict[str, Any]:
    reason = holds(camera)
    if reason is not None:
        raise ValidationError(reason)
    if isinstance(camera, UnifiedCamera):
        return {"camera_type": "pinhole", "intrinsics": {
            "fx": camera.fu, "fy": camera.fv, "cx": camera.u0, "cy": camera.v0}}
    kind = camera.MODEL
    return {"camera_type": kind, "intrinsics": {
        k: float(getattr(camera, k)) for k in TYPES[kind][1]}}


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    kept = dict(extras.get("basalt", {}))
    if len(cameras) > 1 and any(c.pose is None for c in cameras):
        raise ValidationError("a basalt calibration of several cameras needs their poses "
                              "(T_imu_cam), which the source does not give")
    intrinsics = []
    for named in cameras:
        try:
            intrinsics.append(_entry(named.camera))
        except ValidationError as err:
            raise ValidationError(f"{named.name}: {err}") from None
    root: dict[str, Any] = {
        "T_imu_cam": [to_quaternion(np.eye(4) if c.pose is None else c.pose) for c in cameras],
        "intrinsics": intrinsics,
        "resolution": [[int(c.camera.width), int(c.camera.height)] for c in cameras],
    }
    vignette = kept.pop("vignette", None)
    root |= {k: kept.get(k, v) for k, v in IMU_DEFAULTS.items()}
    root |= {k: v for k, v in kept.items() if k not in root}
    root["vignette"] = vignette if isinstance(vignette, list) and len(vignette) == len(
        cameras) else [FLAT_VIGNETTE] * len(cameras)
    return json.dumps({"value0": root}, indent=4) + "\n"
