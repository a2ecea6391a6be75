"""Kalibr camchain YAML (``cam0``, ``cam1``, ... each with camera_model, intrinsics,
distortion_model, distortion_coeffs, resolution, optional T_cn_cnm1 / T_cam_imu).

Checked against: ethz-asl/kalibr aslam_offline_calibration/kalibr/python/kalibr_common/
ConfigReader.py @0b8b9e8 (reader, writer, type checks: focal lengths and principal point are
floats, resolution ints, distortion counts radtan 4 / equidistant 4 / none 0) and
kalibr_camera_calibration/CameraCalibrator.py @7acedda (saveChainParametersYaml: intrinsics
order per model, the model / distortion pairs it writes); projections OmniProjection.hpp
@32f7ddb, DoubleSphereProjection.hpp @08615f8, RadialTangentialDistortion.hpp and
EquidistantDistortion.hpp @ea2791f (notes: /tmp/research/issue10.md section 3).

Mapping (Kalibr -> omnisynth registry):

==================  ==============================  ===========================================
camera_model        intrinsics, distortion_coeffs   model
==================  ==============================  ===========================================
omni + radtan/none  [xi, fu, fv, pu, pv], [k1, k2,   omnidir: xi, fu, fv, u0 = pu, v0 = pv,
                    r1, r2] / []                     k1, k2, p1 = r1, p2 = r2 (s = 0)
pinhole + radtan    [fu, fv, pu, pv], [k1 k2 r1 r2]  omnidir with xi = 0
pinhole +           [fu, fv, pu, pv], [k1 k2 k3 k4]  kb4: fx = fu, fy = fv, cx = pu, cy = pv,
equidistant                                          k1..k4
ds + none           [xi, alpha, fu, fv, pu, pv]      ds: fx = fu, ..., xi, alpha
eucm + none         [alpha, beta, fu, fv, pu, pv]    eucm: fx = fu, ..., alpha, beta
==================  ==============================  ===========================================

Poses: T_cam_imu (IMU -> camera) of every camera gives them in the IMU frame; otherwise the
chain T_cn_cnm1 (camera n-1 -> camera n) gives them in cam0's frame.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.geometry import invert
from omnisynth.render.cameras import (
    CameraModelBase,
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    UnifiedCamera,
)
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import (
    NamedCamera,
    Parsed,
    ParsedCamera,
    camera_name,
    dump_yaml,
    floats,
    load_yaml,
    number,
    numbers,
    shown,
    size,
    transform,
)

NAME = "kalibr"
DESCRIPTION = "Kalibr camchain YAML"
SEVERAL = True
TARGETS = (("omnidir", {"s": 0.0}), ("ds", {}), ("eucm", {}), ("kb4", {}))
"""What a camchain holds: (registry model, parameters it fixes)."""

INTRINSICS = {"omni": ("xi", "fu", "fv", "pu", "pv"), "pinhole": ("fu", "fv", "pu", "pv"),
              "ds": ("xi", "alpha", "fu", "fv", "pu", "pv"),
              "eucm": ("alpha", "beta", "fu", "fv", "pu", "pv")}
COEFFS = {"radtan": ("k1", "k2", "r1", "r2"), "equidistant": ("k1", "k2", "k3", "k4"),
          "none": ()}
PAIRS = {("omni", "radtan"), ("omni", "none"), ("pinhole", "radtan"),
         ("pinhole", "equidistant"), ("ds", "none"), ("eucm", "none")}


def detect(text: str, path: Path) -> bool:
    """A YAML mapping with a ``camera_model`` (the caller has parsed it)."""
    return "camera_model" in text


def _factory(model: str, distortion: str, v: list[float], k: list[float]):
    if model == "omni":
        xi, fu, fv, pu, pv = v
        k = k or [0.0, 0.0, 0.0, 0.0]
        return lambda w, h: UnifiedCamera(width=w, height=h, fu=fu, fv=fv, u0=pu, v0=pv, xi=xi,
                                          k1=k[0], k2=k[1], p1=k[2], p2=k[3])
    if model == "pinhole" and distortion == "radtan":
        fu, fv, pu, pv = v
        return lambda w, h: UnifiedCamera(width=w, height=h, fu=fu, fv=fv, u0=pu, v0=pv, xi=0.0,
                                          k1=k[0], k2=k[1], p1=k[2], p2=k[3])
    if model == "pinhole":
        return lambda w, h: KannalaBrandtCamera(w, h, *v, *k)
    if model == "ds":
        xi, alpha, fu, fv, pu, pv = v
        return lambda w, h: DoubleSphereCamera(w, h, fu, fv, pu, pv, xi, alpha)
    alpha, beta, fu, fv, pu, pv = v
    return lambda w, h: EucmCamera(w, h, fu, fv, pu, pv, alpha, beta)


def _camera(name: str, cam: dict) -> tuple[ParsedCamera, dict[str, np.ndarray]]:
    model = cam["camera_model"]
    if model not in INTRINSICS:
        raise ValidationError(f"{name}.camera_model: expected one of "
                              f"{', '.join(map(repr, INTRINSICS))}, got {shown(model)}")
    if "distortion_model" not in cam and model != "omni":
        raise ValidationError(
            f"{name}.distortion_model: missing (camera_model: expected 'omni' when it is left "
            f"out, which then means radtan; {model!r} needs one of "
            f"{', '.join(sorted(d for m, d in PAIRS if m == model))})")
    distortion = cam.get("distortion_model", "radtan")
    if (model, distortion) not in PAIRS:
        choices = ", ".join(sorted(d for m, d in PAIRS if m == model))
        raise ValidationError(f"{name}.distortion_model: camera_model {model!r} takes "
                              f"{choices}, got {shown(distortion)}")
    if "intrinsics" not in cam:
        raise ValidationError(f"{name}.intrinsics: missing ([{', '.join(INTRINSICS[model])}])")
    labels = f" [{', '.join(INTRINSICS[model])}]" + ("" if model == "omni" else
                                                        f" (camera_model {model!r})")
    values = numbers(cam["intrinsics"], f"{name}.intrinsics", len(INTRINSICS[model]), labels)
    names = COEFFS[distortion]
    default = [0.0] * len(names) if model == "omni" else None
    coeffs = cam.get("distortion_coeffs", default)
    if coeffs is None:
        raise ValidationError(f"{name}.distortion_coeffs: missing ([{', '.join(names)}])")
    coeffs = numbers(coeffs, f"{name}.distortion_coeffs", len(names),
                     f" [{', '.join(names)}]" if names else " ([] for none)")
    resolution = cam.get("resolution")
    stated = None
    if resolution is not None:
        if not isinstance(resolution, list) or len(resolution) != 2:
            raise ValidationError(f"{name}.resolution: expected [width, height], got "
                                  f"{shown(resolution)}")
        stated = size(*resolution, (f"{name}.resolution[0]", f"{name}.resolution[1]"))
    poses = {key: transform(cam[key], f"{name}.{key}") for key in ("T_cam_imu", "T_cn_cnm1")
             if key in cam}
    held = (f"camera_model {model}, distortion_model {distortion}: intrinsics "
            f"[{', '.join(INTRINSICS[model])}], distortion_coeffs [{', '.join(names)}]")
    return ParsedCamera(str(name), _factory(model, distortion, values, coeffs), stated,
                        held=held), poses


def read(text: str, path: Path) -> Parsed:
    data = load_yaml(text)
    if not isinstance(data, dict):
        raise ValidationError(f"not a calibration (expected a mapping, got "
                              f"{type(data).__name__})")
    cams = {k: v for k, v in data.items() if isinstance(v, dict) and "camera_model" in v}
    if not cams:
        if "camera_model" not in data:
            raise ValidationError("no camera with a camera_model (Kalibr camchain)")
        cams = {"cam": data}
    parsed, poses = [], []
    for name, cam in cams.items():
        camera, pose = _camera(camera_name(name, "a camera's key"), cam)
        parsed.append(camera)
        poses.append(pose)
    reference, chain = None, None
    if all("T_cam_imu" in p for p in poses):
        reference, chain = "imu", [invert(p["T_cam_imu"]) for p in poses]
    elif len(poses) > 0 and all("T_cn_cnm1" in p for p in poses[1:]):
        reference, chain = "cam0", [np.eye(4)]
        for p in poses[1:]:
            chain.append(chain[-1] @ invert(p["T_cn_cnm1"]))
    if chain is not None:
        parsed = [ParsedCamera(c.name, c.factory, c.stated_size, pose, c.held)
                  for c, pose in zip(parsed, chain, strict=True)]
    shifts = {}  # camchain-imucam.yaml: t_imu = t_cam + timeshift_cam_imu (seconds)
    for name, cam in cams.items():
        if "timeshift_cam_imu" in cam:
            shifts[str(name)] = number(cam["timeshift_cam_imu"], f"{name}.timeshift_cam_imu")
    return Parsed(parsed, reference, {"timeshift_cam_imu": shifts} if shifts else {})


def holds(camera: CameraModelBase) -> str | None:
    """Why a camchain cannot hold ``camera`` (None: it can)."""
    if camera.MODEL not in {m for m, _ in TARGETS}:
        return f"Kalibr has no {camera.MODEL} model"
    if isinstance(camera, UnifiedCamera) and camera.s != 0.0:
        return f"Kalibr's omni and pinhole models have no skew (s = {camera.s})"
    return None


def camera_entry(camera: CameraModelBase) -> dict[str, Any]:
    """One camera's camchain entry (the model's parameters; floats as floats)."""
    reason = holds(camera)
    if reason is not None:
        raise ValidationError(reason)
    if isinstance(camera, UnifiedCamera):
        c = camera
        entry = ({"camera_model": "pinhole", "intrinsics": floats([c.fu, c.fv, c.u0, c.v0])}
                 if c.xi == 0.0 else
                 {"camera_model": "omni", "intrinsics": floats([c.xi, c.fu, c.fv, c.u0, c.v0])})
        entry |= {"distortion_model": "radtan", "distortion_coeffs": floats(c.D)}
    elif isinstance(camera, KannalaBrandtCamera):
        entry = {"camera_model": "pinhole", "intrinsics": floats(camera.params()[:4]),
                 "distortion_model": "equidistant", "distortion_coeffs": floats(
                     camera.params()[4:])}
    elif isinstance(camera, DoubleSphereCamera):
        c = camera
        entry = {"camera_model": "ds", "intrinsics": floats([c.xi, c.alpha, c.fx, c.fy, c.cx,
                                                               c.cy]),
                 "distortion_model": "none", "distortion_coeffs": []}
    else:
        c = camera
        entry = {"camera_model": "eucm", "intrinsics": floats([c.alpha, c.beta, c.fx, c.fy,
                                                                 c.cx, c.cy]),
                 "distortion_model": "none", "distortion_coeffs": []}
    return entry | {"resolution": [int(camera.width), int(camera.height)]}


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    out: dict[str, Any] = {}
    poses = [c.pose for c in cameras]
    known = all(p is not None for p in poses)
    if len(cameras) > 1 and not known:
        raise ValidationError("a Kalibr camchain of several cameras needs their relative poses "
                              "(T_cn_cnm1), which the source does not give")
    for i, named in enumerate(cameras):
        try:
            entry = camera_entry(named.camera)
        except ValidationError as err:
            raise ValidationError(f"{named.name}: {err}") from None
        if known and i > 0:
            entry["T_cn_cnm1"] = (invert(poses[i]) @ poses[i - 1]).tolist()
        if known and reference == "imu":
            entry["T_cam_imu"] = invert(poses[i]).tolist()
        out[f"cam{i}"] = entry
    return dump_yaml(out)
