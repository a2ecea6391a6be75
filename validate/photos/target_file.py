"""The board of a real calibration session, read from the file the user gives.

Two forms are read:

* **Kalibr's target YAML** (as Kalibr's ``kalibr_common/ConfigReader.py``,
  ``CalibrationTargetParameters``, reads it; the fields are listed in
  :mod:`omnisynth.exports.tools`): ``target_type: checkerboard`` with ``targetCols``,
  ``targetRows`` (inner corners) and ``rowSpacingMeters``, ``colSpacingMeters`` (equal: our
  board has square squares), or ``target_type: aprilgrid`` with ``tagCols``, ``tagRows``,
  ``tagSize`` (metres) and ``tagSpacing`` (a ratio of tagSize). Kalibr's ``circlegrid`` is not
  a target omnisynth can detect and is refused.
* **TOML in our spec's ``[[targets]]`` form** (render/spec.py): one ``[[targets]]`` table, or
  the target's fields at the top level (``type``, ``inner_corners``, ``square_size``, ...;
  ``id`` defaults to ``"board"``), for checkerboards, AprilGrids and ChArUco boards.

A real board's white margin is not in Kalibr's file; ``border`` (TOML) says it, else it is
taken as one square (it matters only to the twin's render, never to detection).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from omnisynth.core.files import UnreadableFileError, read_capped
from omnisynth.render.spec import parse_targets
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.targets import Target
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import load_yaml

MAX_TARGET_BYTES = 1 << 20
"""Largest target file read (1 MiB; Kalibr's are a few hundred bytes)."""
KALIBR_TYPES = ("checkerboard", "aprilgrid")


def _text(path: Path) -> str:
    try:
        data = read_capped(path, MAX_TARGET_BYTES)
    except UnreadableFileError as err:
        raise ValidationError(f"--target {path}: {err}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValidationError(f"--target {path}: not UTF-8 text") from None


def read_target(path: str | Path) -> Target:
    """The board described by ``path`` (see the module docstring), or ValidationError naming
    the file and the field."""
    path = Path(path)
    text = _text(path)
    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ValidationError(f"--target {path}: not valid TOML ({err})") from None
        return _from_toml(data, path)
    try:
        data = load_yaml(text)
    except ValueError as err:
        raise ValidationError(f"--target {path}: {err}") from None
    if not isinstance(data, dict):
        raise ValidationError(f"--target {path}: not a Kalibr target YAML (a mapping with "
                              f"target_type) nor a .toml file")
    return _from_kalibr(data, path)


def _from_toml(data: dict[str, Any], path: Path) -> Target:
    if "targets" in data:
        raw = data["targets"]
        if not isinstance(raw, list) or len(raw) != 1:
            raise ValidationError(f"--target {path}: targets: must hold exactly one "
                                  f"[[targets]] table")
        extra = sorted(set(data) - {"targets"})
        if extra:
            raise ValidationError(f"--target {path}: unknown key {extra[0]!r} beside "
                                  f"[[targets]]")
    else:
        raw = [data]
    table = dict(raw[0]) if isinstance(raw[0], dict) else raw[0]
    if isinstance(table, dict):
        table.setdefault("id", "board")
        if "border" not in table:
            table["border"] = _default_border(table)
    try:
        return parse_targets([table])[0].board
    except SpecError as err:
        raise ValidationError(f"--target {path}: {err}") from None


def _default_border(table: dict[str, Any]) -> float:
    """One square (checkerboard, ChArUco) or 0 (an AprilGrid, whose margin is its own)."""
    size = table.get("square_size")
    return float(size) if isinstance(size, int | float) and size > 0 else 0.0


def _field(data: dict[str, Any], key: str, path: Path) -> Any:
    if key not in data:
        raise ValidationError(f"--target {path}: {key}: missing (a Kalibr "
                              f"{data.get('target_type')} target needs it)")
    return data[key]


def _from_kalibr(data: dict[str, Any], path: Path) -> Target:
    kind = data.get("target_type")
    if kind not in KALIBR_TYPES:
        raise ValidationError(f"--target {path}: target_type: must be one of "
                              f"{', '.join(KALIBR_TYPES)}, got {kind!r}")
    if kind == "checkerboard":
        known = {"target_type", "targetCols", "targetRows", "rowSpacingMeters",
                 "colSpacingMeters"}
        row = _field(data, "rowSpacingMeters", path)
        col = _field(data, "colSpacingMeters", path)
        if isinstance(row, int | float) and isinstance(col, int | float) and row != col:
            raise ValidationError(f"--target {path}: rowSpacingMeters ({row}) and "
                                  f"colSpacingMeters ({col}) must be equal (square squares)")
        table = {"id": "board", "type": "checkerboard",
                 "inner_corners": [_field(data, "targetCols", path),
                                   _field(data, "targetRows", path)],
                 "square_size": row}
        table["border"] = _default_border(table)
        where = {"inner_corners": "targetCols/targetRows", "square_size": "rowSpacingMeters"}
    else:
        known = {"target_type", "tagCols", "tagRows", "tagSize", "tagSpacing", "codeOffset"}
        table = {"id": "board", "type": "aprilgrid", "tag_cols": _field(data, "tagCols", path),
                 "tag_rows": _field(data, "tagRows", path),
                 "tag_size": _field(data, "tagSize", path),
                 "tag_spacing": _field(data, "tagSpacing", path)}
        where = {"tag_cols": "tagCols", "tag_rows": "tagRows", "tag_size": "tagSize",
                 "tag_spacing": "tagSpacing"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValidationError(f"--target {path}: unknown field {unknown[0]!r} for a Kalibr "
                              f"{kind} target (known: {', '.join(sorted(known))})")
    try:
        return parse_targets([table])[0].board
    except SpecError as err:  # name Kalibr's field, not ours
        message = str(err).replace("targets[0].", "")
        for ours, theirs in where.items():
            message = message.replace(ours, theirs, 1) if message.startswith(ours) else message
        raise ValidationError(f"--target {path}: {message}") from None
