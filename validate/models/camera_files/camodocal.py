"""camodocal / VINS-Mono camera YAML (an OpenCV FileStorage map, first line ``%YAML:1.0``):
model_type MEI, KANNALA_BRANDT or PINHOLE, camera_name, image_width, image_height and the
model's parameter maps.

Checked against: hengli/camodocal src/camera_models/CataCamera.cc @2f7ab5a (MEI:
mirror_parameters xi, distortion_parameters k1 k2 p1 p2, projection_parameters gamma1 gamma2
u0 v0; projection u = gamma1 x_d + u0), EquidistantCamera.cc @0b785c9 (readFromYamlFile /
writeToYamlFile: projection_parameters k2 k3 k4 k5 mu mv u0 v0; spaceToPlane:
p_u = r(k2, k3, k4, k5, theta) (cos phi, sin phi), u = mu p_u_x + u0, with
r(theta) = theta + k2 theta^3 + k3 theta^5 + k4 theta^7 + k5 theta^9), PinholeCamera.cc
@2f7ab5a, CameraFactory.cc @a542607 (model_type compared case-insensitively, missing means
MEI; each reader then wants the upper-case name) and HKUST-Aerial-Robotics/VINS-Mono
config/euroc/euroc_config.yaml @02c2609 (``%YAML:1.0``) (notes: /tmp/research/issue10.md
section 5).

Mapping (camodocal -> omnisynth registry):

* MEI: xi -> xi, gamma1 -> fu, gamma2 -> fv, u0 -> u0, v0 -> v0, k1 k2 p1 p2 -> the same
  (omnidir, s = 0): CataCamera's z = Z + xi |P|, radtan, then gamma is cv2.omnidir's focal;
* KANNALA_BRANDT: mu -> fx, mv -> fy, u0 -> cx, v0 -> cy, k2 -> k1, k3 -> k2, k4 -> k3,
  k5 -> k4 (kb4): theta (1 + k1 theta^2 + ..) = theta + k1 theta^3 + .., so camodocal's k2..k5
  are kb4's k1..k4 and its theta = acos(Z / |P|) is kb4's;
* PINHOLE: fx, fy, cx, cy, k1, k2, p1, p2 -> omnidir with xi = 0.
"""

from __future__ import annotations

from pathlib import Path

from omnisynth.render.cameras import CameraModelBase, KannalaBrandtCamera, UnifiedCamera
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import (
    FileStorageYamlLoader,
    NamedCamera,
    Parsed,
    ParsedCamera,
    camera_name,
    fields_of,
    load_yaml,
    shown,
    size,
)

NAME = "camodocal"
DESCRIPTION = "camodocal / VINS camera YAML"
SEVERAL = False
TARGETS = (("omnidir", {"s": 0.0}), ("kb4", {}))

MAPS = {
    "MEI": (("mirror_parameters", ("xi",)), ("distortion_parameters", ("k1", "k2", "p1", "p2")),
            ("projection_parameters", ("gamma1", "gamma2", "u0", "v0"))),
    "KANNALA_BRANDT": (("projection_parameters",
                        ("k2", "k3", "k4", "k5", "mu", "mv", "u0", "v0")),),
    "PINHOLE": (("distortion_parameters", ("k1", "k2", "p1", "p2")),
                ("projection_parameters", ("fx", "fy", "cx", "cy"))),
}


def detect(text: str, path: Path) -> bool:
    return "projection_parameters" in text or "model_type" in text


def read(text: str, path: Path) -> Parsed:
    data = load_yaml(text, FileStorageYamlLoader)  # written and read by cv::FileStorage
    if not isinstance(data, dict):
        raise ValidationError(f"not a calibration (expected a mapping, got "
                              f"{type(data).__name__})")
    kind = data.get("model_type", "MEI")  # CameraFactory: a missing model_type means MEI
    if not isinstance(kind, str) or kind.upper() not in MAPS:
        raise ValidationError(f"model_type: expected one of {', '.join(MAPS)}, got "
                              f"{shown(kind)}")
    kind = kind.upper()
    values: dict[str, float] = {}
    for block, keys in MAPS[kind]:
        values |= dict(zip(keys, fields_of(data.get(block), block, keys), strict=True))
    name = data.get("camera_name", "camera")
    name = camera_name(name, "camera_name") if isinstance(name, str) and name else "camera"
    stated = size(data.get("image_width"), data.get("image_height"),
                  ("image_width", "image_height"))
    v = values

    def factory(w: int, h: int) -> CameraModelBase:
        if kind == "MEI":
            return UnifiedCamera(width=w, height=h, fu=v["gamma1"], fv=v["gamma2"], u0=v["u0"],
                                 v0=v["v0"], xi=v["xi"], k1=v["k1"], k2=v["k2"], p1=v["p1"],
                                 p2=v["p2"])
        if kind == "PINHOLE":
            return UnifiedCamera(width=w, height=h, fu=v["fx"], fv=v["fy"], u0=v["cx"],
                                 v0=v["cy"], xi=0.0, k1=v["k1"], k2=v["k2"], p1=v["p1"],
                                 p2=v["p2"])
        return KannalaBrandtCamera(w, h, v["mu"], v["mv"], v["u0"], v["v0"], v["k2"], v["k3"],
                                   v["k4"], v["k5"])

    held = f"model_type {kind}: " + "; ".join(f"{block} {', '.join(keys)}"
                                             for block, keys in MAPS[kind])
    return Parsed([ParsedCamera(name, factory, stated, held=held)])


def holds(camera: CameraModelBase) -> str | None:
    if isinstance(camera, UnifiedCamera):
        return None if camera.s == 0.0 else \
            f"camodocal's MEI and PINHOLE models have no skew (s = {camera.s})"
    if isinstance(camera, KannalaBrandtCamera):
        return None
    return f"camodocal has no {camera.MODEL} model (MEI, KANNALA_BRANDT, PINHOLE)"


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    named = cameras[0]
    camera = named.camera
    reason = holds(camera)
    if reason is not None:
        raise ValidationError(reason)
    if isinstance(camera, UnifiedCamera):
        c = camera
        if c.xi == 0.0:
            kind, blocks = "PINHOLE", (
                ("distortion_parameters", {"k1": c.k1, "k2": c.k2, "p1": c.p1, "p2": c.p2}),
                ("projection_parameters", {"fx": c.fu, "fy": c.fv, "cx": c.u0, "cy": c.v0}))
        else:
            kind, blocks = "MEI", (
                ("mirror_parameters", {"xi": c.xi}),
                ("distortion_parameters", {"k1": c.k1, "k2": c.k2, "p1": c.p1, "p2": c.p2}),
                ("projection_parameters", {"gamma1": c.fu, "gamma2": c.fv, "u0": c.u0,
                                           "v0": c.v0}))
    else:
        c = camera
        kind, blocks = "KANNALA_BRANDT", (("projection_parameters", {
            "k2": c.k1, "k3": c.k2, "k4": c.k3, "k5": c.k4, "mu": c.fx, "mv": c.fy,
            "u0": c.cx, "v0": c.cy}),)
    name = "".join(ch for ch in named.name if ch.isalnum() or ch in "_-.") or "camera"
    lines = ["%YAML:1.0", "---", f"model_type: {kind}", f"camera_name: {name}",
             f"image_width: {int(camera.width)}", f"image_height: {int(camera.height)}"]
    for block, values in blocks:
        lines.append(f"{block}:")
        lines += [f"   {k}: {float(v)!r}" for k, v in values.items()]
    return "\n".join(lines) + "\n"
