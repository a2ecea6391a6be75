"""A spec's cameras: one ``[camera]`` of any registry model, or a rig of ``[[cameras]]``.

``[camera]``: ``model`` (a registry name, render/cameras: ``omnidir`` when left out, so every
spec written before models were chosen keeps its meaning), ``width``, ``height`` and the
model's parameters by name (``fu``, ``fv``, ``xi`` ... for omnidir; ``fx``, ``fy``, ``cx``,
``cy``, ``k1`` .. ``k4`` for kb4; see each model's PARAMETER_NAMES). A one-camera spec's views
are that camera's poses and its dataset keeps the one-camera layout (``images/``, ``exr/``,
``frames/``).

``[[cameras]]``: a rig. Each entry is a camera table as above plus ``name`` (its folder in the
dataset: ``cam0`` ... by default; letters, digits, ``_`` and ``-``, at most
:data:`MAX_NAME_CHARS`, unique, not a name the dataset folder uses itself) and its pose in the
rig, either ``T_rig_cam`` (4 x 4 rows, a rigid transform: X_rig = T_rig_cam X_cam, metres,
OpenCV camera frame) or ``position`` (metres) and ``rotation_deg`` (XYZ Euler degrees, as a
target's), identity when left out. The spec's views are then the rig's poses T_world_rig (a
camera's pose is T_world_rig T_rig_cam); random views (``around_target``) are drawn for the
first camera, which must see the board, and its pose in the rig sets the rig's. At most
:data:`MAX_RIG_CAMERAS` cameras.

**Time** (each camera table, ``[camera]`` or a ``[[cameras]]`` entry; seconds):

* ``time_offset`` (default 0, |value| <= :data:`MAX_TIME_OFFSET_S`): Kalibr's
  ``timeshift_cam_imu`` with its sign, t_imu = t_cam + time_offset (basalt's
  ``cam_time_offset_ns`` / 1e9 too). The frame stamped ``timestamp_ns`` (the camera's clock:
  the trajectory's stamps) shows the world at IMU/world time timestamp + time_offset.
* ``exposure`` (default 0: an instant; at most :data:`MAX_EXPOSURE_S`): every row is exposed
  for ``exposure``, centred on the row's time (motion blur). The truth is the mid-exposure
  pose.
* ``shutter``: ``"global"`` (default: every row at the frame's time) or ``"rolling"`` with
  ``line_delay`` (s a row, in (0, :data:`MAX_LINE_DELAY_S`]): row r's time is t_frame +
  r line_delay, t_frame = row 0's time, as Kalibr's rolling-shutter camera
  (aslam_cameras' RollingShutter.hpp: temporalOffset(k) = lineDelay * k[1], k the keypoint,
  added to the frame's stamp) and OpenVINS assume.

Times become integer nanoseconds (render/spline.py): time_offset and line_delay rounded to the
ns, exposure to an even number of ns (its half is a whole ns). Anything but the defaults needs
a trajectory with ``interpolation = "bspline"`` (:func:`check_timing`); the spline spans the
first to the last frame, and rows or exposures beyond it see the pose held at its end.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from omnisynth.core.reporting import shown
from omnisynth.render.cameras import MODELS, CameraModelBase, CameraParameterError
from omnisynth.render.spec_fields import (
    SpecError,
    euler_pose_field,
    number_field,
    rigid_transform_field,
)
from omnisynth.render.spec_lens import LENS_KEY, parse_lens
from omnisynth.render.spec_types import CameraTiming, RigCamera

DEFAULT_MODEL = "omnidir"
MAX_RIG_CAMERAS = 16
"""Most cameras a rig may have: surround rigs have 4 to 8; 16 leaves room for any real one."""
MAX_NAME_CHARS = 32
_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
RESERVED_NAMES = frozenset({"images", "exr", "frames", "report", "motion", "export", "rig"})
"""Folder names a dataset uses itself (a camera named so would mix its files with them)."""


MAX_TIME_OFFSET_S = 1.0
"""Largest |time_offset|: camera-IMU offsets are milliseconds; a second is already a wrong
clock rather than an offset."""
MAX_EXPOSURE_S = 0.1
MAX_LINE_DELAY_S = 1e-4
"""Longest line delay (s a row): sensors read a row in 5 to 60 us; 100 us also bounds the pose
table's step (render/scene.py: pose_table)."""
SHUTTERS = ("global", "rolling")
TIMING_KEYS = ("time_offset", "exposure", "shutter", "line_delay")
"""A camera table's time fields (module docstring)."""


def parse_timing(table: Mapping[str, Any], where: str = "camera") -> CameraTiming:
    """A camera table's time fields -> CameraTiming (defaults: global, instant, offset 0);
    SpecError naming ``where.<field>`` and its range otherwise."""
    offset = number_field(table.get("time_offset", 0.0), f"{where}.time_offset",
                          -MAX_TIME_OFFSET_S, MAX_TIME_OFFSET_S)
    exposure = number_field(table.get("exposure", 0.0), f"{where}.exposure", 0.0,
                            MAX_EXPOSURE_S)
    shutter = table.get("shutter", "global")
    if shutter not in SHUTTERS:
        raise SpecError(f"{where}.shutter: must be one of {', '.join(SHUTTERS)}, got "
                        f"{shown(shutter)}")
    if shutter == "global":
        if "line_delay" in table:
            raise SpecError(f'{where}.line_delay: only with shutter = "rolling"')
        delay = 0.0
    else:
        if "line_delay" not in table:
            raise SpecError(f'{where}.line_delay: required with shutter = "rolling" (s a row, '
                            f"in (0, {MAX_LINE_DELAY_S:g}])")
        delay = number_field(table["line_delay"], f"{where}.line_delay", 0.0, MAX_LINE_DELAY_S,
                             lo_open=True)
        if round(delay * 1e9) < 1:
            raise SpecError(f"{where}.line_delay: must be at least 1 ns (in (0, "
                            f"{MAX_LINE_DELAY_S:g}] s), got {delay!r}")
    return CameraTiming(time_offset=round(offset * 1e9) / 1e9,
                        exposure=2 * round(exposure * 0.5e9) / 1e9, shutter=shutter,
                        line_delay=round(delay * 1e9) / 1e9)


def check_timing(members: tuple[RigCamera, ...], views: Any) -> None:
    """SpecError unless every camera with a non-default timing has a bspline trajectory (a
    pose at every instant; render/scene.py holds the pose at the spline's ends for rows and
    exposures beyond them)."""
    from omnisynth.render.spec_types import TrajectoryViews

    for k, member in enumerate(members):
        if member.timing.trivial:
            continue
        where = f"cameras[{k}]" if member.name else "camera"
        if not isinstance(views, TrajectoryViews) or views.spline is None:
            raise SpecError(f"{where}: time_offset, exposure and a rolling shutter need views.mode "
                            '= "trajectory" with interpolation = "bspline" (a pose at every '
                            "instant)")


def parse_camera(table: Any, where: str = "camera", extra: tuple[str, ...] = ()
                 ) -> CameraModelBase:
    """One camera table -> the registry model's camera; SpecError naming ``where.<field>``.
    ``extra``: keys the caller reads itself (a rig camera's name and pose), ignored here."""
    if not isinstance(table, Mapping):
        raise SpecError(f"{where}: expected a table of camera parameters, got "
                        f"{type(table).__name__}")
    model = table.get("model", DEFAULT_MODEL)
    if not isinstance(model, str) or model not in MODELS:
        raise SpecError(f"{where}.model: must be one of {', '.join(MODELS)}, got {shown(model)}")
    fields = {k: v for k, v in table.items() if k != "model" and k not in extra}
    try:
        return MODELS[model].from_dict(fields, where=where)
    except CameraParameterError as err:
        raise SpecError(str(err).replace("camera.", f"{where}.", 1)
                        if where != "camera" else str(err)) from None


def parse_rig(raw: Any) -> tuple[RigCamera, ...]:
    """A spec's ``[[cameras]]`` array -> the rig's cameras (module docstring)."""
    if not isinstance(raw, list) or not raw:
        raise SpecError("cameras: must be a non-empty array of tables ([[cameras]])")
    if len(raw) > MAX_RIG_CAMERAS:
        raise SpecError(f"cameras: a rig may have at most {MAX_RIG_CAMERAS} cameras, got "
                        f"{len(raw)}")
    out: list[RigCamera] = []
    for k, item in enumerate(raw):
        where = f"cameras[{k}]"
        if not isinstance(item, Mapping):
            raise SpecError(f"{where}: expected a table, got {type(item).__name__}")
        name = item.get("name", f"cam{k}")
        if (not isinstance(name, str) or not _NAME.match(name) or len(name) > MAX_NAME_CHARS
                or name in RESERVED_NAMES):
            raise SpecError(f"{where}.name: must be 1 to {MAX_NAME_CHARS} letters, digits, '_' "
                            f"or '-' and not one of {', '.join(sorted(RESERVED_NAMES))}, got "
                            f"{shown(name)}")
        if any(c.name == name for c in out):
            raise SpecError(f"{where}.name: {name!r} is already the name of another camera")
        camera = parse_camera(item, where, extra=("name", "T_rig_cam", "position",
                                                  "rotation_deg", *TIMING_KEYS, LENS_KEY))
        out.append(RigCamera(name=name, camera=camera, T_rig_cam=_pose(item, where),
                             timing=parse_timing(item, where), lens=parse_lens(item, where)))
    return tuple(out)


def _pose(item: Mapping[str, Any], where: str) -> np.ndarray:
    """T_rig_cam from ``T_rig_cam`` or ``position`` / ``rotation_deg`` (identity if neither)."""
    if "T_rig_cam" in item and ("position" in item or "rotation_deg" in item):
        raise SpecError(f"{where}: give the pose as T_rig_cam or as position and rotation_deg, "
                        "not both")
    if "T_rig_cam" not in item:
        return euler_pose_field(item.get("position", [0, 0, 0]),
                                item.get("rotation_deg", [0, 0, 0]), where)
    return rigid_transform_field(item["T_rig_cam"], f"{where}.T_rig_cam")
