"""A ROS1 bag of a dataset's images, as Kalibr reads it, written without ROS (``rosbags``).

One ``sensor_msgs/Image`` per frame on ``/cam0/image_raw``: encoding ``mono8``, ``step`` =
width, the pixels of OpenCV's BGR2GRAY of the dataset's PNG, header stamp = bag time = the
frame's timestamp (``omnisynth.exports.timing``), ``seq`` = frame index, ``frame_id`` ``cam0``.
These are the conventions of Kalibr's own bag creator
(ethz-asl/kalibr ``aslam_offline_calibration/kalibr/python/kalibr_bagcreater``: mono8,
step = width, topic ``/<camfolder>/image_raw``, bag time = stamp). The ROS1 message types
come from rosbags' ROS1 Noetic type store, whose Image md5 is ROS's own
(060021388200f6f0f447d0fcd9c64743).

A rig (:func:`export_rig`): one topic per camera, ``/cam0/image_raw`` ... in the rig's order
(the topics Kalibr's bag creator makes of the EuRoC folders ``camK``), frame_id ``camK``; the
messages of one rig pose share its stamp and ``seq`` (the pose's index), written pose by pose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from omnisynth.exports import imu as imu_files
from omnisynth.exports.euroc import (
    frames,
    gray_image,
    image_path,
    kalibr_models,
    pose_entries,
    rig_folders,
    rig_poses,
)
from omnisynth.exports.timing import MIN_START_NS, Clock, frame_stamps
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.errors import ValidationError

TOPIC = "/cam0/image_raw"
MSGTYPE = "sensor_msgs/msg/Image"
BAG_NAME = "omnisynth.bag"
LATEST_STAMP_NS = (2**31 - 1) * 10**9 + 999_999_999
"""Latest stamp the bag holds, 2038-01-19 03:14:07.999999999 UTC: rosbags' ROS1 types take the
Image header's stamp from builtin_interfaces/msg/Time, whose ``sec`` is an int32
(rosbags.typesys.stores.empty FIELDDEFS; struct.error past 2**31 - 1 s), while the bag's own
record time is two uint32 (rosbag1.writer.serialize_time, '<LL'): the int32 is the bound."""


def check_stamps(dataset: Dataset, stamps: list[int], clock: Clock,
                 entries: list[dict] | None = None, frame_index: list[int] | None = None
                 ) -> None:
    """ValidationError, before anything is written, when a frame's stamp is before 0 or past
    :data:`LATEST_STAMP_NS`, naming where it comes from: the sequence's own ``timestamp_ns``
    or the fixed clock's ``--start-ns`` and ``--rate``. ``entries``: what was stamped (the
    dataset's frames by default; a rig's poses), ``frame_index``: each entry's frame in
    dataset.json (the error names it)."""
    bad = next((k for k, t in enumerate(stamps) if not 0 <= t <= LATEST_STAMP_NS), None)
    if bad is None:
        return
    own = [f.get("timestamp_ns") for f in (frames(dataset) if entries is None else entries)]
    if own and all(isinstance(t, int) and not isinstance(t, bool) for t in own):
        shifted = "" if own[0] >= MIN_START_NS else f" + --start-ns {clock.start_ns}"
        index = bad if frame_index is None else frame_index[bad]
        source = f"{dataset.root / 'dataset.json'}: frames[{index}].timestamp_ns{shifted}"
    else:
        source = f"--start-ns {clock.start_ns} (--rate {clock.rate_hz:g})"
    raise ValidationError(f"{source}: frame {bad} is stamped {stamps[bad]} ns; a ROS1 bag holds "
                          f"stamps from 0 to {LATEST_STAMP_NS} ns (2**31 s, 2038-01-19: the "
                          "header stamp's seconds are an int32); export --format euroc has no "
                          "such limit")


def typestore():  # noqa: ANN201 (a rosbags Typestore)
    """rosbags' ROS1 Noetic type store."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


def image_message(store, pixels: np.ndarray, stamp_ns: int, seq: int,  # noqa: ANN001, ANN201
                  frame_id: str = "cam0"):
    """A sensor_msgs/Image (mono8) of 8-bit gray ``pixels`` (H, W) stamped ``stamp_ns``, in
    the camera frame ``frame_id``."""
    types = store.types
    header = types["std_msgs/msg/Header"](
        seq=seq, stamp=types["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9), frame_id=frame_id)
    height, width = pixels.shape
    return types[MSGTYPE](header=header, height=height, width=width, encoding="mono8",
                          is_bigendian=0, step=width,
                          data=np.ascontiguousarray(pixels, dtype=np.uint8).ravel())


def export(dataset: Dataset, out: Path, clock: Clock, named: Path | None = None) -> dict:
    """Write ``out/omnisynth.bag`` and its README (``named``: the folder's final path, which
    the README names; ``out`` by default); returns a summary."""
    from rosbags.rosbag1 import Writer

    if dataset.is_rig:
        return export_rig(dataset, out, clock, named)
    stamps = frame_stamps(frames(dataset), clock)[0]  # a sequence keeps its own stamps
    check_stamps(dataset, stamps, clock)
    imu = _checked_imu(dataset, clock)
    store = typestore()
    summary = {}
    with Writer(out / BAG_NAME) as writer:
        connection = writer.add_connection(TOPIC, MSGTYPE, typestore=store)
        for k, (t, frame) in enumerate(zip(stamps, frames(dataset), strict=True)):
            message = image_message(store, gray_image(image_path(dataset, k, frame)), t, k)
            writer.write(connection, t, store.serialize_ros1(message, MSGTYPE))
        if imu is not None:
            summary["imu_samples"] = imu_files.write_imu_messages(writer, store, imu)
    (out / "README.txt").write_text(readme(dataset, named or out) + imu_readme(imu))
    return {"frames": len(stamps), "first_ns": stamps[0], "last_ns": stamps[-1],
            "topic": TOPIC, **summary}


def _checked_imu(dataset: Dataset, clock: Clock) -> imu_files.ExportImu | None:
    """The dataset's IMU with its stamps checked against the bag's range (None: no IMU)."""
    imu = imu_files.dataset_imu(dataset, clock)
    if imu is not None and not 0 <= int(imu.stamps.min()) <= int(imu.stamps.max()) \
            <= LATEST_STAMP_NS:
        raise ValidationError(f"{dataset.root / 'dataset.json'}: imu: its samples reach "
                              f"{int(imu.stamps.max())} ns; a ROS1 bag holds stamps from 0 to "
                              f"{LATEST_STAMP_NS} ns")
    return imu


def imu_readme(imu: imu_files.ExportImu | None) -> str:
    """The README's line on the IMU topic ("" without an IMU)."""
    if imu is None:
        return ""
    return (f"\n{imu_files.IMU_TOPIC}: sensor_msgs/Imu at {imu.rate_hz:g} Hz (frame_id "
            f"{imu_files.IMU_FRAME}; no orientation: orientation_covariance[0] = -1), the same "
            "clock as the images.\n")


def readme(dataset: Dataset, out: Path) -> str:
    """What to run on the bag, and how to bring the result back."""
    return f"""omnisynth export of {dataset.root} ({dataset.name}) as a ROS1 bag.

{BAG_NAME}: sensor_msgs/Image (mono8) on {TOPIC}, one message per frame, stamped on a fixed
clock; written with the rosbags package (no ROS needed).

Kalibr (the target file: omnisynth export --format kalibr):
    kalibr_calibrate_cameras --bag {out}/{BAG_NAME} --topics {TOPIC} \\
        --models omni-radtan --target target.yaml

Bring the result back (image size and model are read from the camchain):
    omnisynth validate {dataset.root} --result camchain-{BAG_NAME[:-4]}.yaml
"""


def rig_topic(folder: str) -> str:
    """The image topic of rig camera folder ``camK``: ``/camK/image_raw`` (Kalibr's bag
    creator's topic for a folder ``camK``)."""
    return f"/{folder}/image_raw"


def export_rig(dataset: Dataset, out: Path, clock: Clock, named: Path | None = None) -> dict:
    """A rig's bag: one topic per camera (``/cam0/image_raw`` ... in the rig's order), each
    message's frame_id its camera's ``camK``; the cameras of one rig pose share the pose's
    stamp (header stamp = bag time) and ``seq`` (the pose's index); written pose by pose."""
    from rosbags.rosbag1 import Writer

    poses = rig_poses(dataset)
    stamps = frame_stamps(pose_entries(poses), clock)[0]
    check_stamps(dataset, stamps, clock, pose_entries(poses),
                 [min(k for k, _ in p.frames.values()) for p in poses])
    cameras = rig_folders(dataset)
    imu = _checked_imu(dataset, clock)
    store = typestore()
    written = 0
    summary = {}
    with Writer(out / BAG_NAME) as writer:
        connections = {m.name: (folder, writer.add_connection(rig_topic(folder), MSGTYPE,
                                                              typestore=store))
                       for folder, m in cameras}
        for seq, (t, pose) in enumerate(zip(stamps, poses, strict=True)):
            for _, member in cameras:
                if member.name not in pose.frames:
                    continue
                folder, connection = connections[member.name]
                k, frame = pose.frames[member.name]
                message = image_message(store, gray_image(image_path(dataset, k, frame)), t,
                                        seq, frame_id=folder)
                writer.write(connection, t, store.serialize_ros1(message, MSGTYPE))
                written += 1
        if imu is not None:
            summary["imu_samples"] = imu_files.write_imu_messages(writer, store, imu)
    topics = [rig_topic(folder) for folder, _ in cameras]
    names = "\n".join(f"    {rig_topic(folder)}  (frame_id {folder}) <- rig camera {m.name}"
                       for folder, m in cameras)
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} ({dataset.name}), \
a rig of {len(cameras)} cameras, as a ROS1 bag.

{BAG_NAME}: sensor_msgs/Image (mono8), one topic per camera; the cameras of one rig pose
share its stamp; written with the rosbags package (no ROS needed).
{names}

Kalibr (the target file and the true camchain: omnisynth export --format kalibr):
    kalibr_calibrate_cameras --bag {named or out}/{BAG_NAME} \\
        --topics {' '.join(topics)} \\
        --models {' '.join(kalibr_models(dataset))} --target target.yaml
""" + imu_readme(imu))
    return {"frames": written, "poses": len(poses), "first_ns": stamps[0],
            "last_ns": stamps[-1], "topics": topics, **summary}
