"""Fixtures of the export tests: a small rendered rig (issue 22)."""

from __future__ import annotations

from pathlib import Path

import pytest

RIG_SPEC = """
name = "tiny-rig-sequence"
seed = 5
[[cameras]]
width = 64
height = 48
fu = 87.0
fv = 87.0
xi = 2.9
u0 = 31.5
v0 = 23.5
[[cameras]]
name = "side"
width = 64
height = 48
fu = 80.5
fv = 80.25
xi = 2.7
u0 = 32.1
v0 = 23.9
k1 = -1e-05
position = [0.0731, -0.0042, 0.0113]
rotation_deg = [3.3, -21.7, 1.9]
[[cameras]]
name = "small"
width = 48
height = 40
fu = 60.0
fv = 60.0
xi = 2.5
u0 = 23.5
v0 = 19.5
position = [-0.051, 0.0, 0.0]
rotation_deg = [0.0, 17.0, 0.0]
[render]
spp = 1
[[targets]]
id = "aprilgrid"
type = "aprilgrid"
tag_cols = 3
tag_rows = 3
tag_size = 0.05
tag_spacing = 0.3
rotation_deg = [180.0, 0.0, 0.0]
[views]
mode = "trajectory"
rate_hz = 10.0
[[views.waypoints]]
time = 0.0
origin = [0.05, 0.05, -0.6]
target = [0.1, 0.1, 0.0]
[[views.waypoints]]
time = 0.2
origin = [0.15, 0.08, -0.65]
target = [0.1, 0.1, 0.0]
"""
"""A three-camera rig on a 0.2 s trajectory at 10 Hz (3 poses, 9 frames): a rotated camera
with a digit-rich pose and a 1e-05 distortion (a float YAML 1.1 reads as a string unless it
is written with a dot), and one of another size; tiny (64x48, spp 1) as the machine is shared."""


@pytest.fixture(scope="session")
def rig_dataset(tmp_path_factory, mitsuba_llvm):
    """The rig rendered by the dataset writer (omnisynth render)."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec

    folder = tmp_path_factory.mktemp("rig")
    (folder / "rig.toml").write_text(RIG_SPEC)
    write_dataset(load_spec(folder / "rig.toml"), folder / "ds")
    return folder / "ds"


IMU_TABLE = """
[imu]
rate_hz = 200.0
position = [0.012, -0.034, 0.005]
rotation_deg = [90.0, 0.0, -90.0]
accelerometer_noise_density = 2.0e-3
accelerometer_random_walk = 3.0e-3
gyroscope_noise_density = 1.6968e-4
gyroscope_random_walk = 1.9393e-5
accel_bias = [0.02, -0.01, 0.03]
gyro_bias = [0.001, 0.002, -0.003]
"""
"""An IMU (EuRoC's ADIS16448 noise values, a lever arm and a turn about two axes)."""


def write_imu_rig(folder: Path) -> Path:
    """RIG_SPEC as a C2 sequence (interpolation = "bspline") with IMU_TABLE on the rig, written
    by the dataset writer into ``folder/ds`` (the spec beside it); returns the dataset."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec

    spec = RIG_SPEC.replace('rate_hz = 10.0\n', 'rate_hz = 10.0\ninterpolation = "bspline"\n')
    (folder / "rig.toml").write_text(spec + IMU_TABLE)
    write_dataset(load_spec(folder / "rig.toml"), folder / "ds")
    return folder / "ds"


@pytest.fixture(scope="session")
def imu_rig_dataset(tmp_path_factory, mitsuba_llvm):
    """The rig with an IMU (:func:`write_imu_rig`)."""
    return write_imu_rig(tmp_path_factory.mktemp("imu_rig"))


@pytest.fixture(scope="session")
def imu_pinhole_dataset(tmp_path_factory, mitsuba_llvm):
    """tests/render/test_spec_imu.py's one-camera IMU sequence with a pinhole camera (xi = 0,
    radtan): the camera model OpenVINS reads."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    data = imu_data()
    data["camera"].update(fu=45.0, fv=45.0, xi=0.0, k1=-0.01)
    out = tmp_path_factory.mktemp("imu_pinhole") / "ds"
    write_dataset(parse_spec(data), out)
    return out
