"""The ASL / EuRoC folder of a dataset, as Kalibr's bag creator and basalt read it.

Layout (``OUT/``)::

    mav0/cam0/data/<t_ns>.png            8-bit gray (OpenCV's BGR2GRAY of the dataset's PNG)
    mav0/cam0/data.csv                   #timestamp [ns],filename
    mav0/cam0/sensor.yaml                sensor_type camera, T_BS, rate_hz, resolution, camera
    mav0/state_groundtruth_estimate0/data.csv
                                         #timestamp, p_RS_R_x [m] .. q_RS_w [] q_RS_x .. (17
                                         columns): the camera's pose in the world, T_world_cam;
                                         velocities and biases 0 (there is no IMU)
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
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from omnisynth.core.geometry import rotation_to_quaternion
from omnisynth.exports.timing import Clock, frame_stamps
from omnisynth.validate.dataset.load import Dataset, dataset_file
from omnisynth.validate.errors import ValidationError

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
    """One csv row per frame: t, position (m), quaternion (w, x, y, z), zero v and biases."""
    rows = []
    for t, frame in zip(stamps, frames(dataset), strict=True):
        pose = np.asarray(frame["T_world_cam"], dtype=np.float64)
        q = rotation_to_quaternion(pose[:3, :3])
        values = [*pose[:3, 3], *q, *([0.0] * 9)]
        rows.append(",".join([str(t), *(repr(float(v)) for v in values)]))
    return rows


def sensor_yaml(dataset: Dataset, rate_hz: float) -> str:
    """cam0/sensor.yaml in EuRoC's fields, with the camera in Kalibr's omni form."""
    cam = dataset.camera
    identity = ", ".join(f"{v:.1f}" for v in np.eye(4).ravel())
    return (
        "# omnisynth: the dataset's camera (unified model, Kalibr's omni form)\n"
        "sensor_type: camera\n"
        f"comment: omnisynth dataset {dataset.name}\n"
        "T_BS:\n  cols: 4\n  rows: 4\n"
        f"  data: [{identity}]\n"
        f"rate_hz: {rate_hz!r}\n"
        f"resolution: [{cam.width}, {cam.height}]\n"
        "camera_model: omni\n"
        f"intrinsics: [{cam.xi!r}, {cam.fu!r}, {cam.fv!r}, {cam.u0!r}, {cam.v0!r}]\n"
        "distortion_model: radial-tangential\n"
        f"distortion_coefficients: [{cam.k1!r}, {cam.k2!r}, {cam.p1!r}, {cam.p2!r}]\n")


def export(dataset: Dataset, out: Path, clock: Clock, named: Path | None = None) -> dict:
    """Write the EuRoC folder of ``dataset`` into ``out`` (``named``: the folder's final path,
    which its README names; ``out`` by default); returns a summary."""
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
    (cam0 / "sensor.yaml").write_text(sensor_yaml(dataset, rate_hz))
    truth = out / "mav0" / "state_groundtruth_estimate0"
    truth.mkdir(parents=True)
    (truth / "data.csv").write_text(
        "\n".join([GROUND_TRUTH_HEADER, *ground_truth_rows(dataset, stamps)]) + "\n")
    (out / "README.txt").write_text(readme(dataset, named or out))
    return {"frames": len(stamps), "first_ns": stamps[0], "last_ns": stamps[-1]}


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
