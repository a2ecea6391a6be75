"""Read a calibration made elsewhere: OpenCV FileStorage (omnidir K, D, xi), a Kalibr camchain
(``camera_model: omni``), or omnisynth JSON (a dataset's ``camera`` record or its fields)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import yaml

from omnisynth.render.cameras import CameraParameterError, UnifiedCamera
from omnisynth.validate.errors import ValidationError


def _opencv_yaml(path: Path, width: int, height: int) -> UnifiedCamera:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise ValidationError(f"{path}: OpenCV cannot open it as FileStorage")
        nodes = {name: fs.getNode(name) for name in ("K", "D", "xi")}
        missing = [n for n, node in nodes.items() if node.empty()]
        if missing:
            raise ValidationError(f"{path}: missing {', '.join(missing)} (omnidir FileStorage "
                                  "needs K, D and xi)")
        for name in ("K", "D"):
            if not nodes[name].isMap():
                raise ValidationError(f"{path}: {name} must be an !!opencv-matrix")
        xi = nodes["xi"]
        xi_value = xi.real() if xi.isReal() else float(np.ravel(xi.mat())[0]) if xi.isMap() \
            else None
        if xi_value is None:
            raise ValidationError(f"{path}: xi must be a number")
        w = int(fs.getNode("image_width").real() or width)
        h = int(fs.getNode("image_height").real() or height)
        return UnifiedCamera.from_opencv(nodes["K"].mat(), nodes["D"].mat(), xi_value, w, h)
    finally:
        fs.release()


def _kalibr(path: Path, data: dict) -> UnifiedCamera:
    cams = {k: v for k, v in data.items() if isinstance(v, dict) and "camera_model" in v}
    if not cams:
        if "camera_model" in data:
            cams = {"cam": data}
        else:
            raise ValidationError(f"{path}: no camera with a camera_model (Kalibr camchain)")
    name, cam = sorted(cams.items())[0]
    try:
        return UnifiedCamera.from_kalibr(cam)
    except KeyError as err:
        raise ValidationError(f"{path}: {name} lacks {err.args[0]}") from None


def _json(path: Path, data: dict, width: int, height: int) -> UnifiedCamera:
    record = data.get("camera", data)
    if "K" in record:
        return UnifiedCamera.from_opencv(record["K"], record["D"], record["xi"],
                                         record.get("width", width), record.get("height", height))
    params = record.get("parameters", record)
    return UnifiedCamera.from_dict({"width": width, "height": height, **params}, where=str(path))


def read_result(path: str | Path, width: int, height: int, flag: str = "--result"
                ) -> UnifiedCamera:
    """Read a calibration file; the image size defaults to the dataset's. Errors name
    ``flag``, the option the user gave the file with."""
    path = Path(path)
    if not path.is_file():
        raise ValidationError(f"{flag} {path}: no such file")
    text = path.read_text(errors="replace")
    try:
        if path.suffix == ".json":
            return _json(path, json.loads(text), width, height)
        if text.lstrip().startswith("%YAML") or "opencv-matrix" in text:
            return _opencv_yaml(path, width, height)
        data = yaml.safe_load(text)
        if not isinstance(data, dict):
            raise ValidationError(f"{path}: not a calibration (expected a mapping)")
        return _kalibr(path, data)
    except ValidationError:
        raise
    except (ValueError, KeyError, TypeError, yaml.YAMLError, cv2.error,
            CameraParameterError) as err:
        raise ValidationError(f"{flag} {path}: malformed ({type(err).__name__}: "
                              f"{str(err).strip().splitlines()[-1] if str(err) else err})"
                              ) from None


def write_opencv_yaml(path: str | Path, camera: UnifiedCamera) -> None:
    """Write K, D, xi (and the image size) as OpenCV FileStorage, as omnidir users keep them."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("K", camera.K)
    fs.write("D", camera.D.reshape(1, 4))
    fs.write("xi", camera.xi)
    fs.release()
