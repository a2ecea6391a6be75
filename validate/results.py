"""Read a calibration made elsewhere: OpenCV FileStorage (omnidir K, D, xi), a Kalibr camchain
(``camera_model: omni``), or omnisynth JSON (a dataset's ``camera`` record or its fields).

A calibration holds for one image size: the file's own (``image_width`` / ``image_height``,
``resolution``, ``width`` / ``height``) is compared with the dataset's (:func:`read_result`),
and every file omnisynth writes with a camera states it."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from omnisynth.render.cameras import INTRINSIC_NAMES, CameraParameterError, UnifiedCamera
from omnisynth.validate.errors import ValidationError

_FORMATS = "OpenCV FileStorage YAML, a Kalibr camchain or omnisynth JSON"


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading ``1e-05`` (no dot) as a number, as YAML 1.2 and the
    C++ writers do (YAML 1.1, PyYAML's default, reads it as a string)."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))

Factory = Callable[[int, int], UnifiedCamera]
"""Builds the file's camera at an image size (the file's own, or the dataset's if it has none)."""


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _last_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    line = lines[-1] if lines else type(err).__name__
    return re.sub(r"^OpenCV\([^)]*\) \S+: error: ", "", line)  # drop OpenCV's source line


def _number(value: Any, name: str) -> float:
    """A finite number; a string or a bool is refused (a number must be written as one)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValidationError(f"{name}: expected a number, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond float's range
        number = math.inf
    if not math.isfinite(number):
        raise ValidationError(f"{name}: must be a finite number, got {_shown(value)}")
    return number


def _numbers(value: Any, name: str, n: int, labels: str = "") -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise ValidationError(f"{name}: expected a list of {n} numbers{labels}, got "
                              f"{_shown(value)}")
    return [_number(v, f"{name}[{i}]") for i, v in enumerate(value)]


MAX_IMAGE_SIZE = 65536
"""Largest image width or height a calibration file may state (pixels)."""


def _pixels(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_IMAGE_SIZE:
        raise ValidationError(f"{name}: expected an integer in [1, {MAX_IMAGE_SIZE}] (pixels), "
                              f"got {_shown(value)}")
    return value


def _size(width: Any, height: Any, names: tuple[str, str]) -> tuple[int, int] | None:
    """(width, height), or None when the file states neither."""
    if width is None and height is None:
        return None
    for value, name, other in ((width, names[0], names[1]), (height, names[1], names[0])):
        if value is None:
            raise ValidationError(f"{name}: missing ({other} is given)")
    return _pixels(width, names[0]), _pixels(height, names[1])


def _node_matrix(node: cv2.FileNode, name: str, n: int) -> np.ndarray:
    if not node.isMap():
        raise ValidationError(f"{name}: must be an !!opencv-matrix")
    m = node.mat()
    if m is None or m.size != n:
        raise ValidationError(f"{name}: expected {n} values, got "
                              f"{0 if m is None else m.size}")
    if not np.isfinite(m).all():
        raise ValidationError(f"{name}: must be finite numbers, got {m.ravel().tolist()}")
    return m


def _node_size(fs: cv2.FileStorage) -> tuple[int, int] | None:
    values = []
    for name in ("image_width", "image_height"):
        node = fs.getNode(name)
        if node.empty():
            values.append(None)
        elif node.isInt():
            values.append(int(node.real()))
        else:
            shown = node.string() if node.isString() else node.real() if node.isReal() else "?"
            raise ValidationError(f"{name}: expected an integer in [1, {MAX_IMAGE_SIZE}] "
                                  f"(pixels), got {shown!r}")
    return _size(*values, ("image_width", "image_height"))


_DEPTH = re.compile(r"^(\d*)[ucswfdhr]$")


def _matrix_shapes(text: str) -> list[tuple[str, Any, Any, Any, Any]]:
    """(name, rows, cols, dt, number of data values) of every opencv-matrix in a FileStorage
    text, read without OpenCV (YAML through PyYAML, XML through ElementTree)."""
    if text.lstrip().startswith("<"):
        import xml.etree.ElementTree as ElementTree

        try:
            root = ElementTree.fromstring(text.encode())
        except ElementTree.ParseError as err:
            raise ValidationError(f"not valid OpenCV FileStorage XML ({err})") from None
        return [(node.tag, *(node.findtext(k) for k in ("rows", "cols", "dt")),
                 len((node.findtext("data") or "").split()))
                for node in root.iter() if node.get("type_id") == "opencv-matrix"]
    matrices: list[dict] = []

    class MatrixLoader(yaml.SafeLoader):
        pass

    def matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
        m = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) \
            else {}
        matrices.append(m)
        return m

    MatrixLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", matrix)
    body = "\n".join(line for line in text.splitlines() if not line.startswith("%YAML"))
    try:
        doc = yaml.load(body, Loader=MatrixLoader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        raise ValidationError(f"not valid OpenCV FileStorage YAML "
                              f"({str(err).strip().splitlines()[0]})") from None
    names = {id(v): str(k) for k, v in doc.items()} if isinstance(doc, dict) else {}
    return [(names.get(id(m), "an opencv-matrix"), m.get("rows"), m.get("cols"), m.get("dt"),
             len(m["data"]) if isinstance(m.get("data"), list) else None) for m in matrices]


def _check_matrices(text: str) -> None:
    """Refuse a FileStorage whose matrices do not hold rows x cols x channels values, before
    OpenCV reads them: OpenCV 5.1's reader corrupts its heap on such a matrix (a matrix without
    ``cols`` read a few times aborts the process with "double free or corruption")."""
    for name, rows, cols, dt, count in _matrix_shapes(text):
        try:
            r, c = int(rows), int(cols)
        except (TypeError, ValueError):
            raise ValidationError(f"{name}: an opencv-matrix needs integer rows and cols, got "
                                  f"rows={rows!r}, cols={cols!r}") from None
        depth = _DEPTH.match(str(dt or ""))
        if depth is None:
            raise ValidationError(f"{name}: an opencv-matrix needs dt (such as d), got {dt!r}")
        channels = int(depth.group(1) or 1)
        if r < 0 or c < 0 or count != r * c * channels:
            raise ValidationError(f"{name}: an opencv-matrix of {r}x{c}x{channels} needs "
                                  f"{r * c * channels} data values, got {count}")


def _opencv_yaml(path: Path) -> tuple[Factory, tuple[int, int] | None]:
    _check_matrices(path.read_text(encoding="utf-8", errors="replace"))
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:  # OpenCV's parser fails on the constructor
        cause = err.__cause__ or err
        raise ValidationError(f"not valid OpenCV FileStorage ({_last_line(cause)})") from None
    try:
        if not fs.isOpened():
            raise ValidationError("OpenCV cannot open it as FileStorage")
        nodes = {name: fs.getNode(name) for name in ("K", "D", "xi")}
        missing = [n for n, node in nodes.items() if node.empty()]
        if missing:
            raise ValidationError(f"missing {', '.join(missing)} (omnidir FileStorage needs K, "
                                  "D and xi)")
        K = _node_matrix(nodes["K"], "K", 9)
        D = _node_matrix(nodes["D"], "D", 4)
        xi = nodes["xi"]
        if xi.isReal() or xi.isInt():
            xi_value = xi.real()
        elif xi.isMap():
            xi_value = float(_node_matrix(xi, "xi", 1).ravel()[0])
        else:
            raise ValidationError("xi: must be a number")
        xi_value = _number(xi_value, "xi")
        size = _node_size(fs)
    finally:
        fs.release()
    return (lambda w, h: UnifiedCamera.from_opencv(K, D, xi_value, w, h)), size


def _kalibr(data: dict) -> tuple[Factory, tuple[int, int] | None]:
    cams = {k: v for k, v in data.items() if isinstance(v, dict) and "camera_model" in v}
    if not cams:
        if "camera_model" not in data:
            raise ValidationError("no camera with a camera_model (Kalibr camchain)")
        cams = {"cam": data}
    name, cam = sorted(cams.items(), key=lambda item: str(item[0]))[0]
    if cam["camera_model"] != "omni":
        raise ValidationError(f"{name}.camera_model: expected 'omni' (the unified model), got "
                              f"{_shown(cam['camera_model'])}")
    model = cam.get("distortion_model", "radtan")
    if model not in ("radtan", "none"):
        raise ValidationError(f"{name}.distortion_model: expected 'radtan' or 'none', got "
                              f"{_shown(model)}")
    if "intrinsics" not in cam:
        raise ValidationError(f"{name}.intrinsics: missing ([xi, fu, fv, pu, pv])")
    intrinsics = _numbers(cam["intrinsics"], f"{name}.intrinsics", 5, " [xi, fu, fv, pu, pv]")
    coeffs = _numbers(cam.get("distortion_coeffs", [0, 0, 0, 0]), f"{name}.distortion_coeffs",
                      4, " [k1, k2, r1, r2]")
    resolution = cam.get("resolution")
    size = None
    if resolution is not None:
        if not isinstance(resolution, list) or len(resolution) != 2:
            raise ValidationError(f"{name}.resolution: expected [width, height], got "
                                  f"{_shown(resolution)}")
        size = _size(*resolution, (f"{name}.resolution[0]", f"{name}.resolution[1]"))
    clean = {"camera_model": "omni", "distortion_model": model, "intrinsics": intrinsics,
             "distortion_coeffs": coeffs}
    return (lambda w, h: UnifiedCamera.from_kalibr({**clean, "resolution": [w, h]})), size


def _json(data: Any) -> tuple[Factory, tuple[int, int] | None]:
    if not isinstance(data, dict):
        raise ValidationError(f"not a calibration (expected a JSON object, got "
                              f"{type(data).__name__})")
    where = "camera." if "camera" in data else ""
    record = data.get("camera", data)
    if not isinstance(record, dict):
        raise ValidationError(f"camera: expected an object, got {_shown(record)}")
    size = _size(record.get("width"), record.get("height"), (f"{where}width", f"{where}height"))
    if "K" in record:
        for key in ("D", "xi"):
            if key not in record:
                raise ValidationError(f"{where}{key}: missing (K is given: K, D and xi)")
        rows = record["K"]
        if not isinstance(rows, list) or len(rows) != 3:
            raise ValidationError(f"{where}K: expected 3 rows of 3 numbers, got {_shown(rows)}")
        K = np.array([_numbers(row, f"{where}K[{i}]", 3) for i, row in enumerate(rows)])
        d = record["D"]
        d = d[0] if isinstance(d, list) and len(d) == 1 else d  # 1x4, as OpenCV keeps it
        D = np.array(_numbers(d, f"{where}D", 4, " [k1, k2, p1, p2]"))
        xi = _number(record["xi"], f"{where}xi")
        return (lambda w, h: UnifiedCamera.from_opencv(K, D, xi, w, h)), size
    if "parameters" in record:
        where, record = f"{where}parameters.", record["parameters"]
        if not isinstance(record, dict):
            raise ValidationError(f"{where[:-1]}: expected an object, got {_shown(record)}")
        size = _size(record.get("width"), record.get("height"),
                     (f"{where}width", f"{where}height")) or size
    values = {k: (_number(v, f"{where}{k}") if k in INTRINSIC_NAMES else v)
              for k, v in record.items() if k not in ("width", "height")}
    return (lambda w, h: UnifiedCamera.from_dict({"width": w, "height": h, **values},
                                                 where="camera")), size


def _parse(path: Path, text: str) -> tuple[Factory, tuple[int, int] | None]:
    if text.lstrip().startswith("%YAML") or "opencv-matrix" in text:
        return _opencv_yaml(path)
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except ValueError as err:
            raise ValidationError(f"not valid JSON ({err})") from None
        return _json(data)
    try:
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        problem = getattr(err, "problem", None) or str(err).strip().splitlines()[0]
        mark = getattr(err, "problem_mark", None)
        raise ValidationError(f"not valid YAML ({problem}"
                              f"{f', line {mark.line + 1}' if mark else ''})") from None
    if not isinstance(data, dict):
        raise ValidationError(f"not a calibration (expected a mapping, got "
                              f"{type(data).__name__}; {_FORMATS})")
    return _kalibr(data)


def read_calibration(path: str | Path, flag: str, size: tuple[int, int]
                     ) -> tuple[UnifiedCamera, tuple[int, int] | None]:
    """The camera of a calibration file and the image size the file states (None when it
    states none: the camera is then built at ``size``). Every problem is a one-line
    ValidationError naming ``flag`` and the file: unreadable, empty, binary or not UTF-8,
    not valid YAML / JSON, a missing key, a string or a bool where a number belongs, NaN or
    infinity, a wrong number of values."""
    path = Path(path)
    where = f"{flag} {path}"
    if not path.is_file():
        what = "a folder, not a calibration file" if path.is_dir() else "no such file"
        raise ValidationError(f"{where}: {what}")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ValidationError(f"{where}: cannot read ({err.strerror})") from None
    if not raw.strip():
        raise ValidationError(f"{where}: empty file (expected {_FORMATS})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or "\0" in text:
        raise ValidationError(f"{where}: not a text file (expected {_FORMATS})")
    try:
        factory, stated = _parse(path, text)
        return factory(*(stated or size)), stated
    except ValidationError as err:
        raise ValidationError(f"{where}: {err}") from None
    except CameraParameterError as err:
        raise ValidationError(f"{where}: malformed ({err})") from None
    except RecursionError:
        raise ValidationError(f"{where}: malformed (nested too deeply)") from None
    except (ValueError, KeyError, TypeError, IndexError, cv2.error) as err:
        raise ValidationError(f"{where}: malformed ({type(err).__name__}: {_last_line(err)})"
                              ) from None


def read_result(path: str | Path, width: int, height: int, flag: str = "--result",
                scale: bool = False, size_of: str = "the dataset's") -> UnifiedCamera:
    """Read a calibration file for images of ``width`` x ``height`` (the dataset's). Errors are
    one-line ValidationErrors naming ``flag``, the option the user gave the file with.

    The file's own image size (OpenCV ``image_width`` / ``image_height``, Kalibr
    ``resolution: [w, h]``, omnisynth JSON ``width`` / ``height``) must be the dataset's:
    another size is refused, or with ``scale`` the camera is scaled to the dataset's
    (:meth:`UnifiedCamera.scaled`, --scale-calibration). A file that states no size is taken
    at the dataset's size.
    """
    camera, stated = read_calibration(path, flag, (width, height))
    if stated is None or stated == (width, height):
        return camera
    if scale:
        return camera.scaled(width, height)
    raise ValidationError(f"{flag} {path}: calibrated for {stated[0]}x{stated[1]} images, "
                          f"{size_of} are {width}x{height} (pass --scale-calibration to scale "
                          "it)")


def write_opencv_yaml(path: str | Path, camera: UnifiedCamera) -> None:
    """Write K, D, xi (and the image size) as OpenCV FileStorage, as omnidir users keep them."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("K", camera.K)
    fs.write("D", camera.D.reshape(1, 4))
    fs.write("xi", camera.xi)
    fs.release()
