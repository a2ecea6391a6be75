"""OpenCV FileStorage, YAML or XML: cv2.omnidir's K, D, xi (or the omnidir sample's
camera_matrix, distortion_coefficients, xi), cv2.fisheye's K, D (4 coefficients, no xi) and
cv2.calibrateCamera's camera_matrix / K with 5 or 8 coefficients; the layout is decided by the
keys present, the image size by image_width / image_height.

Checked against: opencv/opencv_contrib modules/ccalib/samples/omni_calibration.cpp @0184e33
(saveCameraParams: camera_matrix, distortion_coefficients, xi as a scalar, no image size),
OpenCV's calibration sample (camera_matrix, distortion_coefficients, fisheye_model, image
size), and OpenCV 5.1's reader itself (the notes: /tmp/research/issue10.md section 5 on
``%YAML:1.0``).

Mapping (OpenCV -> omnisynth registry):

* K, D (4), xi: omnidir, K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]], D = [k1, k2, p1, p2];
* K, D (4), no xi: kb4 (cv2.fisheye), fx = K[0,0], fy = K[1,1], cx = K[0,2], cy = K[1,2],
  D = [k1, k2, k3, k4] (no skew);
* K, D (5 or 8), no xi: pinhole_radtan8, D = [k1, k2, p1, p2, k3(, k4, k5, k6)] (no skew).

Every matrix is checked before OpenCV reads it (:func:`check_matrices`): OpenCV 5.1's reader
corrupts its heap on a matrix whose data does not fill rows x cols.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from omnisynth.render.cameras import (
    CameraModelBase,
    KannalaBrandtCamera,
    PinholeRadtan8Camera,
    UnifiedCamera,
)
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import (
    MAX_IMAGE_SIZE,
    NamedCamera,
    Parsed,
    ParsedCamera,
    YamlLoader,
    last_line,
    number,
    size,
    without_yaml_directive,
)

NAME = "opencv"
XML_NAME = "opencv-xml"
DESCRIPTION = "OpenCV FileStorage YAML (K, D, xi)"
XML_DESCRIPTION = "OpenCV FileStorage XML (K, D, xi)"
SEVERAL = False
TARGETS = (("omnidir", {}), ("kb4", {}), ("pinhole_radtan8", {}))


def detect(text: str, path: Path) -> bool:
    return text.lstrip().startswith("%YAML") or "opencv-matrix" in text


def detect_xml(text: str, path: Path) -> bool:
    return text.lstrip().startswith("<")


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

    class MatrixLoader(YamlLoader):  # the readers' loader, recording every matrix it builds
        pass

    def matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
        m = loader.construct_mapping(node, deep=True) if isinstance(node, yaml.MappingNode) \
            else {}
        matrices.append(m)
        return m

    MatrixLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", matrix)
    try:
        doc = yaml.load(without_yaml_directive(text), Loader=MatrixLoader)  # a SafeLoader
    except yaml.YAMLError as err:
        raise ValidationError(f"not valid OpenCV FileStorage YAML "
                              f"({str(err).strip().splitlines()[0]})") from None
    names = {id(v): str(k) for k, v in doc.items()} if isinstance(doc, dict) else {}
    return [(names.get(id(m), "an opencv-matrix"), m.get("rows"), m.get("cols"), m.get("dt"),
             len(m["data"]) if isinstance(m.get("data"), list) else None) for m in matrices]


def check_matrices(text: str) -> None:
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


def _node_matrix(node: cv2.FileNode, name: str, counts: tuple[int, ...]) -> np.ndarray:
    if not node.isMap():
        raise ValidationError(f"{name}: must be an !!opencv-matrix")
    m = node.mat()
    if m is None or m.size not in counts:
        wanted = " or ".join(map(str, counts))
        raise ValidationError(f"{name}: expected {wanted} values, got "
                              f"{0 if m is None else m.size}")
    if not np.isfinite(m).all():
        raise ValidationError(f"{name}: must be finite numbers, got {m.ravel().tolist()}")
    return np.asarray(m, dtype=float)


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
    return size(*values, ("image_width", "image_height"))


def _first(fs: cv2.FileStorage, *names: str) -> tuple[str, cv2.FileNode] | None:
    for name in names:
        node = fs.getNode(name)
        if not node.empty():
            return name, node
    return None


def _no_skew(K: np.ndarray, k_name: str, what: str) -> None:
    if K[0, 1] != 0.0:
        raise ValidationError(f"{k_name}[0][1]: {what} has no skew; must be 0, got {K[0, 1]}")


def read(text: str, path: Path) -> Parsed:
    check_matrices(text)
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as err:  # OpenCV's parser fails on the constructor
        cause = err.__cause__ or err
        raise ValidationError(f"not valid OpenCV FileStorage ({last_line(cause)})") from None
    try:
        if not fs.isOpened():
            raise ValidationError("OpenCV cannot open it as FileStorage")
        k = _first(fs, "K", "camera_matrix")
        d = _first(fs, "D", "distortion_coefficients")
        xi = _first(fs, "xi")
        if k is None or d is None:
            missing = [n for n, v in (("K", k), ("D", d), ("xi", xi)) if v is None]
            raise ValidationError(f"missing {', '.join(missing)} (omnidir FileStorage needs K, "
                                  "D and xi; cv2.fisheye K and D; the samples' camera_matrix "
                                  "and distortion_coefficients)")
        (k_name, k_node), (d_name, d_node) = k, d
        K = _node_matrix(k_node, k_name, (9,)).reshape(3, 3)
        stated = _node_size(fs)
        if xi is not None:
            D = _node_matrix(d_node, d_name, (4,)).ravel()
            node = xi[1]
            if node.isReal() or node.isInt():
                value = node.real()
            elif node.isMap():
                value = float(_node_matrix(node, "xi", (1,)).ravel()[0])
            else:
                raise ValidationError("xi: must be a number")
            value = number(value, "xi")

            def factory(w: int, h: int) -> CameraModelBase:
                return UnifiedCamera.from_opencv(K, D, value, w, h)
        else:
            D = _node_matrix(d_node, d_name, (4, 5, 8)).ravel()
            if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1.0:
                raise ValidationError(f"{k_name}: must be upper triangular with K[2,2] = 1")
            core = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
            # cv2.fisheye: k1..k4 and no xi (kb4); else cv2.calibrateCamera's 5 or 8
            cls = KannalaBrandtCamera if D.size == 4 else PinholeRadtan8Camera
            _no_skew(K, k_name, "cv2.fisheye's model (kb4)" if D.size == 4
                     else "the pinhole model with OpenCV's distortion")

            def factory(w: int, h: int) -> CameraModelBase:
                return cls(w, h, *core, *D)
    finally:
        fs.release()
    return Parsed([ParsedCamera("camera", factory, stated)])


def holds(camera: CameraModelBase) -> str | None:
    if camera.MODEL not in {m for m, _ in TARGETS}:
        return f"OpenCV FileStorage holds omnidir (K, D, xi), kb4 (cv2.fisheye) and " \
               f"pinhole_radtan8 (K, D), not {camera.MODEL}"
    return None


def _text(camera: CameraModelBase, xml: bool) -> str:
    reason = holds(camera)
    if reason is not None:
        raise ValidationError(reason)
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
    flags |= cv2.FILE_STORAGE_FORMAT_XML if xml else cv2.FILE_STORAGE_FORMAT_YAML
    fs = cv2.FileStorage("", flags)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    if isinstance(camera, UnifiedCamera):
        fs.write("K", camera.K)
        fs.write("D", camera.D.reshape(1, 4))
        fs.write("xi", camera.xi)
    else:
        p = camera.params()
        fs.write("K", np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]]))
        d = p[4:]
        if isinstance(camera, PinholeRadtan8Camera) and not d[5:].any():
            d = d[:5]  # OpenCV's 5-coefficient model (no xi, 5 values: read back as radtan8)
        fs.write("D", d.reshape(1, -1))
    return fs.releaseAndGetString()


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    return _text(cameras[0].camera, xml=False)


def write_xml(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    return _text(cameras[0].camera, xml=True)
