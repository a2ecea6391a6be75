"""A dataset's IMU (``imu0/`` and dataset.json ``imu``: render/dataset_format.py) in the files
of the tools that read one, each checked against the reader's code:

* EuRoC ``mav0/imu0/data.csv`` (``#timestamp [ns],w_RS_S_x [rad s^-1] .. a_RS_S_z [m s^-2]``:
  gyroscope then accelerometer, the dataset's own columns) and ``mav0/imu0/sensor.yaml``
  (sensor_type imu, T_BS, rate_hz and EuRoC's noise names gyroscope_noise_density,
  gyroscope_random_walk, accelerometer_noise_density, accelerometer_random_walk: Kalibr's
  continuous-time values). With an IMU the EuRoC body frame is the IMU's, as in EuRoC (its
  imu0 T_BS is the identity): each camera's T_BS is T_imu_cam, and
  ``state_groundtruth_estimate0/data.csv`` is the IMU's state at every IMU sample: t, p, q
  (w, x, y, z), v, b_w, b_a, the column order of OpenVINS's EuRoC ground-truth reader
  (rpng/open_vins ``ov_core/src/utils/dataset_reader.h`` @74a63cf, load_gt_file and
  get_gt_state: p = 1..3, q_w = 4, q_xyz = 5..7, v = 8..10, b_g = 11..13, b_a = 14..16).
* Kalibr ``imu.yaml``: ``rostopic``, ``update_rate``, ``accelerometer_noise_density``,
  ``accelerometer_random_walk``, ``gyroscope_noise_density``, ``gyroscope_random_walk``, as
  ethz-asl/kalibr ``kalibr_common/ConfigReader.py`` @ea2791f ImuParameters reads them (the
  discrete sigma it derives is density / sqrt(1 / update_rate), our discretisation; it
  refuses a noise value <= 0: a noise-free IMU's file is for reference, not for Kalibr).
  ``camchain-imucam.yaml``: each camera's camchain entry with ``T_cam_imu`` (X_cam =
  T_cam_imu X_imu: CameraChainParameters.getExtrinsicsImuToCam) and ``timeshift_cam_imu``
  (a float: checkTimeshiftCamImu refuses an int; 0.0, the clocks are one).
* OpenVINS ``kalibr_imu_chain.yaml`` and ``kalibr_imucam_chain.yaml``, OpenCV YAML
  (``%YAML:1.0``), as rpng/open_vins ``ov_msckf/src/core/VioManagerOptions.h`` @051f60c reads
  them: ``imu0`` with the four noise names (NoiseManager's sigma_w, sigma_wb, sigma_a,
  sigma_ab: continuous time) and the IMU intrinsics Tw, Ta, R_IMUtoACC, R_IMUtoGYRO (identity)
  and Tg (zero): an ideal IMU; ``camK`` with ``T_imu_cam`` (X_imu = T_imu_cam X_cam, its
  T_CtoI), ``timeshift_cam_imu``, ``intrinsics`` (fx, fy, cx, cy only), ``distortion_model``
  (radtan or equidistant) and ``distortion_coeffs`` (4), ``resolution``: OpenVINS models
  pinhole cameras only, so the file is written only when every camera is one.
* basalt ``calibration.json``: ``T_imu_cam`` per camera (X_imu = T_imu_cam X_cam),
  ``imu_update_rate`` and ``accel_noise_std``, ``gyro_noise_std``, ``accel_bias_std``,
  ``gyro_bias_std`` (3 each), which VladyslavUsenko/basalt-headers
  ``include/basalt/calibration/calibration.hpp`` @12b6290 says are "continous time" (its
  discrete sigma is noise_std * sqrt(imu_update_rate)): Kalibr's densities and random walks.
* A ROS1 bag's ``/imu0``: sensor_msgs/Imu (rosbags' Noetic type store: header, orientation,
  orientation_covariance, angular_velocity, angular_velocity_covariance, linear_acceleration,
  linear_acceleration_covariance); orientation_covariance[0] = -1 (the message definition:
  no orientation estimate), the others diagonal with the discrete white-noise variance
  (density^2 rate_hz), frame_id ``imu0``.

The IMU's stamps are shifted as the frames' are (omnisynth/exports/timing.py: by --start-ns
when the sequence starts before 1 s), so camera and IMU share one clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnisynth.exports.timing import MIN_START_NS, Clock
from omnisynth.validate.dataset.load import Dataset, dataset_file
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import dump_yaml, floats, load_yaml

NOISE_NAMES = ("accelerometer_noise_density", "accelerometer_random_walk",
               "gyroscope_noise_density", "gyroscope_random_walk")
"""Kalibr's four continuous-time noise values (also EuRoC's and OpenVINS's names)."""
DATA_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
               "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
IMU_TOPIC = "/imu0"
IMU_MSGTYPE = "sensor_msgs/msg/Imu"
IMU_FRAME = "imu0"


@dataclass(frozen=True)
class ExportImu:
    """A dataset's IMU as the exports need it: ``stamps`` (K,) int ns on the export's clock,
    measured ``gyro`` (rad/s) and ``accel`` (m/s^2) (K, 3), ``truth`` (K, 22): the columns of
    imu0/truth.csv after its stamp (w, f, p_WI, q_WI w x y z, v_WI, b_w, b_a)."""

    rate_hz: float
    T_rig_imu: np.ndarray
    noise: dict[str, float]
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    truth: np.ndarray


def _table(path: Path, columns: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """(int64 stamps (K,), float values (K, columns - 1)) of a CSV the writer made."""
    try:
        stamps = np.loadtxt(path, delimiter=",", comments="#", usecols=0, dtype=np.int64,
                            ndmin=1)
        values = np.loadtxt(path, delimiter=",", comments="#", dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as err:
        raise ValidationError(f"{path}: {where}: cannot be read as numbers ({err})") from None
    if values.shape[1:] != (columns,) or not len(stamps) or not np.isfinite(values).all():
        raise ValidationError(f"{path}: {where}: expected rows of {columns} finite numbers, got "
                              f"shape {values.shape}")
    return stamps, values[:, 1:]


def dataset_imu(dataset: Dataset, clock: Clock) -> ExportImu | None:
    """The dataset's IMU (None when it has none), its files read inside the dataset; one
    ValidationError naming the file or field for anything malformed."""
    record = dataset.raw.get("imu")
    if record is None:
        return None
    where = dataset.root / "dataset.json"
    try:
        files = record["files"]
        rate = float(record["rate_hz"])
        pose = np.array(record["T_rig_imu"], dtype=np.float64)
        noise = {name: float(record["noise"][name]) for name in NOISE_NAMES}
    except (KeyError, TypeError, ValueError):
        raise ValidationError(f"{where}: imu: expected files, rate_hz, T_rig_imu and noise "
                              f"({', '.join(NOISE_NAMES)})") from None
    if pose.shape != (4, 4) or not np.isfinite(pose).all() or not rate > 0:
        raise ValidationError(f"{where}: imu: T_rig_imu must be a finite 4x4 matrix and "
                              "rate_hz > 0")
    data_path = dataset_file(dataset.root, files.get("data"), "imu.files.data")
    truth_path = dataset_file(dataset.root, files.get("truth"), "imu.files.truth")
    stamps, measured = _table(data_path, 7, "imu0/data.csv")
    truth_stamps, truth = _table(truth_path, 23, "imu0/truth.csv")
    if not np.array_equal(stamps, truth_stamps):
        raise ValidationError(f"{truth_path}: its timestamps differ from {data_path.name}'s")
    first = (dataset.raw.get("frames") or [{}])[0].get("timestamp_ns")
    shift = 0 if isinstance(first, int) and first >= MIN_START_NS else clock.start_ns
    return ExportImu(rate, pose, noise, stamps + shift, measured[:, :3], measured[:, 3:],
                     truth)


def rows(stamps: np.ndarray, values: np.ndarray) -> list[str]:
    """CSV rows: the stamp, then every value with repr's digits (exact)."""
    return [",".join([str(int(t)), *(repr(float(v)) for v in row)])
            for t, row in zip(stamps, values, strict=True)]


# ---------------------------------------------------------------------------------------------
# EuRoC
# ---------------------------------------------------------------------------------------------


def euroc_data_csv(imu: ExportImu) -> str:
    """mav0/imu0/data.csv: EuRoC's header, t, gyroscope xyz, accelerometer xyz."""
    return "\n".join([DATA_HEADER, *rows(imu.stamps, np.hstack([imu.gyro, imu.accel]))]) + "\n"


def euroc_sensor_yaml(imu: ExportImu, name: str) -> str:
    """mav0/imu0/sensor.yaml: EuRoC's fields; T_BS identity (the body frame is the IMU's)."""
    body = {"sensor_type": "imu",
            "comment": f"omnisynth dataset {name}: the true IMU (Kalibr's noise model)",
            "T_BS": {"cols": 4, "rows": 4, "data": floats(np.eye(4))},
            "rate_hz": float(imu.rate_hz),
            "gyroscope_noise_density": imu.noise["gyroscope_noise_density"],
            "gyroscope_random_walk": imu.noise["gyroscope_random_walk"],
            "accelerometer_noise_density": imu.noise["accelerometer_noise_density"],
            "accelerometer_random_walk": imu.noise["accelerometer_random_walk"]}
    return "# omnisynth: the dataset's IMU; T_BS = I (the body frame is the IMU's)\n" + \
        dump_yaml(body)


def ground_truth_rows(imu: ExportImu) -> list[str]:
    """state_groundtruth_estimate0 rows at every IMU sample: t, p_WI, q_WI (w, x, y, z), v_WI,
    b_w, b_a (the IMU's state: EuRoC's body frame)."""
    return rows(imu.stamps, imu.truth[:, 6:])


def T_imu_cam(imu: ExportImu, T_rig_cam: np.ndarray) -> np.ndarray:
    """X_imu = T_imu_cam X_cam: T_rig_imu^-1 T_rig_cam."""
    return np.linalg.inv(imu.T_rig_imu) @ T_rig_cam


# ---------------------------------------------------------------------------------------------
# Kalibr and OpenVINS
# ---------------------------------------------------------------------------------------------


def kalibr_imu_yaml(imu: ExportImu) -> str:
    """Kalibr's imu.yaml (ConfigReader.py's ImuParameters fields)."""
    return dump_yaml({"rostopic": IMU_TOPIC, "update_rate": float(imu.rate_hz),
                      **{name: imu.noise[name] for name in NOISE_NAMES}})


def camchain_imucam(chain: dict, imu: ExportImu, poses: list[np.ndarray],
                    timings: list[dict | None] | None = None) -> dict:
    """A camchain (``cam0`` ...) with each camera's ``T_cam_imu`` (4 rows) and
    ``timeshift_cam_imu``; ``poses``: each camera's T_rig_cam in the chain's order;
    ``timings``: each camera's dataset.json ``timing`` record (None: the default) in that
    order: ``timeshift_cam_imu`` is its ``time_offset`` (the same sign: t_imu = t_cam +
    shift, ConfigReader.py's getTimeshiftCamImu), 0.0 without one, and a rolling shutter adds
    ``line_delay`` (s a row: Kalibr's rolling-shutter cameras, aslam's RollingShutter)."""
    out = {}
    timings = timings if timings is not None else [None] * len(poses)
    for (name, entry), pose, timing in zip(chain.items(), poses, timings, strict=True):
        t_cam_imu = np.linalg.inv(T_imu_cam(imu, pose))
        timing = timing or {}
        out[name] = {**entry, "T_cam_imu": [floats(r) for r in t_cam_imu],
                     "timeshift_cam_imu": float(timing.get("time_offset", 0.0)),
                     **({"line_delay": float(timing["line_delay"])}
                        if timing.get("shutter") == "rolling" else {})}
    return out


def openvins_imu_chain(imu: ExportImu) -> str:
    """OpenVINS's kalibr_imu_chain.yaml: imu0 with the noise values and an ideal IMU's
    intrinsics (VioManagerOptions.h's keys; model "kalibr")."""
    eye = [floats(r) for r in np.eye(3)]
    body = {"imu0": {"T_i_b": [floats(r) for r in np.eye(4)],
                     **{name: imu.noise[name] for name in NOISE_NAMES},
                     "model": "kalibr", "rostopic": IMU_TOPIC, "time_offset": 0.0,
                     "update_rate": float(imu.rate_hz), "Tw": eye, "R_IMUtoGYRO": eye,
                     "Ta": eye, "R_IMUtoACC": eye, "Tg": [floats(r) for r in np.zeros((3, 3))]}}
    return "%YAML:1.0\n" + dump_yaml(body)


OPENVINS_DISTORTIONS = ("radtan", "equidistant")


def openvins_imucam_chain(imucam: dict) -> tuple[str | None, str]:
    """(OpenVINS's kalibr_imucam_chain.yaml or None, a line saying why) from Kalibr's
    camchain-imucam: each camera's T_imu_cam (the inverse of T_cam_imu), timeshift_cam_imu,
    intrinsics, distortion; None when a camera is not pinhole with radtan or equidistant
    distortion (OpenVINS reads 4 intrinsics and those two models only; Kalibr's omni with
    xi = 0 is the pinhole it reduces to: the same radtan on the same normalised plane)."""
    out = {}
    for name, entry in imucam.items():
        model, distortion = entry.get("camera_model"), entry.get("distortion_model")
        intrinsics = entry.get("intrinsics")
        if model == "omni" and isinstance(intrinsics, list) and intrinsics[:1] == [0.0]:
            model, intrinsics = "pinhole", intrinsics[1:]  # xi = 0: the unified model is one
        if model != "pinhole" or distortion not in OPENVINS_DISTORTIONS:
            return None, (f"{name} is {model}-{distortion}; OpenVINS models pinhole cameras "
                          f"with {' or '.join(OPENVINS_DISTORTIONS)} distortion only")
        t_imu_cam = np.linalg.inv(np.array(entry["T_cam_imu"]))
        out[name] = {"T_imu_cam": [floats(r) for r in t_imu_cam],
                     "cam_overlaps": entry.get("cam_overlaps", []),
                     "camera_model": model, "distortion_coeffs": entry["distortion_coeffs"],
                     "distortion_model": distortion, "intrinsics": intrinsics,
                     "resolution": entry["resolution"], "rostopic": entry["rostopic"],
                     "timeshift_cam_imu": float(entry.get("timeshift_cam_imu", 0.0))}
    return "%YAML:1.0\n" + dump_yaml(out), "every camera is pinhole"


def read_imucam(text: str) -> dict[str, np.ndarray]:
    """Each camera's T_cam_imu of a Kalibr camchain-imucam (or OpenVINS's T_imu_cam,
    inverted), for the round trip; a leading ``%YAML:1.0`` line is skipped."""
    data = load_yaml(text.removeprefix("%YAML:1.0\n"))
    out = {}
    for name, entry in data.items():
        if "T_cam_imu" in entry:
            out[name] = np.array(entry["T_cam_imu"], dtype=np.float64)
        else:
            out[name] = np.linalg.inv(np.array(entry["T_imu_cam"], dtype=np.float64))
    return out


# ---------------------------------------------------------------------------------------------
# basalt and the ROS bag
# ---------------------------------------------------------------------------------------------


def basalt_fields(imu: ExportImu) -> dict:
    """basalt calibration.json's IMU fields (continuous-time noise: calibration.hpp)."""
    return {"imu_update_rate": float(imu.rate_hz),
            "accel_noise_std": [imu.noise["accelerometer_noise_density"]] * 3,
            "gyro_noise_std": [imu.noise["gyroscope_noise_density"]] * 3,
            "accel_bias_std": [imu.noise["accelerometer_random_walk"]] * 3,
            "gyro_bias_std": [imu.noise["gyroscope_random_walk"]] * 3}


def imu_message(store, imu: ExportImu, k: int):  # noqa: ANN001, ANN201 (rosbags types)
    """Sample k as a sensor_msgs/Imu: no orientation (covariance[0] = -1), the measured rates
    and accelerations with their discrete white-noise variances on the diagonal."""
    types = store.types
    t = int(imu.stamps[k])
    header = types["std_msgs/msg/Header"](
        seq=k, stamp=types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
        frame_id=IMU_FRAME)
    vector = types["geometry_msgs/msg/Vector3"]

    def diagonal(density: float) -> np.ndarray:
        return np.diag([density * density * imu.rate_hz] * 3).ravel()

    unknown = np.zeros(9)
    unknown[0] = -1.0
    return types[IMU_MSGTYPE](
        header=header, orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0,
                                                                         w=1.0),
        orientation_covariance=unknown,
        angular_velocity=vector(*(float(v) for v in imu.gyro[k])),
        angular_velocity_covariance=diagonal(imu.noise["gyroscope_noise_density"]),
        linear_acceleration=vector(*(float(v) for v in imu.accel[k])),
        linear_acceleration_covariance=diagonal(imu.noise["accelerometer_noise_density"]))


def write_imu_messages(writer, store, imu: ExportImu) -> int:  # noqa: ANN001
    """Every sample on ``/imu0`` (bag time = stamp); returns the count."""
    connection = writer.add_connection(IMU_TOPIC, IMU_MSGTYPE, typestore=store)
    for k in range(len(imu.stamps)):
        writer.write(connection, int(imu.stamps[k]),
                     store.serialize_ros1(imu_message(store, imu, k), IMU_MSGTYPE))
    return len(imu.stamps)

