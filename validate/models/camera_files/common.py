"""What the camera-file formats share: strict field readers (a number is a number: never a
string or a bool; finite), image sizes, YAML without surprises, poses, the parsed form."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from omnisynth.core.geometry import (
    quaternion_to_rotation,
    rigid,
    rodrigues,
    rotation_to_quaternion,
    rotation_to_rvec,
)
from omnisynth.core.reporting import shown
from omnisynth.render.cameras import CameraModelBase
from omnisynth.validate.errors import ValidationError

MAX_IMAGE_SIZE = 65536
"""Largest image width or height a camera file may state (pixels)."""


class YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading ``1e-05`` (no dot) as a number, as YAML 1.2 and the
    C++ writers do (YAML 1.1, PyYAML's default, reads it as a string)."""


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
    """An ``!!opencv-matrix`` (beside the camera keys of a VINS config): its mapping."""
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    return loader.construct_scalar(node) if isinstance(node, yaml.ScalarNode) else None


YamlLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def without_yaml_directive(text: str) -> str:
    """``text`` without OpenCV's ``%YAML:1.0`` directive line, which PyYAML refuses."""
    return "\n".join(line for line in text.splitlines() if not line.startswith("%YAML"))


def load_yaml(text: str) -> Any:
    """A YAML document read safely (:func:`without_yaml_directive` first). Errors are one-line
    ValidationErrors."""
    body = without_yaml_directive(text)
    try:
        return yaml.load(body, Loader=YamlLoader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        problem = getattr(err, "problem", None) or str(err).strip().splitlines()[0]
        mark = getattr(err, "problem_mark", None)
        raise ValidationError(f"not valid YAML ({problem}"
                              f"{f', line {mark.line + 1}' if mark else ''})") from None


def dump_yaml(data: Any) -> str:
    """Block-style YAML with lists of numbers in flow style, keys in the given order; Python
    floats are written with repr's digits (they read back exactly)."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def last_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    line = lines[-1] if lines else type(err).__name__
    return re.sub(r"^OpenCV\([^)]*\) \S+: error: ", "", line)  # drop OpenCV's source line


def number(value: Any, name: str) -> float:
    """A finite number; a string or a bool is refused (a number must be written as one)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValidationError(f"{name}: expected a number, got {shown(value)}")
    try:
        out = float(value)
    except OverflowError:  # an integer beyond float's range
        out = math.inf
    if not math.isfinite(out):
        raise ValidationError(f"{name}: must be a finite number, got {shown(value)}")
    return out


def numbers(value: Any, name: str, n: int, labels: str = "") -> list[float]:
    if not isinstance(value, list) or len(value) != n:
        raise ValidationError(f"{name}: expected a list of {n} numbers{labels}, got "
                              f"{shown(value)}")
    return [number(v, f"{name}[{i}]") for i, v in enumerate(value)]


def pixels(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_IMAGE_SIZE:
        raise ValidationError(f"{name}: expected an integer in [1, {MAX_IMAGE_SIZE}] (pixels), "
                              f"got {shown(value)}")
    return value


def size(width: Any, height: Any, names: tuple[str, str]) -> tuple[int, int] | None:
    """(width, height), or None when the file states neither."""
    if width is None and height is None:
        return None
    for value, name, other in ((width, names[0], names[1]), (height, names[1], names[0])):
        if value is None:
            raise ValidationError(f"{name}: missing ({other} is given)")
    return pixels(width, names[0]), pixels(height, names[1])


def mapping(value: Any, name: str) -> dict:
    if not isinstance(value, dict):
        raise ValidationError(f"{name}: expected a mapping, got {shown(value)}")
    return value


def fields_of(record: Any, name: str, keys: tuple[str, ...]) -> list[float]:
    """The numbers ``record[key]`` of a mapping holding exactly ``keys``."""
    record = mapping(record, name)
    missing = [k for k in keys if k not in record]
    if missing:
        raise ValidationError(f"{name}: missing {', '.join(missing)} (expected "
                              f"{', '.join(keys)})")
    unknown = sorted(str(k) for k in record if k not in keys)
    if unknown:
        raise ValidationError(f"{name}: unknown key(s) {', '.join(unknown)} (expected "
                              f"{', '.join(keys)})")
    return [number(record[k], f"{name}.{k}") for k in keys]


def floats(values: Any) -> list[float]:
    """Plain Python floats (a writer's list: YAML and JSON write 460.0, never 460)."""
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


# ---------------------------------------------------------------------------------------------
# Poses
# ---------------------------------------------------------------------------------------------

ROTATION_TOLERANCE = 1e-6
"""How far a stated rotation may be from orthonormal (|R^T R - I|, max entry)."""


def transform(value: Any, name: str) -> np.ndarray:
    """A 4x4 rigid transform written as 4 rows of 4 numbers."""
    if not isinstance(value, list) or len(value) != 4:
        raise ValidationError(f"{name}: expected 4 rows of 4 numbers, got {shown(value)}")
    m = np.array([numbers(row, f"{name}[{i}]", 4) for i, row in enumerate(value)])
    return rigid_checked(m, name)


def rigid_checked(m: np.ndarray, name: str) -> np.ndarray:
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0], atol=0.0):
        raise ValidationError(f"{name}: the last row must be [0, 0, 0, 1], got "
                              f"{m[3].tolist()}")
    r = m[:3, :3]
    if (np.abs(r.T @ r - np.eye(3)).max() > ROTATION_TOLERANCE
            or np.linalg.det(r) <= 0):
        raise ValidationError(f"{name}: not a rotation (R^T R must be I, det R = 1)")
    return m


def from_quaternion(px: float, py: float, pz: float, qx: float, qy: float, qz: float,
                    qw: float, name: str) -> np.ndarray:
    """4x4 transform of a translation and a unit quaternion (x, y, z, w; Hamilton)."""
    n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    if not abs(n - 1.0) < 1e-3:
        raise ValidationError(f"{name}: the quaternion must have unit length, got |q| = {n:.6g}")
    return rigid(quaternion_to_rotation(np.array([qw, qx, qy, qz])), [px, py, pz])


def to_quaternion(m: np.ndarray) -> dict[str, float]:
    """{px, py, pz, qx, qy, qz, qw} of a 4x4 transform (qw >= 0)."""
    w, x, y, z = rotation_to_quaternion(m[:3, :3])
    t = m[:3, 3]
    return {"px": float(t[0]), "py": float(t[1]), "pz": float(t[2]), "qx": float(x),
            "qy": float(y), "qz": float(z), "qw": float(w)}


def from_rt(rt: list[float]) -> np.ndarray:
    """4x4 transform of mrcal's rt (Rodrigues r, then t): x' = R(r) x + t."""
    return rigid(rodrigues(np.array(rt[:3])), rt[3:])


def to_rt(m: np.ndarray) -> list[float]:
    return [*rotation_to_rvec(m[:3, :3]).tolist(), *m[:3, 3].tolist()]


# ---------------------------------------------------------------------------------------------
# What a format's reader returns
# ---------------------------------------------------------------------------------------------

Factory = Callable[[int, int], CameraModelBase]
"""Builds a camera at an image size (the file's own, or the one the caller gives)."""


@dataclass(frozen=True)
class ParsedCamera:
    """One camera of a file, before its image size is settled."""

    name: str
    factory: Factory
    stated_size: tuple[int, int] | None
    pose: np.ndarray | None = None  # T_ref_cam: this camera's frame -> the file's reference
    held: str | None = None  # what the file states for it, in the file's names (see NamedCamera)
    aliases: tuple[str, ...] = ()  # other names --camera takes for it (an OpenCV pair's "1")


@dataclass(frozen=True)
class NamedCamera:
    """One camera of a camera file: its name, the model's camera (at the file's image size, or
    at the size the reader was given when the file states none), its pose in the file's
    reference frame, where the format has one, and ``held``: what the file states for it, in
    the file's own names (``"K, D (Kannala-Brandt k1..k4), no xi"``; None where the reader
    says nothing more than the model's parameter names)."""

    name: str
    camera: CameraModelBase
    stated_size: tuple[int, int] | None  # the file's own image size; None: it states none
    pose: np.ndarray | None = None  # T_ref_cam
    held: str | None = None


@dataclass(frozen=True)
class Parsed:
    cameras: list[ParsedCamera]
    reference: str | None = None  # the frame poses map into: "imu", "cam0" or "ref"
    extras: dict[str, Any] = field(default_factory=dict)  # kept for rewriting the format
