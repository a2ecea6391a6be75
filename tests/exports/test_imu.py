"""A dataset's IMU in the exports (omnisynth/exports/imu.py): EuRoC's imu0 and ground truth,
Kalibr's imu.yaml and camchain-imucam, OpenVINS's two chain files, basalt's calibration.json
and the ROS bag's /imu0, each read back (fields, units, frames, stamps)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from omnisynth.commands import main
from omnisynth.exports.euroc import read_euroc_cameras
from omnisynth.exports.imu import NOISE_NAMES, read_imucam
from omnisynth.exports.timing import DEFAULT_START_NS

NOISE = {"accelerometer_noise_density": 2.0e-3, "accelerometer_random_walk": 3.0e-3,
         "gyroscope_noise_density": 1.6968e-4, "gyroscope_random_walk": 1.9393e-5}
"""tests/exports/conftest.py's IMU_TABLE; the one-camera dataset's are test_spec_imu's."""


def export(dataset, fmt: str, out) -> None:
    assert main(["export", str(dataset), "--format", fmt, "--out", str(out)]) == 0


def _record(dataset) -> dict:
    return json.loads((dataset / "dataset.json").read_text())


def _csv(path) -> tuple[np.ndarray, np.ndarray]:
    stamps = np.loadtxt(path, delimiter=",", comments="#", usecols=0, dtype=np.int64)
    return stamps, np.loadtxt(path, delimiter=",", comments="#")[:, 1:]


def _rig_poses(record: dict) -> list[np.ndarray]:
    return [np.array(c["T_rig_cam"]) for c in record["rig"]["cameras"]]


@pytest.fixture(scope="module")
def euroc(imu_rig_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("euroc") / "out"
    export(imu_rig_dataset, "euroc", out)
    return out


def test_euroc_imu0_holds_the_measured_samples_on_the_frames_clock(imu_rig_dataset, euroc):
    stamps, values = _csv(euroc / "mav0/imu0/data.csv")
    own_t, own = _csv(imu_rig_dataset / "imu0/data.csv")
    assert np.array_equal(stamps, own_t + DEFAULT_START_NS)  # the sequence starts at 0 s
    assert np.array_equal(values, own) and len(stamps) == 41  # 0.2 s at 200 Hz, every digit
    assert (euroc / "mav0/imu0/data.csv").read_text().startswith(
        "#timestamp [ns],w_RS_S_x [rad s^-1]")
    images = sorted(int(p.stem) for p in (euroc / "mav0/cam0/data").glob("*.png"))
    assert images[0] == stamps[0] and images[-1] == stamps[-1]  # one clock, one span
    sensor = yaml.safe_load((euroc / "mav0/imu0/sensor.yaml").read_text())
    assert sensor["sensor_type"] == "imu" and sensor["rate_hz"] == 200.0
    assert sensor["T_BS"]["data"] == np.eye(4).ravel().tolist()
    assert {k: sensor[k] for k in NOISE} == NOISE


def test_euroc_cameras_are_posed_in_the_imu_frame(imu_rig_dataset, euroc):
    record = _record(imu_rig_dataset)
    t_rig_imu = np.array(record["imu"]["T_rig_imu"])
    for camera, t_rig_cam in zip(read_euroc_cameras(euroc), _rig_poses(record), strict=True):
        np.testing.assert_allclose(camera.T_BS, np.linalg.inv(t_rig_imu) @ t_rig_cam,
                                   atol=1e-15)


def test_euroc_ground_truth_is_the_imus_state_with_velocity_and_biases(imu_rig_dataset,
                                                                       euroc):
    stamps, gt = _csv(euroc / "mav0/state_groundtruth_estimate0/data.csv")
    own_t, truth = _csv(imu_rig_dataset / "imu0/truth.csv")
    assert np.array_equal(stamps, own_t + DEFAULT_START_NS) and gt.shape == (41, 16)
    np.testing.assert_array_equal(gt[:, 0:3], truth[:, 6:9])  # p
    np.testing.assert_array_equal(gt[:, 3:7], truth[:, 9:13])  # q w x y z
    np.testing.assert_array_equal(gt[:, 7:10], truth[:, 13:16])  # v: no longer 0
    np.testing.assert_array_equal(gt[:, 10:16], truth[:, 16:22])  # b_w, b_a
    assert np.linalg.norm(gt[:, 7:10], axis=1).min() > 0.1  # the rig moves
    # the biases start at the spec's and walk (random walk 3e-3 m/s^3/sqrt(Hz))
    np.testing.assert_array_equal(gt[0, 10:16], [0.001, 0.002, -0.003, 0.02, -0.01, 0.03])
    assert not np.array_equal(gt[-1, 13:16], gt[0, 13:16])


def test_kalibr_imu_yaml_and_camchain_imucam(imu_rig_dataset, tmp_path):
    export(imu_rig_dataset, "kalibr", tmp_path / "k")
    imu = yaml.safe_load((tmp_path / "k/imu.yaml").read_text())
    assert imu == {"rostopic": "/imu0", "update_rate": 200.0, **NOISE}
    text = (tmp_path / "k/camchain-imucam-truth.yaml").read_text()
    chain = yaml.safe_load(text)
    record = _record(imu_rig_dataset)
    t_rig_imu = np.array(record["imu"]["T_rig_imu"])
    poses = read_imucam(text)
    for k, t_rig_cam in enumerate(_rig_poses(record)):
        entry = chain[f"cam{k}"]
        assert isinstance(entry["timeshift_cam_imu"], float) and entry["timeshift_cam_imu"] == 0
        # X_cam = T_cam_imu X_imu: a point at the IMU's origin lands where the rig puts it
        expected = np.linalg.inv(t_rig_cam) @ t_rig_imu
        np.testing.assert_allclose(poses[f"cam{k}"], expected, atol=1e-15)
    truth = yaml.safe_load((tmp_path / "k/camchain-truth.yaml").read_text())
    assert {k: {f: v for f, v in e.items() if f not in ("T_cam_imu", "timeshift_cam_imu")}
            for k, e in chain.items()} == truth  # the cameras themselves unchanged
    readme = (tmp_path / "k/README.txt").read_text()
    assert "kalibr_calibrate_imu_camera" in readme
    assert "no kalibr_imucam_chain.yaml for OpenVINS: cam0 is omni-radtan" in readme
    assert not (tmp_path / "k/kalibr_imucam_chain.yaml").exists()


def test_openvins_chains_of_a_pinhole_camera(imu_pinhole_dataset, tmp_path):
    export(imu_pinhole_dataset, "kalibr", tmp_path / "k")
    imu_text = (tmp_path / "k/kalibr_imu_chain.yaml").read_text()
    assert imu_text.startswith("%YAML:1.0\n")  # OpenCV's FileStorage needs the header
    imu0 = yaml.safe_load(imu_text.removeprefix("%YAML:1.0\n"))["imu0"]
    assert {k: imu0[k] for k in NOISE_NAMES} == {
        "accelerometer_noise_density": 2e-3, "accelerometer_random_walk": 3e-3,
        "gyroscope_noise_density": 1.7e-4, "gyroscope_random_walk": 2e-5}
    assert imu0["update_rate"] == 200.0 and imu0["model"] == "kalibr"
    assert imu0["Tw"] == imu0["Ta"] == np.eye(3).tolist() and imu0["Tg"] == [[0.0] * 3] * 3
    text = (tmp_path / "k/kalibr_imucam_chain.yaml").read_text()
    cam0 = yaml.safe_load(text.removeprefix("%YAML:1.0\n"))["cam0"]
    t_rig_imu = np.array(_record(imu_pinhole_dataset)["imu"]["T_rig_imu"])
    np.testing.assert_allclose(cam0["T_imu_cam"], np.linalg.inv(t_rig_imu), atol=1e-15)
    assert cam0["camera_model"] == "pinhole" and cam0["distortion_model"] == "radtan"
    assert cam0["intrinsics"] == [45.0, 45.0, 31.5, 23.5] and len(cam0["distortion_coeffs"]) == 4
    assert cam0["timeshift_cam_imu"] == 0.0 and cam0["resolution"] == [64, 48]


def test_basalt_calibration_has_t_imu_cam_and_the_continuous_time_noise(imu_rig_dataset,
                                                                         tmp_path):
    from omnisynth.validate.models.camera_files import read_camera_file

    export(imu_rig_dataset, "basalt", tmp_path / "b")
    path = tmp_path / "b/calibration-truth.json"
    root = json.loads(path.read_text())["value0"]
    assert root["imu_update_rate"] == 200.0
    assert root["accel_noise_std"] == [2e-3] * 3 and root["gyro_noise_std"] == [1.6968e-4] * 3
    assert root["accel_bias_std"] == [3e-3] * 3 and root["gyro_bias_std"] == [1.9393e-5] * 3
    record = _record(imu_rig_dataset)
    t_rig_imu = np.array(record["imu"]["T_rig_imu"])
    parsed = read_camera_file(path)
    for named, t_rig_cam in zip(parsed.cameras.values(), _rig_poses(record), strict=True):
        np.testing.assert_allclose(named.pose, np.linalg.inv(t_rig_imu) @ t_rig_cam,
                                   atol=1e-12)  # basalt's quaternion form: 1e-16 rounding


def test_the_bag_has_imu0_beside_the_cameras(imu_rig_dataset, tmp_path):
    from rosbags.rosbag1 import Reader

    from omnisynth.exports.rosbag import typestore

    export(imu_rig_dataset, "rosbag", tmp_path / "r")
    own_t, own = _csv(imu_rig_dataset / "imu0/data.csv")
    store = typestore()
    with Reader(tmp_path / "r/omnisynth.bag") as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/imu0"] == "sensor_msgs/msg/Imu" and "/cam0/image_raw" in topics
        imu = [(t, store.deserialize_ros1(raw, "sensor_msgs/msg/Imu"))
               for c, t, raw in reader.messages() if c.topic == "/imu0"]
    assert [t for t, _ in imu] == (own_t + DEFAULT_START_NS).tolist()
    for k, (t, msg) in enumerate(imu):
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert stamp == t and msg.header.frame_id == "imu0" and msg.header.seq == k
        v, a = msg.angular_velocity, msg.linear_acceleration
        assert [v.x, v.y, v.z, a.x, a.y, a.z] == own[k].tolist()
        assert msg.orientation_covariance[0] == -1.0  # no orientation estimate
        np.testing.assert_allclose(np.diag(msg.linear_acceleration_covariance.reshape(3, 3)),
                                   [2e-3**2 * 200.0] * 3, rtol=1e-12)
        np.testing.assert_allclose(np.diag(msg.angular_velocity_covariance.reshape(3, 3)),
                                   [1.6968e-4**2 * 200.0] * 3, rtol=1e-12)


def test_a_spline_sequence_without_imu_gives_its_velocity_to_the_ground_truth(tmp_path,
                                                                              mitsuba_llvm):
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_imu import imu_data

    data = imu_data()
    del data["imu"]
    write_dataset(parse_spec(data), tmp_path / "ds")
    export(tmp_path / "ds", "euroc", tmp_path / "e")
    _, gt = _csv(tmp_path / "e/mav0/state_groundtruth_estimate0/data.csv")
    frames = _record(tmp_path / "ds")["frames"]
    np.testing.assert_array_equal(gt[:, 7:10], [f["v_world_rig"] for f in frames])
    assert np.abs(gt[:, 7:10]).max() > 0.1 and not gt[:, 10:].any()  # moving; no IMU biases
    assert not (tmp_path / "e/mav0/imu0").exists()


def test_camchain_imucam_takes_each_cameras_time_offset_and_line_delay():
    from omnisynth.exports.imu import ExportImu, camchain_imucam, openvins_imucam_chain

    imu = ExportImu(rate_hz=200.0, T_rig_imu=np.eye(4), noise=dict(NOISE),
                    stamps=np.zeros(0, np.int64), gyro=np.zeros((0, 3)), accel=np.zeros((0, 3)),
                    truth=np.zeros((0, 22)))
    entry = {"camera_model": "pinhole", "distortion_model": "radtan", "intrinsics": [1, 1, 0, 0],
             "distortion_coeffs": [0, 0, 0, 0], "resolution": [8, 6], "rostopic": "/c"}
    chain = {"cam0": dict(entry), "cam1": dict(entry), "cam2": dict(entry)}
    timings = [{"time_offset": -0.004, "exposure": 0.0, "shutter": "rolling",
                "line_delay": 3e-5}, None, {"time_offset": 0.001, "shutter": "global"}]
    out = camchain_imucam(chain, imu, [np.eye(4)] * 3, timings)
    assert out["cam0"]["timeshift_cam_imu"] == -0.004 and out["cam0"]["line_delay"] == 3e-5
    assert out["cam1"]["timeshift_cam_imu"] == 0.0 and "line_delay" not in out["cam1"]
    assert out["cam2"]["timeshift_cam_imu"] == 0.001 and "line_delay" not in out["cam2"]
    text, _ = openvins_imucam_chain(out)
    ov = yaml.safe_load(text.removeprefix("%YAML:1.0\n"))
    assert ov["cam0"]["timeshift_cam_imu"] == -0.004 and ov["cam2"]["timeshift_cam_imu"] == 0.001
