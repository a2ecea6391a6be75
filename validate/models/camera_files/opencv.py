"""OpenCV FileStorage, YAML or XML: one camera (cv2.omnidir's K, D, xi, or the omnidir
sample's camera_matrix, distortion_coefficients, xi; cv2.fisheye's K, D with 4 coefficients
and no xi; cv2.calibrateCamera's camera_matrix / K with 5 or 8 coefficients) or a stereo pair
(``left`` and ``right``, or ``1`` and ``2``: K1, D1, K2, D2 as cv2.stereoCalibrate,
cv2.fisheye.stereoCalibrate and cv2.omnidir.stereoCalibrate name them, with xi1, xi2 for
omnidir, R and T; OpenCV's stereo_calib.cpp sample's M1, D1, M2, D2; the omnidir stereo
sample's camera_matrix_1, distortion_coefficients_1, xi_1, ..., extrinsic_parameters). The
layout is decided by the keys present, each camera's model by its D's length and xi, the image
size by image_width / image_height (one size for both cameras of a pair).

Checked against: opencv/opencv_contrib modules/ccalib/samples/omni_calibration.cpp @0184e33
(saveCameraParams: camera_matrix, distortion_coefficients, xi as a scalar, no image size) and
omni_stereo_calibration.cpp @0184e33 (saveCameraParams: camera_matrix_1,
distortion_coefficients_1, xi_1, the same with _2, and extrinsic_parameters, a 1x6 matrix of
om then T, no image size), opencv/opencv samples/cpp/stereo_calib.cpp @0dd31c3 (intrinsics.yml:
M1, D1, M2, D2 with no image size; extrinsics.yml: R, T, R1, R2, P1, P2, Q), OpenCV's
calibration sample (camera_matrix, distortion_coefficients, fisheye_model, image size), and
OpenCV 5.1's reader itself (the notes: /tmp/research/issue10.md section 5 on ``%YAML:1.0``).

Mapping (OpenCV -> omnisynth registry), for one camera and for each camera of a pair:

* K, D (4), xi: omnidir, K = [[fu, s, u0], [0, fv, v0], [0, 0, 1]], D = [k1, k2, p1, p2];
* K, D (4), no xi: kb4 (cv2.fisheye), fx = K[0,0], fy = K[1,1], cx = K[0,2], cy = K[1,2],
  D = [k1, k2, k3, k4] (no skew);
* K, D (5 or 8), no xi: pinhole_radtan8, D = [k1, k2, p1, p2, k3(, k4, k5, k6)] (no skew).

A pair's R (3x3, or om: a Rodrigues vector) and T (3 values) take a point from the first
camera's frame to the second's, X_2 = R X_1 + T (the stereoCalibrate functions' convention): the
pair's poses are given in the left camera's frame (reference ``left``), T_left_left = I and
T_left_right = [R | T]^-1. A file of only intrinsics (stereo_calib.cpp's intrinsics.yml) gives
no poses.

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

from omnisynth.core.geometry import invert, rigid, rodrigues
from omnisynth.render.cameras import (
    CameraModelBase,
    KannalaBrandtCamera,
    PinholeRadtan8Camera,
    UnifiedCamera,
)
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import (
    MAX_IMAGE_SIZE,
    FileStorageYamlLoader,
    NamedCamera,
    Parsed,
    ParsedCamera,
    brief,
    last_line,
    number,
    rigid_checked,
    shown,
    size,
    without_yaml_directive,
    yaml_problem,
)

SINGLE = {"K": ("K", "camera_matrix"), "D": ("D", "distortion_coefficients"), "xi": ("xi",)}
"""The keys of one camera's K, D and xi (a first present key wins)."""
STEREO = (("left", "1"), ("right", "2"))
"""A stereo pair's cameras: (name, the alias --camera also takes, which also ends its keys)."""


def stereo_keys(i: str) -> dict[str, tuple[str, ...]]:
    """The keys of camera ``i`` ("1" or "2") of a pair: cv2's K1 (stereo_calib.cpp's M1, the
    omnidir stereo sample's camera_matrix_1), D1 (distortion_coefficients_1), xi1 (xi_1)."""
    return {"K": (f"K{i}", f"M{i}", f"camera_matrix_{i}"),
            "D": (f"D{i}", f"distortion_coefficients_{i}"), "xi": (f"xi{i}", f"xi_{i}")}


PAIR_POSE = ("R", "om", "T", "extrinsic_parameters")
"""A pair's relative pose: R (3x3, or 3 values: a Rodrigues vector) or om (Rodrigues) with T
(3 values), or the omnidir
stereo sample's extrinsic_parameters (om, then T: 6 values)."""

NAME = "opencv"
XML_NAME = "opencv-xml"
DESCRIPTION = "OpenCV FileStorage YAML"
XML_DESCRIPTION = "OpenCV FileStorage XML"
SEVERAL = True  # one camera or a stereo pair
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
            raise ValidationError(f"not valid OpenCV FileStorage XML ({brief(str(err))})"
                                  ) from None
        return [(node.tag, *(node.findtext(k) for k in ("rows", "cols", "dt")),
                 len((node.findtext("data") or "").split()))
                for node in root.iter() if node.get("type_id") == "opencv-matrix"]
    matrices: list[dict] = []

    class MatrixLoader(FileStorageYamlLoader):  # the readers' loader, recording each matrix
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
        raise ValidationError(f"not valid OpenCV FileStorage YAML ({yaml_problem(err)})"
                              ) from None
    names = {id(v): brief(k, 60) if isinstance(k, str) else shown(k)
             for k, v in doc.items()} if isinstance(doc, dict) else {}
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
                                  f"rows={shown(rows)}, cols={shown(cols)}") from None
        depth = _DEPTH.match(str(dt or ""))
        if depth is None:
            raise ValidationError(f"{name}: an opencv-matrix needs dt (such as d), got "
                                  f"{shown(dt)}")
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


def _node_values(node: cv2.FileNode, name: str, counts: tuple[int, ...]) -> np.ndarray:
    """The numbers of an !!opencv-matrix or of a sequence (cv::Vec3d is written as one),
    flattened row by row."""
    if not node.isSeq():
        return _node_matrix(node, name, counts).ravel()
    values = []
    for i in range(node.size()):
        item = node.at(i)
        if not (item.isReal() or item.isInt()):
            raise ValidationError(f"{name}[{i}]: expected a number")
        values.append(number(item.real(), f"{name}[{i}]"))
    if len(values) not in counts:
        raise ValidationError(f"{name}: expected {' or '.join(map(str, counts))} values, got "
                              f"{len(values)}")
    return np.array(values)


def _node_size(fs: cv2.FileStorage) -> tuple[int, int] | None:
    values = []
    for name in ("image_width", "image_height"):
        node = fs.getNode(name)
        if node.empty():
            values.append(None)
        elif node.isInt():
            values.append(int(node.real()))
        else:
            value = node.string() if node.isString() else node.real() if node.isReal() else "?"
            raise ValidationError(f"{name}: expected an integer in [1, {MAX_IMAGE_SIZE}] "
                                  f"(pixels), got {shown(value)}")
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


def _xi(name: str, node: cv2.FileNode) -> float:
    """xi written as a number (the samples) or as a 1x1 matrix (cv2.omnidir's output)."""
    if node.isReal() or node.isInt():
        value = node.real()
    elif node.isMap():
        value = float(_node_matrix(node, name, (1,)).ravel()[0])
    else:
        raise ValidationError(f"{name}: must be a number")
    return number(value, name)


def _camera(k: tuple[str, cv2.FileNode], d: tuple[str, cv2.FileNode],
            xi: tuple[str, cv2.FileNode] | None) -> tuple[Any, str]:
    """(factory, what the file holds) of one camera's K, D and optional xi: with xi the
    unified model (D = k1, k2, p1, p2), else D's length decides: 4 Kannala-Brandt (cv2.fisheye),
    5 or 8 the pinhole with OpenCV's radial-tangential distortion."""
    (k_name, k_node), (d_name, d_node) = k, d
    K = _node_matrix(k_node, k_name, (9,)).reshape(3, 3)
    if xi is not None:
        D = _node_matrix(d_node, d_name, (4,)).ravel()
        value = _xi(*xi)

        def unified(w: int, h: int) -> CameraModelBase:
            return UnifiedCamera.from_opencv(K, D, value, w, h)

        return unified, (f"{k_name}, {d_name} (k1, k2, p1, p2), {xi[0]}: cv2.omnidir's unified "
                         "model")
    D = _node_matrix(d_node, d_name, (4, 5, 8)).ravel()
    if K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1.0:
        raise ValidationError(f"{k_name}: must be upper triangular with K[2,2] = 1")
    core = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    # cv2.fisheye: k1..k4 and no xi (kb4); else cv2.calibrateCamera's 5 or 8
    cls = KannalaBrandtCamera if D.size == 4 else PinholeRadtan8Camera
    _no_skew(K, k_name, "cv2.fisheye's model (kb4)" if D.size == 4
             else "the pinhole model with OpenCV's distortion")
    held = {4: f"{k_name}, {d_name} (Kannala-Brandt k1..k4), no xi: cv2.fisheye's model",
            5: f"{k_name}, {d_name} (k1, k2, p1, p2, k3), no xi: cv2.calibrateCamera's pinhole",
            8: f"{k_name}, {d_name} (k1, k2, p1, p2, k3, k4, k5, k6), no xi: "
               "cv2.calibrateCamera's rational pinhole"}[D.size]

    def factory(w: int, h: int) -> CameraModelBase:
        return cls(w, h, *core, *D)

    return factory, held


def _pair_pose(fs: cv2.FileStorage) -> tuple[np.ndarray | None, str]:
    """(T_2_1 = [R | T], which takes points from the first camera's frame to the second's;
    the keys it was read from), or (None, "") where the file states no relative pose."""
    found = {name: fs.getNode(name) for name in PAIR_POSE if not fs.getNode(name).empty()}
    if "extrinsic_parameters" in found:
        if len(found) > 1:
            raise ValidationError(f"extrinsic_parameters: the pair's pose is given twice (also "
                                  f"{', '.join(n for n in found if n != 'extrinsic_parameters')}"
                                  "; expected R and T, om and T, or extrinsic_parameters)")
        om_t = _node_values(found["extrinsic_parameters"], "extrinsic_parameters", (6,))
        m = rigid(rodrigues(om_t[:3]), om_t[3:])
        return rigid_checked(m, "extrinsic_parameters"), "extrinsic_parameters (om, T)"
    if not found:
        return None, ""
    if "R" in found and "om" in found:
        raise ValidationError("om: the pair's rotation is given twice (R and om; expected one)")
    rotation = "R" if "R" in found else "om" if "om" in found else None
    if rotation is None or "T" not in found:
        missing, given = ("T", rotation) if rotation else ("R", "T")
        raise ValidationError(f"{missing}: missing ({given} is given; a stereo pair's pose is R "
                              "(3x3 or a Rodrigues vector) or om with T (3 values))")
    values = _node_values(found[rotation], rotation, (9, 3) if rotation == "R" else (3,))
    # R as a matrix, or as the Rodrigues vector cv2.fisheye.stereoCalibrate also accepts
    R = values.reshape(3, 3) if values.size == 9 else rodrigues(values)
    t = _node_values(found["T"], "T", (3,))
    return rigid_checked(rigid(R, t), rotation), f"{rotation}, T"


def _stereo(fs: cv2.FileStorage, first: str) -> Parsed:
    """The pair of a stereo file (``first``: the first stereo key found)."""
    single = [n for names in SINGLE.values() for n in names if not fs.getNode(n).empty()]
    if single:
        raise ValidationError(f"{single[0]}: a single camera's key beside a stereo pair's "
                              f"{first} (expected one layout: K, D, xi or K1, D1, K2, D2, R, T)")
    stated = _node_size(fs)
    pose, pose_keys = _pair_pose(fs)
    parsed = []
    for (name, alias) in STEREO:
        keys = stereo_keys(alias)
        k, d = _first(fs, *keys["K"]), _first(fs, *keys["D"])
        for key, found in (("K", k), ("D", d)):
            if found is None:
                raise ValidationError(
                    f"{keys[key][0]}: missing (a stereo pair needs K1, D1, K2, D2, or "
                    f"stereo_calib.cpp's M1, D1, M2, D2, or the omnidir sample's "
                    f"camera_matrix_1, distortion_coefficients_1, ..._2; with xi1, xi2 for "
                    f"omnidir)")
        factory, held = _camera(k, d, _first(fs, *keys["xi"]))
        if pose is not None:
            held += f"; pair pose {pose_keys}"
        camera_pose = None if pose is None else np.eye(4) if alias == "1" else invert(pose)
        parsed.append(ParsedCamera(name, factory, stated, camera_pose, held, (alias,)))
    return Parsed(parsed, "left" if pose is not None else None)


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
        pair = [n for i in ("1", "2") for names in stereo_keys(i).values() for n in names
                if not fs.getNode(n).empty()]
        if pair:
            return _stereo(fs, pair[0])
        k = _first(fs, *SINGLE["K"])
        d = _first(fs, *SINGLE["D"])
        xi = _first(fs, *SINGLE["xi"])
        if k is None or d is None:
            missing = [n for n, v in (("K", k), ("D", d), ("xi", xi)) if v is None]
            raise ValidationError(f"missing {', '.join(missing)} (omnidir FileStorage needs K, "
                                  "D and xi; cv2.fisheye K and D; the samples' camera_matrix "
                                  "and distortion_coefficients; a stereo pair K1, D1, K2, D2)")
        stated = _node_size(fs)
        factory, held = _camera(k, d, xi)
    finally:
        fs.release()
    return Parsed([ParsedCamera("camera", factory, stated, held=held)])


def holds(camera: CameraModelBase) -> str | None:
    if camera.MODEL not in {m for m, _ in TARGETS}:
        return f"OpenCV FileStorage holds omnidir (K, D, xi), kb4 (cv2.fisheye) and " \
               f"pinhole_radtan8 (K, D), not {camera.MODEL}"
    return None


def _write_camera(fs: cv2.FileStorage, camera: CameraModelBase, suffix: str = "") -> None:
    """K, D (and xi for the unified model) of one camera, the keys ending in ``suffix``."""
    reason = holds(camera)
    if reason is not None:
        raise ValidationError(reason)
    if isinstance(camera, UnifiedCamera):
        fs.write(f"K{suffix}", camera.K)
        fs.write(f"D{suffix}", camera.D.reshape(1, 4))
        fs.write(f"xi{suffix}", camera.xi)
        return
    p = camera.params()
    fs.write(f"K{suffix}", np.array([[p[0], 0.0, p[2]], [0.0, p[1], p[3]], [0.0, 0.0, 1.0]]))
    d = p[4:]
    if isinstance(camera, PinholeRadtan8Camera) and not d[5:].any():
        d = d[:5]  # OpenCV's 5-coefficient model (no xi, 5 values: read back as radtan8)
    fs.write(f"D{suffix}", d.reshape(1, -1))


def _text(cameras: list[NamedCamera], xml: bool) -> str:
    """One camera as K, D, xi; two as a stereo pair K1, D1, (xi1,) K2, D2, (xi2,) and, where
    both poses are known, R and T (X_2 = R X_1 + T); one image size for all."""
    if len(cameras) > 2:
        raise ValidationError(f"OpenCV FileStorage holds one camera or a stereo pair, got "
                              f"{len(cameras)} ({', '.join(c.name for c in cameras)}; write one "
                              "with --camera NAME)")
    sizes = {(c.camera.width, c.camera.height) for c in cameras}
    if len(sizes) > 1:
        (a, b) = cameras
        raise ValidationError(f"OpenCV FileStorage holds one camera or a stereo pair of one "
                              f"image size; {a.name} is {a.camera.width}x{a.camera.height} and "
                              f"{b.name} {b.camera.width}x{b.camera.height} (write one with "
                              "--camera NAME)")
    flags = cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY
    flags |= cv2.FILE_STORAGE_FORMAT_XML if xml else cv2.FILE_STORAGE_FORMAT_YAML
    fs = cv2.FileStorage("", flags)
    width, height = sizes.pop()
    fs.write("image_width", width)
    fs.write("image_height", height)
    if len(cameras) == 1:
        _write_camera(fs, cameras[0].camera)
        return fs.releaseAndGetString()
    for named, (_, suffix) in zip(cameras, STEREO, strict=True):
        try:
            _write_camera(fs, named.camera, suffix)
        except ValidationError as err:
            raise ValidationError(f"{named.name}: {err}") from None
    left, right = (c.pose for c in cameras)
    if left is not None and right is not None:
        pair = invert(right) @ left  # T_2_1
        fs.write("R", pair[:3, :3])
        fs.write("T", pair[:3, 3].reshape(3, 1))
    return fs.releaseAndGetString()


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    return _text(cameras, xml=False)


def write_xml(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    return _text(cameras, xml=True)
