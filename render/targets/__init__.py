"""Calibration targets with exact geometry, one module per type.

==================  ===================  ==========================================================
type                class                frame and corner ids (the module docstrings say more)
==================  ===================  ==========================================================
``checkerboard``    :class:`Checkerboard`  OpenCV: origin at the first inner corner, x along a row,
                                         y down, face towards -z; ids row by row
``aprilgrid``       :class:`AprilGrid`   Kalibr: origin at tag 0's outer bottom-left corner, x
                                         right, y up, face towards +z; Kalibr's point ids
``charuco``         :class:`Charuco`     OpenCV: origin at the board's top-left corner, x right,
                                         y down, face towards -z; ChArUco corner ids
==================  ===================  ==========================================================

Every target offers ``TYPE``, ``id``, ``object_points()`` (row k is the corner whose id, as the
target's tool numbers it, is k), ``corner_count``, ``record()`` (its dataset.json fields),
``face_normal()`` (the printed face's outward normal in the target frame), ``bounds()`` and
``outline()`` (the sheet), ``pattern_bounds()`` (the pattern without its border),
``texture()`` (a bitmap whose edges lie on texel boundaries, looked up with nearest
filtering) and ``local_to_target()`` (the Mitsuba rectangle's placement).
"""

from omnisynth.render.targets.aprilgrid import AprilGrid
from omnisynth.render.targets.base import BLACK_ALBEDO, WHITE_ALBEDO, TargetError
from omnisynth.render.targets.charuco import Charuco
from omnisynth.render.targets.checkerboard import Checkerboard

Target = Checkerboard | AprilGrid | Charuco
TARGET_TYPES = {"checkerboard": Checkerboard, "aprilgrid": AprilGrid, "charuco": Charuco}

__all__ = ["BLACK_ALBEDO", "TARGET_TYPES", "WHITE_ALBEDO", "AprilGrid", "Charuco",
           "Checkerboard", "Target", "TargetError", "target_from_record"]


def target_from_record(record: dict) -> Target:
    """The target of a dataset.json ``targets`` entry (its ``type`` and fields; the other keys
    of the entry, such as ``T_world_target`` or an AprilGrid's ``basalt_corner_ids``, are
    ignored). KeyError, TypeError or TargetError (a ValueError) when the entry is malformed."""
    kind = record.get("type", "checkerboard")
    if kind == "checkerboard":
        return Checkerboard(id=record["id"], inner_corners=tuple(record["inner_corners"]),
                            square_size=float(record["square_size"]),
                            border=float(record["border"]))
    if kind == "aprilgrid":
        return AprilGrid(id=record["id"], tag_cols=int(record["tag_cols"]),
                         tag_rows=int(record["tag_rows"]), tag_size=float(record["tag_size"]),
                         tag_spacing=float(record["tag_spacing"]),
                         border=float(record["border"]), family=record.get("family", "t36h11"))
    if kind == "charuco":
        return Charuco(id=record["id"], squares=tuple(record["squares"]),
                       square_size=float(record["square_size"]),
                       marker_size=float(record["marker_size"]),
                       dictionary=record["dictionary"], legacy=bool(record.get("legacy", False)),
                       border=float(record["border"]))
    raise TargetError(f"targets: unknown type {kind!r}; known: {', '.join(TARGET_TYPES)}")
