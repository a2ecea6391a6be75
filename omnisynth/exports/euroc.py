"""The ASL / EuRoC folder of a dataset, as Kalibr's bag creator and basalt read it.

Layout (``OUT/``)::

    mav0/cam0/data/<t_ns>.png            8-bit gray (OpenCV's BGR2GRAY of the dataset's PNG)
    mav0/cam0/data.csv                   #timestamp [ns],filename
    mav0/cam0/sensor.yaml                sensor_type camera, T_BS, rate_hz, resolution, camera
    mav0/state_groundtruth_estimate0/data.csv
                                         #timestamp, p_RS_R_x [m] .. q_RS_w [] q_RS_x .. (17
                                         columns): the camera's pose in the world, T_world_cam;
                                         the velocity where the frames record it (a spline
                                         sequence), else 0; biases 0 (there is no IMU).
                                         With an IMU: omnisynth/exports/imu.py (mav0/imu0,
                                         the IMU as the body frame)
    README.txt

Checked against the readers' code:

* basalt ``include/basalt/io/dataset_io_euroc.h`` (VladyslavUsenko/basalt): image stamps and
  names come only from ``mav0/cam0/data.csv`` (``#`` lines skipped; ``t_ns,filename``); 8-bit
  one-channel images are accepted; ground truth from
  ``mav0/state_groundtruth_estimate0/data.csv`` as t, p (3), q (w, x, y, z), then v and
  biases; a missing ``imu0`` is no error.
* Kalibr ``aslam_offline_calibration/kalibr/python/kalibr_bagcreater`` (ethz-asl/kalibr):
  folders whose name starts with ``cam`` are cameras, images are found recursively under them,
  the stamp is the file name's stem (at least 10 digits: the last 9 are nanoseconds), images
  are read gray; ``data.csv`` is not read.

Timestamps are a sequence's own (``timestamp_ns`` of each frame: a trajectory) or, for a
dataset of views, a fixed clock's (omnisynth/exports/timing.py). The body frame of the ground
truth is the camera (``T_BS`` is the identity); the world frame is
the dataset's. ``sensor.yaml`` states the camera in Kalibr's omni form (camera_model omni,
intrinsics [xi, fu, fv, cu, cv], distortion radial-tangential [k1, k2, p1, p2]); EuRoC's own
files say pinhole, which this camera is not.

A rig (dataset.json's ``rig``; :func:`export_rig`)::

    mav0/cam0 ... mav0/camN/             one folder per rig camera, in the rig's order (its own
                                         name, such as ``left``, in sensor.yaml's comment)
        data/<t_ns>.png, data.csv        as above; the cameras of one rig pose share its stamp
        sensor.yaml                      T_BS = T_rig_cam (the body frame is the rig's:
                                         X_rig = T_BS X_cam; 16 numbers row-major, all digits),
                                         the camera in Kalibr's form of its model
    mav0/state_groundtruth_estimate0/data.csv
                                         the rig's pose T_world_rig per rig pose

* sensor.yaml's fields as chutsu/yac ``yac/lib/util/euroc.hpp`` @246f792 (euroc_camera_t)
  reads them: sensor_type, comment, T_BS (rows, cols, data row-major), rate_hz, resolution,
  camera_model, intrinsics, distortion_model, distortion_coefficients.
* basalt's EuRoC reader (the file above, @b7e9c2e) sets ``num_cams = 2`` and reads
  ``mav0/cam0/data.csv``'s names under ``mav0/cam0/data`` and ``mav0/cam1/data``: a rig's
  cameras must share stamps and file names, which they do; it reads two cameras only.
* Kalibr's bag creator (@ea2791f) makes ``/camK/image_raw`` of every folder named ``cam...``.

:func:`read_sensor_yaml` and :func:`read_euroc_cameras` read the cameras back (the round trip
of tests/exports/test_euroc.py: the same cameras and T_BS bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from omnisynth.core.files import UnreadableFileError, read_text_capped
from omnisynth.core.geometry import rotation_to_quaternion
from omnisynth.core.reporting import shown
from omnisynth.exports import imu as imu_files
from omnisynth.exports.timing import Clock, frame_stamps
from omnisynth.render.cameras import CameraModelBase, CameraParameterError
from omnisynth.validate.dataset.load import Dataset, RigMember, dataset_file
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import kalibr
from omnisynth.validate.models.camera_files.common import dump_yaml, floats, load_yaml, transform
from omnisynth.validate.models.camera_files.kalibr import camera_entry

GROUND_TRUTH_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
    "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], "
    "b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], "
    "b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")


def gray_image(path: Path) -> np.ndarray:
    """A dataset PNG as 8-bit gray (H, W): OpenCV's BGR2GRAY, Y = 0.299 R + 0.587 G + 0.114 B
    rounded (OpenCV's fixed-point form of it). Decoding with IMREAD_GRAYSCALE, as Kalibr's bag
    creator does, lets libpng convert instead, which differs by a level on some pixels; the
    explicit conversion keeps the export's pixels independent of the decoder."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValidationError(f"{path}: cannot read the image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)


def frames(dataset: Dataset) -> list[dict]:
    """The dataset's frame entries (id, image, T_world_cam), in order."""
    return list(dataset.raw["frames"])


def image_path(dataset: Dataset, index: int, frame: dict) -> Path:
    """Frame ``index``'s image, its name checked again where it is read: inside the dataset,
    symbolic links included (:func:`omnisynth.validate.dataset.load.dataset_file`), whatever
    ``--no-verify`` skipped."""
    return dataset_file(dataset.root, frame["image"], f"frames[{index}].image")


def ground_truth_rows(dataset: Dataset, stamps: list[int]) -> list[str]:
    """One csv row per frame: t, position (m), quaternion (w, x, y, z), the velocity (m/s,
    world) where the frame records it (a spline sequence's ``v_world_rig``: the camera is the
    rig) else 0, zero biases (there is no IMU)."""
    rows = []
    for t, frame in zip(stamps, frames(dataset), strict=True):
        pose = np.asarray(frame["T_world_cam"], dtype=np.float64)
        q = rotation_to_quaternion(pose[:3, :3])
        values = [*pose[:3, 3], *q, *_velocity(frame), *([0.0] * 6)]
        rows.append(",".join([str(t), *(repr(float(v)) for v in values)]))
    return rows


def _velocity(frame: dict) -> list[float]:
    """A frame's ``v_world_rig`` (3 finite numbers), else zeros."""
    v = np.asarray(frame.get("v_world_rig", [0.0, 0.0, 0.0]), dtype=np.float64)
    return [float(x) for x in v] if v.shape == (3,) and np.isfinite(v).all() else [0.0] * 3


def yaml_float(value: float) -> str:
    """A float as YAML 1.1 reads it back as that float, with all its digits: ``repr`` (the
    shortest exact decimal), with ``.0`` put in a mantissa that has no point (``1e-05`` is a
    string to YAML 1.1's float rule, PyYAML's default, and ``1.0e-05`` the float)."""
    text = repr(float(value))
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        return f"{mantissa}.0e{exponent}"
    return text


def sensor_yaml(dataset: Dataset, rate_hz: float, T_BS: np.ndarray | None = None) -> str:
    """cam0/sensor.yaml in EuRoC's fields, with the camera in Kalibr's omni form; ``T_BS``
    (the camera in the body frame) is the identity unless given (the IMU's T_imu_cam)."""
    cam = dataset.camera
    identity = (", ".join(f"{v:.1f}" for v in np.eye(4).ravel()) if T_BS is None else
                ", ".join(yaml_float(v) for v in np.asarray(T_BS).ravel()))
    xi, fu, fv, u0, v0, k1, k2, p1, p2 = (yaml_float(getattr(cam, n)) for n in (
        "xi", "fu", "fv", "u0", "v0", "k1", "k2", "p1", "p2"))
    return (
        "# omnisynth: the dataset's camera (unified model, Kalibr's omni form)\n"
        "sensor_type: camera\n"
        f"comment: omnisynth dataset {dataset.name}\n"
        "T_BS:\n  cols: 4\n  rows: 4\n"
        f"  data: [{identity}]\n"
        f"rate_hz: {yaml_float(rate_hz)}\n"
        f"resolution: [{cam.width}, {cam.height}]\n"
        "camera_model: omni\n"
        f"intrinsics: [{xi}, {fu}, {fv}, {u0}, {v0}]\n"
        "distortion_model: radial-tangential\n"
        f"distortion_coefficients: [{k1}, {k2}, {p1}, {p2}]\n")


def export(dataset: Dataset, out: Path, clock: Clock, named: Path | None = None) -> dict:
    """Write the EuRoC folder of ``dataset`` into ``out`` (``named``: the folder's final path,
    which its README names; ``out`` by default); returns a summary. A rig: :func:`export_rig`."""
    if dataset.is_rig:
        return export_rig(dataset, out, clock, named)
    imu = imu_files.dataset_imu(dataset, clock)
    cam0 = out / "mav0" / "cam0"
    (cam0 / "data").mkdir(parents=True)
    stamps, rate_hz = frame_stamps(frames(dataset), clock)
    lines = ["#timestamp [ns],filename"]
    for k, (t, frame) in enumerate(zip(stamps, frames(dataset), strict=True)):
        if not cv2.imwrite(str(cam0 / "data" / f"{t}.png"),
                           gray_image(image_path(dataset, k, frame))):
            raise ValidationError(f"{cam0 / 'data'}: cannot write {t}.png")
        lines.append(f"{t},{t}.png")
    (cam0 / "data.csv").write_text("\n".join(lines) + "\n")
    (cam0 / "sensor.yaml").write_text(sensor_yaml(
        dataset, rate_hz, None if imu is None else imu_files.T_imu_cam(imu, np.eye(4))))
    truth = out / "mav0" / "state_groundtruth_estimate0"
    truth.mkdir(parents=True)
    (truth / "data.csv").write_text(
        "\n".join([GROUND_TRUTH_HEADER, *(ground_truth_rows(dataset, stamps) if imu is None
                                          else imu_files.ground_truth_rows(imu))]) + "\n")
    summary = {"frames": len(stamps), "first_ns": stamps[0], "last_ns": stamps[-1]}
    if imu is not None:
        summary["imu_samples"] = write_euroc_imu(dataset, out, imu)
    (out / "README.txt").write_text(readme(dataset, named or out) + imu_readme(imu))
    return summary


def write_euroc_imu(dataset: Dataset, out: Path, imu: imu_files.ExportImu) -> int:
    """mav0/imu0/data.csv and sensor.yaml (omnisynth/exports/imu.py); the sample count."""
    folder = out / "mav0" / "imu0"
    folder.mkdir(parents=True)
    (folder / "data.csv").write_text(imu_files.euroc_data_csv(imu))
    (folder / "sensor.yaml").write_text(imu_files.euroc_sensor_yaml(imu, dataset.name))
    return len(imu.stamps)


def imu_readme(imu: imu_files.ExportImu | None) -> str:
    """The README's lines on the IMU ("" without one)."""
    if imu is None:
        return ""
    return f"""
The IMU ({imu.rate_hz:g} Hz, Kalibr's noise model; the body frame is the IMU's):
mav0/imu0/data.csv          #timestamp [ns], gyroscope xyz [rad s^-1], accelerometer xyz [m s^-2]
mav0/imu0/sensor.yaml       T_BS = I, rate_hz, the four noise values (continuous time)
mav0/camK/sensor.yaml       T_BS = T_imu_cam (X_imu = T_BS X_cam)
mav0/state_groundtruth_estimate0/data.csv
                            the IMU's true state at every IMU sample: p, q (w x y z), v, b_w, b_a
"""


def basalt_lines(dataset: Dataset, out: Path) -> str:
    """basalt's command for an AprilGrid dataset; for another target, that basalt calibrates
    with AprilGrids only (basalt's calibration reads ``--aprilgrid`` alone)."""
    kinds = [t.get("type", "checkerboard") for t in dataset.raw.get("targets") or []]
    if kinds == ["aprilgrid"]:
        return (f"basalt (the target file: omnisynth export --format basalt):\n"
                f"    basalt_calibrate --dataset-path {out} --dataset-type euroc \\\n"
                f"        --aprilgrid aprilgrid.json --result-path basalt_result "
                f"--cam-types ds\n")
    return (f"basalt calibrates with AprilGrids only; this dataset's target is "
            f"{', '.join(kinds) or 'none'} (render scenes/aprilgrid_calib.toml for basalt)\n")


def readme(dataset: Dataset, out: Path) -> str:
    """What to run on the folder, and how to bring the result back."""
    return f"""omnisynth export of {dataset.root} ({dataset.name}) in the ASL / EuRoC layout.

mav0/cam0/data/<t_ns>.png   8-bit gray images, one per frame, stamped with the sequence's
                            timestamps or, for views, on a fixed clock
mav0/cam0/data.csv          #timestamp [ns],filename
mav0/cam0/sensor.yaml       the true camera (Kalibr omni form: [xi, fu, fv, cu, cv])
mav0/state_groundtruth_estimate0/data.csv
                            the camera's true pose in the world per frame (p, q w x y z)

Kalibr (ROS1): make a bag, then calibrate (the target file: omnisynth export --format kalibr)
    kalibr_bagcreater --folder {out}/mav0 --output-bag omnisynth.bag
    kalibr_calibrate_cameras --bag omnisynth.bag --topics /cam0/image_raw \\
        --models omni-radtan --target target.yaml
{basalt_lines(dataset, out)}
Bring the result back (image size and model are read from the file):
    omnisynth validate {dataset.root} --result camchain-omnisynth.yaml
"""


# ---------------------------------------------------------------------------------------------
# Rigs: one camK folder per camera of the rig, the rig's pose as the ground truth
# ---------------------------------------------------------------------------------------------

RIG_SENSOR_COMMENT = "# omnisynth: a camera of the rig; T_BS = T_rig_cam (X_rig = T_BS X_cam)\n"
EUROC_DISTORTION = {"radtan": "radial-tangential", "equidistant": "equidistant", "none": "none"}
"""Kalibr's distortion names -> the names sensor.yaml states (EuRoC writes radial-tangential)."""
MAX_SENSOR_YAML_BYTES = 1 << 20


@dataclass(frozen=True)
class RigPose:
    """One pose of a rig dataset: its frame id, own timestamp (None for views), T_world_rig
    and, per camera name, (index in dataset.json's frames, the frame entry)."""

    frame_id: str
    timestamp_ns: int | None
    T_world_rig: np.ndarray
    frames: dict[str, tuple[int, dict]]


@dataclass(frozen=True)
class SensorCamera:
    """A camera as a EuRoC ``camK/sensor.yaml`` states it (:func:`read_sensor_yaml`)."""

    name: str
    camera: CameraModelBase
    T_BS: np.ndarray
    rate_hz: float


def rig_folders(dataset: Dataset) -> list[tuple[str, RigMember]]:
    """(EuRoC folder ``camK``, rig camera) in the rig's order: Kalibr's bag creator takes
    folders named ``cam...`` and basalt reads ``cam0`` and ``cam1``, so the rig's own names
    (``left``) go into each sensor.yaml's comment."""
    assert dataset.rig is not None
    return [(f"cam{k}", member) for k, member in enumerate(dataset.rig)]


def rig_poses(dataset: Dataset) -> list[RigPose]:
    """The rig's poses in the order of their first frame (dataset.json lists the frames
    pose-major: every camera of a pose, then the next pose). ValidationError, naming the
    frame, for a camera the rig does not have, a camera twice at one pose, or frames of one
    pose that disagree on T_world_rig or timestamp_ns."""
    assert dataset.rig is not None
    names = [m.name for m in dataset.rig]
    where = dataset.root / "dataset.json"
    poses: dict[str, RigPose] = {}
    for k, frame in enumerate(frames(dataset)):
        camera, frame_id = frame.get("camera"), frame.get("id")
        if camera not in names:
            raise ValidationError(f"{where}: frames[{k}].camera: must be one of the rig's "
                                  f"cameras ({', '.join(names)}), got {shown(camera)}")
        try:
            pose = np.array(frame["T_world_rig"], dtype=np.float64)
        except (KeyError, TypeError, ValueError):
            pose = None
        if pose is None or pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise ValidationError(f"{where}: frames[{k}].T_world_rig: must be a finite 4x4 "
                                  "matrix (a rig's frame states the rig's pose)")
        stamp = frame.get("timestamp_ns")
        if not isinstance(frame_id, str):
            raise ValidationError(f"{where}: frames[{k}].id: must be a string, got "
                                  f"{shown(frame_id)}")
        known = poses.get(frame_id)
        if known is None:
            poses[frame_id] = RigPose(frame_id, stamp, pose, {camera: (k, frame)})
            continue
        if camera in known.frames:
            raise ValidationError(f"{where}: frames[{k}]: camera {camera!r} at pose {frame_id} "
                                  f"twice (also frames[{known.frames[camera][0]}])")
        if not np.array_equal(pose, known.T_world_rig) or stamp != known.timestamp_ns:
            first = next(iter(known.frames.values()))[0]
            raise ValidationError(f"{where}: frames[{k}]: pose {frame_id} of camera {camera!r} "
                                  f"has another T_world_rig or timestamp_ns than frames[{first}]"
                                  " (the cameras of a rig pose share them)")
        known.frames[camera] = (k, frame)
    return list(poses.values())


def pose_entries(poses: list[RigPose]) -> list[dict]:
    """Each pose as a frame-like entry (its timestamp_ns, if any) for :func:`frame_stamps`."""
    return [{} if p.timestamp_ns is None else {"timestamp_ns": p.timestamp_ns} for p in poses]


def rig_sensor_yaml(dataset: Dataset, folder: str, member: RigMember, rate_hz: float,
                    T_BS: np.ndarray | None = None) -> str:
    """camK/sensor.yaml of a rig camera: EuRoC's fields (yac's reader, see the module), T_BS =
    T_rig_cam row-major, the camera in Kalibr's form of its model (camera_model, intrinsics,
    distortion_model as EuRoC names it, distortion_coefficients); floats with all their
    digits (YAML's own float form: they read back bit for bit)."""
    try:
        entry = camera_entry(member.camera)
    except ValidationError as err:
        raise ValidationError(f"DATASET {dataset.root}: rig camera {member.name!r}: {err}; "
                              "sensor.yaml states the camera in Kalibr's models") from None
    body = {
        "sensor_type": "camera",
        "comment": f"omnisynth dataset {dataset.name}, rig camera {member.name} as {folder}",
        "T_BS": {"cols": 4, "rows": 4,
                 "data": floats(member.T_rig_cam if T_BS is None else T_BS)},
        "rate_hz": float(rate_hz),
        "resolution": entry["resolution"],
        "camera_model": entry["camera_model"],
        "intrinsics": entry["intrinsics"],
        "distortion_model": EUROC_DISTORTION[entry["distortion_model"]],
        "distortion_coefficients": entry["distortion_coeffs"],
    }
    return RIG_SENSOR_COMMENT + dump_yaml(body)


def read_sensor_yaml(path: Path, name: str | None = None) -> SensorCamera:
    """A EuRoC ``sensor.yaml`` of a camera (ours, one camera's or a rig's, or EuRoC's own
    pinhole radial-tangential files) -> its camera, T_BS and rate; every problem is one
    ValidationError naming the file and the field. The camera is read by the Kalibr camchain
    reader (validate/models/camera_files/kalibr.py), its distortion named as Kalibr names it."""
    try:
        text = read_text_capped(path, MAX_SENSOR_YAML_BYTES)
    except (OSError, UnreadableFileError) as err:
        raise ValidationError(f"{path}: cannot read ({err})") from None
    try:
        data = load_yaml(text)
        if not isinstance(data, dict) or data.get("sensor_type") != "camera":
            raise ValidationError("sensor_type: expected 'camera' (a EuRoC camera's "
                                  "sensor.yaml)")
        t_bs = data.get("T_BS")
        if not (isinstance(t_bs, dict) and t_bs.get("rows") == 4 and t_bs.get("cols") == 4
                and isinstance(t_bs.get("data"), list) and len(t_bs["data"]) == 16):
            raise ValidationError(f"T_BS: expected rows 4, cols 4 and 16 numbers of data, got "
                                  f"{shown(t_bs)}")
        pose = transform([t_bs["data"][4 * i:4 * i + 4] for i in range(4)], "T_BS.data")
        rate = data.get("rate_hz")
        if isinstance(rate, bool) or not isinstance(rate, int | float) or not rate > 0:
            raise ValidationError(f"rate_hz: expected a rate in Hz > 0, got {shown(rate)}")
        distortion = data.get("distortion_model")
        kalibr_names = {v: k for k, v in EUROC_DISTORTION.items()}
        if distortion not in kalibr_names:
            raise ValidationError(f"distortion_model: expected one of "
                                  f"{', '.join(kalibr_names)}, got {shown(distortion)}")
        entry = {"camera_model": data.get("camera_model"), "intrinsics": data.get("intrinsics"),
                 "distortion_model": kalibr_names[distortion],
                 "distortion_coeffs": data.get("distortion_coefficients"),
                 "resolution": data.get("resolution")}
        if entry["resolution"] is None:
            raise ValidationError("resolution: missing ([width, height])")
        parsed = kalibr.read(dump_yaml({"cam0": entry}), path).cameras[0]
        camera = parsed.factory(*parsed.stated_size)
    except ValidationError as err:
        raise ValidationError(f"{path}: {err}") from None
    except CameraParameterError as err:
        raise ValidationError(f"{path}: malformed ({err})") from None
    return SensorCamera(name or path.parent.name, camera, pose, float(rate))


def read_euroc_cameras(folder: Path) -> list[SensorCamera]:
    """Every camera of a EuRoC folder (``folder/mav0/cam0/sensor.yaml``, ``cam1`` ... in
    order, stopping at the first index without one)."""
    cameras = []
    while (folder / "mav0" / f"cam{len(cameras)}" / "sensor.yaml").exists():
        name = f"cam{len(cameras)}"
        cameras.append(read_sensor_yaml(folder / "mav0" / name / "sensor.yaml", name))
    if not cameras:
        raise ValidationError(f"{folder}: no mav0/cam0/sensor.yaml (not a EuRoC folder)")
    return cameras


def rig_ground_truth_rows(poses: list[RigPose], stamps: list[int]) -> list[str]:
    """One csv row per rig pose: t, the rig's position (m) and quaternion (w, x, y, z) in the
    world (T_world_rig: the body is the rig), its velocity where the frames record it (else
    0), zero biases."""
    rows = []
    for t, pose in zip(stamps, poses, strict=True):
        q = rotation_to_quaternion(pose.T_world_rig[:3, :3])
        first = next(iter(pose.frames.values()))[1]
        values = [*pose.T_world_rig[:3, 3], *q, *_velocity(first), *([0.0] * 6)]
        rows.append(",".join([str(t), *(repr(float(v)) for v in values)]))
    return rows


def export_rig(dataset: Dataset, out: Path, clock: Clock, named: Path | None = None) -> dict:
    """The EuRoC folder of a rig dataset: ``mav0/camK`` per camera (images of the same pose
    under the same stamp), the rig's poses as the ground truth; returns a summary."""
    poses = rig_poses(dataset)
    stamps, rate_hz = frame_stamps(pose_entries(poses), clock)
    cameras = rig_folders(dataset)
    imu = imu_files.dataset_imu(dataset, clock)
    texts = {folder: rig_sensor_yaml(dataset, folder, m, rate_hz, None if imu is None else
                                     imu_files.T_imu_cam(imu, m.T_rig_cam))
             for folder, m in cameras}
    written = 0
    for folder, member in cameras:
        cam = out / "mav0" / folder
        (cam / "data").mkdir(parents=True)
        lines = ["#timestamp [ns],filename"]
        for t, pose in zip(stamps, poses, strict=True):
            if member.name not in pose.frames:
                continue
            k, frame = pose.frames[member.name]
            if not cv2.imwrite(str(cam / "data" / f"{t}.png"),
                               gray_image(image_path(dataset, k, frame))):
                raise ValidationError(f"{cam / 'data'}: cannot write {t}.png")
            lines.append(f"{t},{t}.png")
            written += 1
        (cam / "data.csv").write_text("\n".join(lines) + "\n")
        (cam / "sensor.yaml").write_text(texts[folder])
    truth = out / "mav0" / "state_groundtruth_estimate0"
    truth.mkdir(parents=True)
    (truth / "data.csv").write_text(
        "\n".join([GROUND_TRUTH_HEADER, *(rig_ground_truth_rows(poses, stamps) if imu is None
                                          else imu_files.ground_truth_rows(imu))]) + "\n")
    summary = {"frames": written, "poses": len(poses), "cameras": len(cameras),
               "first_ns": stamps[0], "last_ns": stamps[-1]}
    if imu is not None:
        summary["imu_samples"] = write_euroc_imu(dataset, out, imu)
    (out / "README.txt").write_text(rig_readme(dataset, named or out) + imu_readme(imu))
    return summary


def kalibr_models(dataset: Dataset) -> list[str]:
    """Kalibr's --models name of each rig camera (omni-radtan, pinhole-equi, ds-none ...)."""
    short = {"radtan": "radtan", "equidistant": "equi", "none": "none"}
    out = []
    for m in dataset.rig or ():
        try:
            entry = camera_entry(m.camera)
        except ValidationError:
            out.append(f"<{m.camera.MODEL}: no Kalibr model>")
            continue
        out.append(f"{entry['camera_model']}-{short[entry['distortion_model']]}")
    return out


def rig_readme(dataset: Dataset, out: Path) -> str:
    """What a rig's EuRoC folder holds, what to run on it, and how to bring results back."""
    cameras = rig_folders(dataset)
    names = "\n".join(f"    {folder}  <- rig camera {m.name} ({m.camera.MODEL}, "
                      f"{m.camera.width}x{m.camera.height})" for folder, m in cameras)
    topics = " ".join(f"/{folder}/image_raw" for folder, _ in cameras)
    basalt = ("" if len(cameras) == 2 else
              f"\nbasalt's EuRoC reader reads mav0/cam0 and mav0/cam1 only (num_cams = 2); "
              f"this rig has {len(cameras)} cameras.\n")
    return f"""omnisynth export of {dataset.root} ({dataset.name}), a rig of {len(cameras)} cameras,
in the ASL / EuRoC layout. The body frame is the rig's frame.

{names}

mav0/camK/data/<t_ns>.png   8-bit gray images; the cameras of one rig pose share its stamp
mav0/camK/data.csv          #timestamp [ns],filename
mav0/camK/sensor.yaml       the true camera (Kalibr's form of its model) and T_BS = T_rig_cam
                            (X_rig = T_BS X_cam)
mav0/state_groundtruth_estimate0/data.csv
                            the rig's true pose in the world per pose, T_world_rig (p, q w x y z)

Kalibr (ROS1): make a bag, then calibrate (the target file: omnisynth export --format kalibr)
    kalibr_bagcreater --folder {out}/mav0 --output-bag omnisynth.bag
    kalibr_calibrate_cameras --bag omnisynth.bag --topics {topics} \\
        --models {' '.join(kalibr_models(dataset))} --target target.yaml
{basalt_lines(dataset, out)}{basalt}
The true cameras and their poses in the rig, to compare a result with:
    omnisynth export {dataset.root} --format kalibr --out DIR   (camchain-truth.yaml)
"""
