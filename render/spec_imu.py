"""The spec's ``[imu]`` table: an IMU on the rig, simulated along the sequence's C2 spline.

Fields (all but ``rate_hz`` optional; each checked, one line naming it and its range):

- ``rate_hz``: samples a second, (0, render.imu.MAX_RATE_HZ]; default 200 (EuRoC's ADIS16448).
- The IMU's pose in the rig, X_rig = T_rig_imu X_imu (metres; the rig is the one camera of a
  one-camera spec, whose rig frame is its camera's, OpenCV axes): ``T_rig_imu`` (4 rows of 4
  numbers, rigid) or ``position`` (m) and ``rotation_deg`` (XYZ Euler degrees, as a camera's
  in a rig); identity when neither is given.
- ``gravity``: the gravitational acceleration in WORLD coordinates, m/s^2, each component
  within +-MAX_GRAVITY. The default is (0, 9.80665, 0) because omnisynth's worlds have y
  pointing DOWN (its rooms: ceiling at y = -1.5, floor at y = +1.5), so an IMU at rest reads
  +9.80665 m/s^2 along its up axis (-y of the world). A world with z up needs (0, 0, -9.80665).
- Kalibr's noise model in Kalibr's continuous-time units (its imu.yaml's names),
  each in [0, render.imu.MAX_NOISE], 0 by default (a noise-free IMU):
  ``accelerometer_noise_density`` m/s^2/sqrt(Hz), ``accelerometer_random_walk``
  m/s^3/sqrt(Hz), ``gyroscope_noise_density`` rad/s/sqrt(Hz), ``gyroscope_random_walk``
  rad/s^2/sqrt(Hz); render/imu.py discretises them at 1 / rate_hz as Kalibr's IMU noise
  model page does.
- ``accel_bias`` (m/s^2) and ``gyro_bias`` (rad/s): the biases at the first sample, each
  component within +-render.imu.MAX_BIAS; zero by default.

An IMU needs a sequence whose acceleration is continuous: ``[views] mode = "trajectory"`` with
``interpolation = "bspline"`` (render/spline.py), and at least 2 frames (its samples span the
frames). A rig camera may not be named ``imu0``: that is the IMU's folder in the dataset.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from omnisynth.core.reporting import shown
from omnisynth.render.imu import MAX_BIAS, MAX_NOISE, MAX_RATE_HZ, MAX_SAMPLES
from omnisynth.render.spec_fields import (
    SpecError,
    euler_pose_field,
    number_field,
    rigid_transform_field,
    take_table,
    vector_field,
)
from omnisynth.render.spec_types import (
    IMU_DEFAULT_GRAVITY,
    ImuSettings,
    RigCamera,
    TrajectoryViews,
)

IMU_FOLDER = "imu0"
"""The IMU's folder in a dataset (EuRoC's name for its first IMU)."""
DEFAULT_RATE_HZ = 200.0
MAX_GRAVITY = 1e3
"""Largest gravity component accepted, m/s^2 (100 g: beyond any body a camera is flown on)."""
NOISE_FIELDS = {"accelerometer_noise_density": "m/s^2/sqrt(Hz)",
                "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
                "gyroscope_noise_density": "rad/s/sqrt(Hz)",
                "gyroscope_random_walk": "rad/s^2/sqrt(Hz)"}
"""Kalibr's four noise values and their continuous-time units."""


def _pose(t: Mapping[str, Any]) -> np.ndarray:
    """T_rig_imu from ``T_rig_imu`` or ``position`` / ``rotation_deg`` (identity if neither)."""
    if t["T_rig_imu"] is not None and (t["position"] is not None
                                       or t["rotation_deg"] is not None):
        raise SpecError("imu: give the IMU's pose as T_rig_imu or as position and rotation_deg, "
                        "not both")
    if t["T_rig_imu"] is None:
        return euler_pose_field([0, 0, 0] if t["position"] is None else t["position"],
                                [0, 0, 0] if t["rotation_deg"] is None else t["rotation_deg"],
                                "imu")
    return rigid_transform_field(t["T_rig_imu"], "imu.T_rig_imu")


def _bounded_vector(value: Any, where: str, limit: float, unit: str) -> tuple[float, ...]:
    """3 numbers each within +-limit (``unit`` shown in the error)."""
    v = vector_field(value, where, 3)
    if np.abs(v).max() > limit:
        raise SpecError(f"{where}: each component must be within +-{limit:g} {unit}, got "
                        f"{shown(value)}")
    return tuple(float(x) for x in v)


def parse_imu(table: Any, views: Any, rig: tuple[RigCamera, ...] | None) -> ImuSettings:
    """The ``[imu]`` table (module docstring) of a spec whose views are ``views`` and whose
    rig's cameras are ``rig`` (None: one camera). SpecError naming the field otherwise."""
    t = take_table(table, "imu", {"rate_hz": DEFAULT_RATE_HZ, "T_rig_imu": None,
                                  "position": None, "rotation_deg": None,
                                  "gravity": list(IMU_DEFAULT_GRAVITY),
                                  **dict.fromkeys(NOISE_FIELDS, 0.0),
                                  "accel_bias": [0.0, 0.0, 0.0], "gyro_bias": [0.0, 0.0, 0.0]})
    if not isinstance(views, TrajectoryViews) or views.interpolation != "bspline":
        got = ("views.interpolation = " + repr(views.interpolation)
               if isinstance(views, TrajectoryViews) else "no trajectory")
        raise SpecError('imu: needs [views] mode = "trajectory" with interpolation = "bspline" '
                        f"(a C2 trajectory an IMU can be derived from), got {got}")
    if len(views.timestamps_ns) < 2:
        raise SpecError(f"imu: needs a sequence of at least 2 frames (its samples span them), "
                        f"got {len(views.timestamps_ns)}")
    if rig is not None and any(m.name == IMU_FOLDER for m in rig):
        raise SpecError(f"cameras.name: {IMU_FOLDER!r} is the IMU's folder in the dataset; "
                        "name the camera otherwise")
    rate = number_field(t["rate_hz"], "imu.rate_hz", 0.0, MAX_RATE_HZ, lo_open=True)
    span_s = (views.timestamps_ns[-1] - views.timestamps_ns[0]) / 1e9
    if span_s * rate + 1 > MAX_SAMPLES:
        raise SpecError(f"imu.rate_hz: {rate:g} Hz over the sequence's {span_s:g} s is more "
                        f"than {MAX_SAMPLES} samples")
    noise = {name: number_field(t[name], f"imu.{name}", 0.0, MAX_NOISE)
             for name in NOISE_FIELDS}
    gravity = _bounded_vector(t["gravity"], "imu.gravity", MAX_GRAVITY, "m/s^2")
    return ImuSettings(
        rate_hz=rate, T_rig_imu=_pose(t), gravity=gravity, **noise,
        accel_bias=_bounded_vector(t["accel_bias"], "imu.accel_bias", MAX_BIAS, "m/s^2"),
        gyro_bias=_bounded_vector(t["gyro_bias"], "imu.gyro_bias", MAX_BIAS, "rad/s"))
