"""Camera files read and written in the formats other tools use, one module per format.

==============  =======================================  =======================================
format          file                                     registry models it holds
==============  =======================================  =======================================
``kalibr``      Kalibr camchain YAML (several cameras)   omnidir (omni / pinhole + radtan, no
                                                         skew), ds, eucm, kb4 (pinhole-equi)
``opencv``      OpenCV FileStorage YAML (one camera or   omnidir (K, D, xi), kb4 (cv2.fisheye
``opencv-xml``  OpenCV FileStorage XML   a stereo pair)  K, D), pinhole_radtan8 (K, D 5 or 8)
``basalt``      basalt calibration.json (several)        ucm, eucm, ds, kb4, omnidir as pinhole
``camodocal``   camodocal / VINS YAML (%YAML:1.0)        omnidir (MEI, PINHOLE; no skew), kb4
``mrcal``       mrcal .cameramodel                       omnidir with xi = 0 (OPENCV4, PINHOLE),
                                                         pinhole_radtan8 (OPENCV5, OPENCV8),
                                                         mrcal's splined model (through mrcal)
``json``        omnisynth JSON (several)                 every model, mrcal's splined model
==============  =======================================  =======================================

:data:`FORMATS` maps a name to its :class:`Format` (detect, read, write and what it holds).
:func:`read_camera_file` reads any of them (the format is recognised from the content, the
``.json`` / ``.cameramodel`` suffix breaking ties) into a :class:`CameraFile` of one or several
named cameras (a camera may also answer to an alias: an OpenCV stereo pair's ``left`` is
``1``); :func:`write_camera_file` writes one. A written file read back gives the same
parameters exactly (floats are written with all their digits). Every problem is a one-line
ValidationError naming the file and the field.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2

from omnisynth.core.files import UnreadableFileError, parse_json_bounded, read_capped
from omnisynth.render.cameras import CameraModelBase, CameraParameterError
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import (
    basalt,
    camodocal,
    kalibr,
    mrcal,
    omnisynth_json,
    opencv,
)
from omnisynth.validate.models.camera_files.common import (
    MAX_FILE_BYTES,
    MAX_IMAGE_SIZE,
    NamedCamera,
    Parsed,
    last_line,
    load_yaml,
)
from omnisynth.validate.models.mrcal_bridge import MrcalCamera

FORMAT_NAMES = ("OpenCV FileStorage YAML or XML, a Kalibr camchain, basalt calibration.json, "
                "camodocal YAML, a mrcal .cameramodel or omnisynth JSON")


@dataclass(frozen=True)
class Format:
    """One file format: how to recognise, read and write it, and what it can hold."""

    name: str
    description: str
    detect: Callable[[str, Path], bool]
    read: Callable[[str, Path], Parsed]
    write: Callable[[list[NamedCamera], str | None, dict], str]
    holds: Callable[[CameraModelBase], str | None]
    targets: tuple[tuple[str, dict[str, float]], ...]
    several: bool
    suffix: str


FORMATS: dict[str, Format] = {f.name: f for f in (
    Format(kalibr.NAME, kalibr.DESCRIPTION, kalibr.detect, kalibr.read, kalibr.write,
           kalibr.holds, kalibr.TARGETS, kalibr.SEVERAL, ".yaml"),
    Format(opencv.NAME, opencv.DESCRIPTION, opencv.detect, opencv.read, opencv.write,
           opencv.holds, opencv.TARGETS, opencv.SEVERAL, ".yaml"),
    Format(opencv.XML_NAME, opencv.XML_DESCRIPTION, opencv.detect_xml, opencv.read,
           opencv.write_xml, opencv.holds, opencv.TARGETS, opencv.SEVERAL, ".xml"),
    Format(basalt.NAME, basalt.DESCRIPTION, basalt.detect, basalt.read, basalt.write,
           basalt.holds, basalt.TARGETS, basalt.SEVERAL, ".json"),
    Format(camodocal.NAME, camodocal.DESCRIPTION, camodocal.detect, camodocal.read,
           camodocal.write, camodocal.holds, camodocal.TARGETS, camodocal.SEVERAL, ".yaml"),
    Format(mrcal.NAME, mrcal.DESCRIPTION, mrcal.detect, mrcal.read, mrcal.write, mrcal.holds,
           mrcal.TARGETS, mrcal.SEVERAL, ".cameramodel"),
    Format(omnisynth_json.NAME, omnisynth_json.DESCRIPTION, omnisynth_json.detect,
           omnisynth_json.read, omnisynth_json.write, omnisynth_json.holds,
           omnisynth_json.TARGETS, omnisynth_json.SEVERAL, ".json"),
)}
"""Format name -> :class:`Format`."""


@dataclass(frozen=True)
class CameraFile:
    """The cameras of one file, in file order."""

    path: Path | None
    format: str
    cameras: dict[str, NamedCamera]
    reference: str | None = None  # the poses' frame: "imu", "cam0", "ref" or "left"
    extras: dict[str, Any] = field(default_factory=dict)
    names: tuple[str, ...] = ()  # every camera of the file (``cameras`` may hold one of them)
    aliases: dict[str, str] = field(default_factory=dict)  # alias -> camera name ("1": "left")

    def camera(self, name: str | None = None, flag: str = "--camera", where: str | None = None
               ) -> NamedCamera:
        """The camera called ``name`` (or aliased so); without a name the only one (several
        are refused, naming the choices). Errors start with ``where`` (default: the file's
        path)."""
        where = where or str(self.path)
        if name is not None:
            name = self.aliases.get(name, name)
            if name not in self.cameras:
                raise ValidationError(f"{where}: {flag} {name}: no such camera (the file has "
                                      f"{self.choices(self.cameras)})")
            return self.cameras[name]
        if len(self.cameras) > 1:
            raise ValidationError(f"{where}: holds {len(self.cameras)} cameras "
                                  f"({self.choices(self.cameras)}); choose one with {flag} NAME")
        return next(iter(self.cameras.values()))

    def choices(self, names: Any = None) -> str:
        """``names`` (default: every camera of the file) with their aliases: "left (or 1),
        right (or 2)"."""
        return choices(self.names if names is None else names, self.aliases)


def choices(names: Any, aliases: dict[str, str]) -> str:
    """The camera names --camera takes, each with its aliases ("left (or 1), right (or 2)")."""
    out = []
    for name in names:
        others = [a for a, n in aliases.items() if n == name]
        out.append(f"{name} (or {' or '.join(others)})" if others else str(name))
    return ", ".join(out)


def detect_format(text: str, path: Path) -> str:
    """The format of a file's text: XML; a mrcal dict; JSON (basalt, else omnisynth); OpenCV's
    ``%YAML`` (camodocal when it has its keys, else FileStorage); other YAML (Kalibr, or
    camodocal without the directive)."""
    stripped = text.lstrip()
    if opencv.detect_xml(text, path):
        return opencv.XML_NAME
    if path.suffix.lower() == ".cameramodel" or (
            not stripped.startswith("%YAML") and mrcal.detect(text, path)
            and path.suffix.lower() != ".json" and not _is_json(stripped)):
        return mrcal.NAME
    if path.suffix.lower() == ".json" or _is_json(stripped):
        return basalt.NAME if basalt.detect(text, path) else omnisynth_json.NAME
    if opencv.detect(text, path):
        return camodocal.NAME if camodocal.detect(text, path) else opencv.NAME
    data = load_yaml(text)
    if not isinstance(data, dict):
        raise ValidationError(f"not a calibration (expected a mapping, got "
                              f"{type(data).__name__}; {FORMAT_NAMES})")
    if "camera_model" not in data and not any(
            isinstance(v, dict) and "camera_model" in v for v in data.values()) and (
            "projection_parameters" in data or "model_type" in data):
        return camodocal.NAME
    return kalibr.NAME


def _is_json(stripped: str) -> bool:
    if not stripped.startswith("{"):
        return False
    try:
        parse_json_bounded(stripped)
    except UnreadableFileError:
        return False
    return True


def _text(path: Path, where: str) -> str:
    """The text of a camera file: a regular file of at most :data:`MAX_FILE_BYTES` (a FIFO or
    a device is refused, never read), UTF-8 without NUL bytes."""
    if path.is_dir():
        raise ValidationError(f"{where}: a folder, not a camera file")
    if not path.exists() and not path.is_symlink():
        raise ValidationError(f"{where}: no such file")
    try:
        raw = read_capped(path, MAX_FILE_BYTES)
    except UnreadableFileError as err:
        raise ValidationError(f"{where}: {err} (a camera file is a regular file of at most "
                              f"{MAX_FILE_BYTES >> 20} MiB)") from None
    if not raw.strip():
        raise ValidationError(f"{where}: empty file (expected {FORMAT_NAMES})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or "\0" in text:
        raise ValidationError(f"{where}: not a text file (expected {FORMAT_NAMES})")
    return text


def read_camera_file(path: str | Path, camera: str | None = None,
                     size: tuple[int, int] | None = None, flag: str | None = None,
                     camera_flag: str = "--camera", size_flag: str = "--size") -> CameraFile:
    """The cameras of a camera file in any format of :data:`FORMATS`, each built at the
    file's image size, or at ``size`` where the file states none (a file without a size and
    no ``size`` is refused: nothing assumes an image size). With ``camera`` only that camera
    is kept. Errors are one-line ValidationErrors starting with ``flag`` (if given) and the
    path."""
    path = Path(path)
    where = f"{flag} {path}" if flag else str(path)
    text = _text(path, where)
    try:
        name = detect_format(text, path)
        parsed = FORMATS[name].read(text, path)
        aliases = {a: c.name for c in parsed.cameras for a in c.aliases}
        chosen = [c for c in parsed.cameras
                  if camera is None or c.name == camera or camera in c.aliases]
        if camera is not None and not chosen:
            raise ValidationError(f"{camera_flag} {camera}: no such camera (the file has "
                                  f"{choices((c.name for c in parsed.cameras), aliases)})")
        names = [c.name for c in chosen]
        if len(set(names)) != len(names):
            raise ValidationError(f"two cameras are called {max(names, key=names.count)!r}")
        cameras = {}
        for c in chosen:
            at = c.stated_size or size
            if at is None:
                raise ValidationError(f"{'camera ' + c.name + ' ' if len(chosen) > 1 else ''}"
                                      f"has no image size; pass {size_flag} WxH")
            cameras[c.name] = NamedCamera(c.name, c.factory(*at), c.stated_size, c.pose,
                                          c.held)
    except ValidationError as err:
        raise ValidationError(f"{where}: {err}") from None
    except CameraParameterError as err:
        raise ValidationError(f"{where}: malformed ({err})") from None
    except RecursionError:
        raise ValidationError(f"{where}: malformed (nested too deeply)") from None
    except MemoryError:
        raise ValidationError(f"{where}: malformed (too large to read)") from None
    except (ValueError, KeyError, TypeError, IndexError, AttributeError, cv2.error) as err:
        raise ValidationError(f"{where}: malformed ({type(err).__name__}: {last_line(err)})"
                              ) from None
    return CameraFile(path, name, cameras, parsed.reference, parsed.extras,
                      tuple(c.name for c in parsed.cameras), aliases)


def format_of(name: str, flag: str = "--to") -> Format:
    try:
        return FORMATS[name]
    except KeyError:
        raise ValidationError(f"{flag} {name}: unknown format; known: "
                              f"{', '.join(FORMATS)}") from None


def render_camera_file(format: str, cameras: list[NamedCamera], reference: str | None = None,
                       extras: dict | None = None) -> str:
    """The text of a camera file in ``format`` holding ``cameras`` (ValidationError naming
    the camera when the format cannot hold its model: convert it first)."""
    fmt = format_of(format)
    if not cameras:
        raise ValidationError("no camera to write")
    if len(cameras) > 1 and not fmt.several:
        raise ValidationError(f"{fmt.description} holds one camera, got {len(cameras)} "
                              f"({', '.join(c.name for c in cameras)})")
    for c in cameras:
        reason = fmt.holds(c.camera)
        if reason is not None:
            raise ValidationError(f"{c.name}: {reason}")
    return fmt.write(cameras, reference, extras or {})


def write_camera_file(path: str | Path, format: str,
                      cameras: list[NamedCamera] | CameraModelBase | MrcalCamera | CameraFile,
                      reference: str | None = None, extras: dict | None = None) -> Path:
    """Write ``cameras`` (named cameras, one camera of the registry or of mrcal, or a
    CameraFile's cameras with their reference and extras) to ``path`` in ``format``,
    atomically (a temporary file renamed)."""
    if isinstance(cameras, CameraFile):
        reference, extras = cameras.reference, cameras.extras
        cameras = list(cameras.cameras.values())
    elif isinstance(cameras, CameraModelBase | MrcalCamera):
        cameras = [NamedCamera("cam0", cameras, (cameras.width, cameras.height))]
    text = render_camera_file(format, list(cameras), reference, extras)
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent or ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


__all__ = ["FORMATS", "FORMAT_NAMES", "MAX_FILE_BYTES", "MAX_IMAGE_SIZE", "CameraFile", "Format",
           "NamedCamera", "detect_format", "format_of", "read_camera_file", "render_camera_file",
           "write_camera_file"]
