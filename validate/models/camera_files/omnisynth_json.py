"""omnisynth JSON: a dataset's ``camera`` record (``{"camera": {"model": "omnidir", "width",
"height", "K", "D", "xi", "parameters", ...}}``, dataset.json or validate's
calibration_<name>.json), or a record of the registry's parameters by name,
``{"model": NAME, "width": W, "height": H, PARAMETER: value, ...}`` (``model`` defaults to
omnidir), or an mrcal lens model's ``{"model": "mrcal", "width", "height", "lensmodel":
"LENSMODEL_SPLINED_STEREOGRAPHIC_...", "intrinsics": [fx, fy, cx, cy, ...]}`` (read back as
:class:`~omnisynth.validate.models.camera_files.mrcal.MrcalFileCamera`, projected by mrcal),
alone, under ``"camera"``, or several under ``"cameras": {NAME: record}``.

Checked against: this repository's render/dataset_format.py (camera_record) and
render/cameras/__init__.py (the model names and parameter names).

Mapping: the registry's own names (render/cameras/__init__.py: MODELS, PARAMETER_NAMES); K, D,
xi are cv2.omnidir's (K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]], D = [k1, k2, p1, p2]).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.render.cameras import MODELS, CameraModelBase, UnifiedCamera
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import mrcal
from omnisynth.validate.models.camera_files.common import (
    NamedCamera,
    Parsed,
    ParsedCamera,
    camera_name,
    load_json,
    number,
    numbers,
    shown,
    size,
)
from omnisynth.validate.models.mrcal_bridge import MrcalCamera

NAME = "json"
DESCRIPTION = "omnisynth JSON"
SEVERAL = True
TARGETS = tuple((name, {}) for name in MODELS)
MRCAL_KEYS = ("lensmodel", "intrinsics")
"""An mrcal record's keys beside model, width and height."""


def detect(text: str, path: Path) -> bool:
    return path.suffix.lower() == ".json"


def _mrcal_record(record: dict, where: str) -> tuple[Any, str]:
    """(factory, what it holds) of an mrcal record: a splined lensmodel and its intrinsics."""
    unknown = sorted(str(k) for k in record if k not in ("model", "width", "height",
                                                           *MRCAL_KEYS))
    if unknown:
        raise ValidationError(f"{where}{unknown[0]}: unknown key (an mrcal record has model, "
                              f"width, height, {', '.join(MRCAL_KEYS)})")
    for key in MRCAL_KEYS:
        if key not in record:
            raise ValidationError(f"{where}{key}: missing (an mrcal record has "
                                  f"{', '.join(MRCAL_KEYS)})")
    lens = record["lensmodel"]
    if not isinstance(lens, str):
        raise ValidationError(f"{where}lensmodel: expected a string "
                              "(LENSMODEL_SPLINED_STEREOGRAPHIC_...), got " + shown(lens))
    try:
        n = mrcal.splined_values(lens)
    except ValidationError as err:
        raise ValidationError(f"{where}{err}") from None
    values = numbers(record["intrinsics"], f"{where}intrinsics", n,
                     f" (fx, fy, cx, cy and {n - 4} spline values for {lens})")
    return ((lambda w, h: mrcal.mrcal_camera(lens, values, w, h)),
            f"model mrcal, lensmodel {lens}: intrinsics fx, fy, cx, cy and {n - 4} spline "
            "values")


def _record(record: Any, where: str) -> tuple[Any, tuple[int, int] | None, str | None]:
    """(factory, stated size, what it holds where more than the model's parameter names) of
    one camera record; ``where`` prefixes field names."""
    if not isinstance(record, dict):
        raise ValidationError(f"{where[:-1] or 'camera'}: expected an object, got "
                              f"{shown(record)}")
    stated = size(record.get("width"), record.get("height"), (f"{where}width", f"{where}height"))
    name = record.get("model", UnifiedCamera.MODEL)
    if name == MrcalCamera.MODEL:
        factory, held = _mrcal_record(record, where)
        return factory, stated, held
    if name not in MODELS:
        raise ValidationError(f"{where}model: expected one of {', '.join(MODELS)} or "
                              f"{MrcalCamera.MODEL}, got {shown(name)}")
    cls = MODELS[name]
    if "K" in record:
        if cls is not UnifiedCamera:
            raise ValidationError(f"{where}K: K, D and xi are the omnidir model's, not {name}'s")
        for key in ("D", "xi"):
            if key not in record:
                raise ValidationError(f"{where}{key}: missing (K is given: K, D and xi)")
        rows = record["K"]
        if not isinstance(rows, list) or len(rows) != 3:
            raise ValidationError(f"{where}K: expected 3 rows of 3 numbers, got {shown(rows)}")
        K = np.array([numbers(row, f"{where}K[{i}]", 3) for i, row in enumerate(rows)])
        d = record["D"]
        d = d[0] if isinstance(d, list) and len(d) == 1 else d  # 1x4, as OpenCV keeps it
        D = np.array(numbers(d, f"{where}D", 4, " [k1, k2, p1, p2]"))
        xi = number(record["xi"], f"{where}xi")
        return ((lambda w, h: UnifiedCamera.from_opencv(K, D, xi, w, h)), stated,
                "K, D (k1, k2, p1, p2), xi: the omnidir model's OpenCV form")
    if "parameters" in record:
        where, record = f"{where}parameters.", record["parameters"]
        if not isinstance(record, dict):
            raise ValidationError(f"{where[:-1]}: expected an object, got {shown(record)}")
        stated = size(record.get("width"), record.get("height"),
                      (f"{where}width", f"{where}height")) or stated
        if record.get("model", name) != name:
            raise ValidationError(f"{where}model: {shown(record['model'])}, but the record's "
                                  f"model is {name!r}")
    values = {k: (number(v, f"{where}{k}") if k in cls.PARAMETER_NAMES else v)
              for k, v in record.items() if k not in ("width", "height", "model")}
    return (lambda w, h: cls.from_dict({"width": w, "height": h, **values}, where="camera")
            ), stated, None


def read(text: str, path: Path) -> Parsed:
    data = load_json(text)
    if not isinstance(data, dict):
        raise ValidationError(f"not a calibration (expected a JSON object, got "
                              f"{type(data).__name__})")
    if "cameras" in data and "camera" not in data:
        cams = data["cameras"]
        if not isinstance(cams, dict) or not cams:
            raise ValidationError(f"cameras: expected an object of named cameras, got "
                                  f"{shown(cams)}")
        parsed = []
        for key, record in cams.items():
            name = camera_name(key, "cameras")
            factory, stated, held = _record(record, f"cameras.{name}.")
            parsed.append(ParsedCamera(name, factory, stated, held=held))
        return Parsed(parsed)
    where = "camera." if "camera" in data else ""
    factory, stated, held = _record(data.get("camera", data), where)
    return Parsed([ParsedCamera("camera", factory, stated, held=held)])


def holds(camera: CameraModelBase | MrcalCamera) -> str | None:
    return None


def _entry(camera: CameraModelBase | MrcalCamera) -> dict[str, Any]:
    """One camera's record: the registry's parameters by name, or an mrcal model's lensmodel
    and intrinsics (floats with all their digits)."""
    if isinstance(camera, MrcalCamera):
        return {"model": camera.MODEL, "width": int(camera.width),
                "height": int(camera.height), "lensmodel": camera.lensmodel,
                "intrinsics": [float(v) for v in camera.intrinsics]}
    return {"model": camera.MODEL, "width": int(camera.width), "height": int(camera.height),
            **{k: float(v) for k, v in zip(camera.PARAMETER_NAMES, camera.params(),
                                            strict=True)}}


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    if len(cameras) == 1:
        data: dict[str, Any] = _entry(cameras[0].camera)
    else:
        data = {"cameras": {c.name: _entry(c.camera) for c in cameras}}
    return json.dumps(data, indent=2) + "\n"
