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

from omnisynth.core.files import UnreadableFileError, parse_json_bounded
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

MAX_FILE_BYTES = 16 << 20
"""Largest camera file read (16 MiB). A Kalibr camchain, an OpenCV FileStorage, a camodocal or
basalt file is a few KB; the largest legitimate ones are a mrcal .cameramodel carrying its
``optimization_inputs`` (base85 of the whole solve: mrcal's own
doc/data/figueroa-overpass-looking-S/splined-0.cameramodel is 398 KB) and a dataset.json read as
omnisynth JSON (7 to 20 KB per calibration view, measured: 16 MiB holds about 800 views). The
cap bounds what a FIFO, a device or a huge file can make a command read and hold."""

MAX_YAML_NODES = 100_000
"""Most YAML nodes a camera file may expand to, aliases counted as often as they are used
(a camchain has about 50 per camera). A 600-byte file of nested aliases (nine aliases of nine
aliases ... eight deep) expands to 43 million; any walk of the loaded value (a repr, a
comparison, numpy) would then take minutes and gigabytes, so it is refused while composing."""

MAX_YAML_DEPTH = 32
"""Deepest nesting of YAML collections in a camera file (a camchain is 4 deep): PyYAML's
composer recurses once per level."""


class YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, also reading ``1e-05`` (no dot) as a number, as YAML 1.2 and the
    C++ writers do (YAML 1.1, PyYAML's default, reads it as a string); bounded while composing:
    at most :data:`MAX_YAML_NODES` nodes once aliases are expanded, :data:`MAX_YAML_DEPTH`
    levels, no alias of a collection inside itself (a recursive value, which every walk of it
    would follow forever). ``ALIASES`` False refuses aliases altogether (OpenCV's FileStorage
    dialect, whose reader has none: see :class:`FileStorageYamlLoader`)."""

    ALIASES = True

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._weights: dict[int, int] = {}  # id(node) -> its node count, aliases expanded
        self._expanded = 0
        self._depth = 0

    def _count(self, n: int, mark: Any) -> None:
        self._expanded += n
        if self._expanded > MAX_YAML_NODES:
            raise yaml.composer.ComposerError(
                None, None, f"more than {MAX_YAML_NODES} values once its aliases are expanded",
                mark)

    def compose_node(self, parent: Any, index: Any) -> Any:
        """PyYAML's compose_node, each node weighed as it is made: 1 plus its children's
        weights, an alias adding its anchor's whole weight (see the class)."""
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            if not self.ALIASES:
                raise yaml.composer.ComposerError(
                    None, None, "an alias (*NAME), which OpenCV's FileStorage does not read",
                    event.start_mark)
            node = super().compose_node(parent, index)
            weight = self._weights.get(id(node))
            if weight is None:  # its anchor's collection is still being composed
                raise yaml.composer.ComposerError(
                    None, None, "an alias of a collection inside itself (a recursive value)",
                    event.start_mark)
            self._count(weight, event.start_mark)
            return node
        self._depth += 1
        if self._depth > MAX_YAML_DEPTH:
            raise yaml.composer.ComposerError(
                None, None, f"nested more than {MAX_YAML_DEPTH} deep", self.peek_event().start_mark)
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if isinstance(node, yaml.SequenceNode):
            weight = 1 + sum(self._weights[id(c)] for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            weight = 1 + sum(self._weights[id(k)] + self._weights[id(v)] for k, v in node.value)
        else:
            weight = 1
        self._weights[id(node)] = weight
        self._count(1, node.start_mark)
        return node


class FileStorageYamlLoader(YamlLoader):
    """:class:`YamlLoader` for OpenCV's FileStorage dialect (OpenCV FileStorage, camodocal and
    VINS files): no aliases. OpenCV's reader has none (it reads ``*a`` as the string "*a"
    (OpenCV 5.1, measured), and camodocal, VINS and OpenCV itself write with it), so a file
    with aliases would mean one thing here and another to the tools it is for."""

    ALIASES = False


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def _opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> Any:
    """An ``!!opencv-matrix`` (beside the camera keys of a VINS config): its mapping."""
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    return loader.construct_scalar(node) if isinstance(node, yaml.ScalarNode) else None


YamlLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def brief(text: str, limit: int = 80) -> str:
    """A parser's message on one line and at most ``limit`` characters: parsers quote what
    they read (an alias's name, a tag, a token), which must not bring a file's contents into
    an error."""
    line = " ".join(text.split())
    return line if len(line) <= limit else line[:limit - 3] + "..."


def without_yaml_directive(text: str) -> str:
    """``text`` without OpenCV's ``%YAML:1.0`` directive line, which PyYAML refuses."""
    return "\n".join("" if line.startswith("%YAML") else line for line in text.splitlines())


def load_yaml(text: str, loader: type[YamlLoader] = YamlLoader) -> Any:
    """A YAML document read safely and bounded (:func:`without_yaml_directive` first;
    ``loader``: :class:`YamlLoader` or :class:`FileStorageYamlLoader`). Errors are one-line
    ValidationErrors."""
    body = without_yaml_directive(text)
    try:
        return yaml.load(body, Loader=loader)  # a SafeLoader subclass
    except yaml.YAMLError as err:
        raise ValidationError(f"not valid YAML ({yaml_problem(err)})") from None


def yaml_problem(err: yaml.YAMLError) -> str:
    """What PyYAML found wrong and the line, without the lines of the file it quotes."""
    problem = getattr(err, "problem", None) or (str(err).strip().splitlines() or ["?"])[0]
    mark = getattr(err, "problem_mark", None)
    return brief(str(problem)) + (f", line {mark.line + 1}" if mark else "")


def load_json(text: str) -> Any:
    """A JSON document, nesting bounded (:func:`omnisynth.core.files.parse_json_bounded`).
    Errors are one-line ValidationErrors."""
    try:
        return parse_json_bounded(text)
    except UnreadableFileError as err:
        detail = str(err).removeprefix("not JSON (").removesuffix(")")
        raise ValidationError(f"not valid JSON ({detail})") from None


def dump_yaml(data: Any) -> str:
    """Block-style YAML with lists of numbers in flow style, keys in the given order; Python
    floats are written with repr's digits (they read back exactly)."""
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)


def last_line(err: BaseException) -> str:
    """An exception's last line, OpenCV's source location dropped, cut by :func:`brief`."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    line = lines[-1] if lines else type(err).__name__
    return brief(re.sub(r"^OpenCV\([^)]*\) \S+: error: ", "", line))  # drop OpenCV's source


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


MAX_NAME_LENGTH = 100
"""Longest camera name a file may give (characters): names are printed and compared, and a
camchain's ``cam0`` or camodocal's ``camera_name`` is a word."""


def camera_name(value: Any, field: str) -> str:
    """A camera's name as the file gives it (a mapping key, ``camera_name``): a string of at
    most :data:`MAX_NAME_LENGTH` characters; other keys (a number) by their bounded repr."""
    name = value if isinstance(value, str) else shown(value)
    if len(name) > MAX_NAME_LENGTH:
        raise ValidationError(f"{field}: a camera name of {len(name)} characters (at most "
                              f"{MAX_NAME_LENGTH}): {shown(name)}")
    return name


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
