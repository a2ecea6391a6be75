"""The spec's ``[imu]`` table (render/spec_imu.py): fields, defaults, the IMU's pose in the rig,
and every bad value refused with one line naming the field and its range.
:func:`imu_data` is the small spline sequence with an IMU that other tests render."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from omnisynth.render.imu import MAX_BIAS, MAX_NOISE, MAX_RATE_HZ
from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_fields import SpecError, rotation_xyz
from omnisynth.render.spec_imu import DEFAULT_RATE_HZ, MAX_GRAVITY, NOISE_FIELDS
from omnisynth.render.spec_types import IMU_DEFAULT_GRAVITY

CAMERA = {"width": 64, "height": 48, "fu": 87.0, "fv": 87.0, "xi": 2.9, "u0": 31.5, "v0": 23.5}
"""A 64 x 48 omnidir camera (the shipped ORIFL190's field of view on a tiny sensor)."""


def imu_data(imu: dict | None = None, frames: int = 3, interpolation: str = "bspline",
             rig: list[dict] | None = None) -> dict:
    """A spec (as parse_spec takes it) of ``frames`` frames at 10 Hz along waypoints that
    move and turn in front of a board 0.7 m away, with ``imu`` as its [imu] table (default:
    200 Hz, a lever arm, every noise value set); ``rig``: [[cameras]] instead of [camera]."""
    span = (frames - 1) / 10.0
    waypoints = [{"time": span * k / 2, "origin": [0.06 * k, 0.02 * (k % 2), -0.7 + 0.03 * k],
                  "target": [0.02 * k, 0.0, 0.0]} for k in range(3)]
    data = {"name": "tiny-imu", "seed": 5, "render": {"spp": 1},
            "targets": [{"id": "board", "inner_corners": [6, 5], "square_size": 0.05}],
            "views": {"mode": "trajectory", "rate_hz": 10.0, "interpolation": interpolation,
                      "waypoints": waypoints},
            "imu": copy.deepcopy(imu if imu is not None else {
                "rate_hz": 200.0, "position": [0.01, -0.02, 0.03],
                "rotation_deg": [0.0, 90.0, 0.0],
                "accelerometer_noise_density": 2e-3, "accelerometer_random_walk": 3e-3,
                "gyroscope_noise_density": 1.7e-4, "gyroscope_random_walk": 2e-5,
                "accel_bias": [0.1, -0.2, 0.05], "gyro_bias": [0.01, 0.0, -0.02]})}
    if rig is None:
        data["camera"] = dict(CAMERA)
    else:
        data["cameras"] = copy.deepcopy(rig)
    return data


def test_the_fields_are_read_with_their_units():
    spec = parse_spec(imu_data())
    imu = spec.imu
    assert imu.rate_hz == 200.0
    assert np.allclose(imu.T_rig_imu[:3, 3], [0.01, -0.02, 0.03])
    assert np.allclose(imu.T_rig_imu[:3, :3], rotation_xyz(np.array([0.0, 90.0, 0.0])))
    assert imu.accelerometer_noise_density == 2e-3 and imu.gyroscope_random_walk == 2e-5
    assert imu.accelerometer_random_walk == 3e-3 and imu.gyroscope_noise_density == 1.7e-4
    assert imu.accel_bias == (0.1, -0.2, 0.05) and imu.gyro_bias == (0.01, 0.0, -0.02)


def test_the_defaults_are_a_noise_free_200_hz_imu_at_the_rig_origin_under_y_down_gravity():
    imu = parse_spec(imu_data({})).imu
    assert imu.rate_hz == DEFAULT_RATE_HZ == 200.0
    assert np.array_equal(imu.T_rig_imu, np.eye(4))
    assert imu.gravity == IMU_DEFAULT_GRAVITY == (0.0, 9.80665, 0.0)  # y points down
    assert all(getattr(imu, name) == 0.0 for name in NOISE_FIELDS)
    assert imu.accel_bias == imu.gyro_bias == (0.0, 0.0, 0.0)


def test_a_given_t_rig_imu_is_taken_as_given():
    pose = np.eye(4)
    pose[:3, :3] = rotation_xyz(np.array([10.0, -20.0, 30.0]))
    pose[:3, 3] = [0.1, 0.2, -0.3]
    imu = parse_spec(imu_data({"T_rig_imu": pose.tolist(), "gravity": [0, 0, -9.81]})).imu
    assert np.array_equal(imu.T_rig_imu, pose) and imu.gravity == (0.0, 0.0, -9.81)


def test_a_spec_without_imu_has_none():
    data = imu_data()
    del data["imu"]
    assert parse_spec(data).imu is None


BAD = [
    ({"rate_hz": 0}, f"imu.rate_hz: must be a number in (0.0, {MAX_RATE_HZ}]"),
    ({"rate_hz": MAX_RATE_HZ * 2}, "imu.rate_hz: must be a number in"),
    ({"rate_hz": "fast"}, "imu.rate_hz: must be a number in"),
    ({"accelerometer_noise_density": -1e-3},
     f"imu.accelerometer_noise_density: must be a number in [0.0, {MAX_NOISE}]"),
    ({"accelerometer_random_walk": MAX_NOISE * 2}, "imu.accelerometer_random_walk: must be"),
    ({"gyroscope_noise_density": True}, "imu.gyroscope_noise_density: must be a number"),
    ({"gyroscope_random_walk": float("nan")}, "imu.gyroscope_random_walk: must be a number"),
    ({"accel_bias": [0, 0]}, "imu.accel_bias: must be a list of 3 numbers"),
    ({"accel_bias": [0, 0, 2 * MAX_BIAS]},
     f"imu.accel_bias: each component must be within +-{MAX_BIAS:g} m/s^2"),
    ({"gyro_bias": [2 * MAX_BIAS, 0, 0]}, "imu.gyro_bias: each component must be within"),
    ({"gravity": [0, 2 * MAX_GRAVITY, 0]},
     f"imu.gravity: each component must be within +-{MAX_GRAVITY:g} m/s^2"),
    ({"gravity": "down"}, "imu.gravity: must be a list of 3 numbers"),
    ({"position": [0, 0]}, "imu.position: must be a list of 3 numbers"),
    ({"rotation_deg": [0, "x", 0]}, "imu.rotation_deg[1]: must be a number"),
    ({"T_rig_imu": [[1, 0, 0, 0]]}, "imu.T_rig_imu: must be 4 rows of 4 numbers"),
    ({"T_rig_imu": (2 * np.eye(4)).tolist()}, "imu.T_rig_imu: must be a rigid transform"),
    ({"T_rig_imu": np.diag([1.0, 1.0, -1.0, 1.0]).tolist()}, "det -1 (a reflection)"),
    ({"T_rig_imu": np.eye(4).tolist(), "position": [0, 0, 0]},
     "imu: give the IMU's pose as T_rig_imu or as position and rotation_deg, not both"),
    ({"rate": 200}, "imu: unknown key(s) 'rate'"),
]


@pytest.mark.parametrize(("table", "message"), BAD, ids=[m[:40] for _, m in BAD])
def test_a_bad_field_is_one_line_naming_it(table, message):
    with pytest.raises(SpecError) as err:
        parse_spec(imu_data(table))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_an_imu_needs_a_bspline_trajectory():
    with pytest.raises(SpecError, match='imu: needs .views. mode = "trajectory" with '
                                        'interpolation = "bspline".*catmull-rom'):
        parse_spec(imu_data(interpolation="catmull-rom"))
    data = imu_data()
    data["views"] = {"mode": "list", "frames": [{"origin": [0, 0, -0.7], "target": [0, 0, 0]}]}
    with pytest.raises(SpecError, match="imu: needs .*got no trajectory"):
        parse_spec(data)


def test_an_imu_needs_two_frames():
    data = imu_data()
    data["views"]["rate_hz"] = 0.5  # the waypoints span 0.2 s: one frame
    with pytest.raises(SpecError,
                       match=r"imu: needs a sequence of at least 2 frames \(.*\), got 1"):
        parse_spec(data)


def test_a_rig_camera_may_not_take_the_imu_folder_name():
    camera = {**CAMERA, "name": "imu0"}
    with pytest.raises(SpecError, match="cameras.name: 'imu0' is the IMU's folder"):
        parse_spec(imu_data(rig=[camera]))
    assert parse_spec(imu_data(rig=[{**CAMERA, "name": "left"}])).imu is not None
