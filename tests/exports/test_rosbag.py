"""The ROS1 bag (omnisynth/exports/rosbag.py) holds stamps up to 2**31 s: a later one is a
one-line error naming where it comes from, before anything is written (it was a struct.error
from rosbags' serializer). A rig's bag has every camera's topic, its frame id and one stamp
per rig pose, read back with rosbags."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.exports.rosbag import LATEST_STAMP_NS, MSGTYPE, image_message, typestore
from tests.validate.dataset.test_load import write_tiny_dataset


def test_the_latest_stamp_is_rosbags_own_limit():
    """LATEST_STAMP_NS serializes; one second later is rosbags' struct.error."""
    store = typestore()
    pixels = np.zeros((2, 3), np.uint8)
    raw = store.serialize_ros1(image_message(store, pixels, LATEST_STAMP_NS, 0), MSGTYPE)
    back = store.deserialize_ros1(raw, MSGTYPE).header.stamp
    assert back.sec * 10**9 + back.nanosec == LATEST_STAMP_NS
    with pytest.raises(struct.error):
        store.serialize_ros1(image_message(store, pixels, LATEST_STAMP_NS + 1, 0), MSGTYPE)


@pytest.mark.parametrize("stamps, flags, named", [
    ([2**31 * 10**9, 2**31 * 10**9 + 10**8], [], "frames[0].timestamp_ns"),
    ([(2**31 - 1) * 10**9, 10**10 * 10**9], [], "frames[1].timestamp_ns"),
    (None, ["--start-ns", str(3 * 10**18)], "--start-ns 3000000000000000000"),
])
def test_stamps_past_2_to_the_31_seconds_are_one_line(tmp_path, capsys, stamps, flags, named):
    root = tmp_path / "ds"
    write_tiny_dataset(root, stamps_ns=stamps)
    out = tmp_path / "bag"
    assert main(["export", str(root), "--format", "rosbag", "--no-verify", "--out", str(out),
                 *flags]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and named in said[0] and str(LATEST_STAMP_NS) in said[0], said
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_a_sequence_just_inside_the_limit_is_written(tmp_path):
    from rosbags.rosbag1 import Reader

    root = tmp_path / "ds"
    write_tiny_dataset(root, stamps_ns=[LATEST_STAMP_NS - 10**8, LATEST_STAMP_NS])
    out = tmp_path / "bag"
    assert main(["export", str(root), "--format", "rosbag", "--no-verify", "--out",
                 str(out)]) == 0
    with Reader(out / "omnisynth.bag") as reader:
        assert [t for _, t, _ in reader.messages()] == [LATEST_STAMP_NS - 10**8, LATEST_STAMP_NS]


def test_a_rigs_bag_has_every_cameras_topic_stamped_per_pose(rig_dataset, tmp_path):
    """Before: one topic, /cam0/image_raw, with the 9 frames of the 3 cameras on 9 stamps,
    all with frame_id cam0."""
    import json

    from rosbags.rosbag1 import Reader

    from tests.exports.test_euroc import export
    from tests.exports.test_exports import gray, same_gray

    out = tmp_path / "bag"
    export(rig_dataset, "rosbag", out, "--start-ns", "1400000000123456789")
    raw = json.loads((rig_dataset / "dataset.json").read_text())
    names = [c["name"] for c in raw["rig"]["cameras"]]
    store = typestore()
    with Reader(out / "omnisynth.bag") as reader:
        assert sorted((c.topic, c.msgtype) for c in reader.connections) == [
            (f"/cam{k}/image_raw", MSGTYPE) for k in range(len(names))]
        messages = [(c.topic, t, store.deserialize_ros1(data, c.msgtype))
                    for c, t, data in reader.messages()]
    # the sequence's own stamps, shifted by --start-ns as the first is 0 (exports/timing.py)
    stamps = [1400000000123456789 + t for t in sorted({f["timestamp_ns"]
                                                       for f in raw["frames"]})]
    for k, name in enumerate(names):
        mine = [(t, msg) for topic, t, msg in messages if topic == f"/cam{k}/image_raw"]
        frames = [f for f in raw["frames"] if f["camera"] == name]
        assert len(mine) == len(frames) == len(stamps) == 3
        assert [t for t, _ in mine] == stamps  # the same stamps on every topic
        for seq, ((t, msg), frame) in enumerate(zip(mine, frames, strict=True)):
            assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == t
            assert (msg.header.frame_id, msg.header.seq) == (f"cam{k}", seq)
            camera = raw["rig"]["cameras"][k]["camera"]
            assert (msg.width, msg.height, msg.step) == (camera["width"], camera["height"],
                                                         camera["width"])
            image = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.width)
            assert same_gray(image, gray(rig_dataset, frame))
    # written pose by pose: the bag's time never goes back
    assert [t for _, t, _ in messages] == sorted(t for _, t, _ in messages)
    assert "--topics /cam0/image_raw /cam1/image_raw /cam2/image_raw" in (
        out / "README.txt").read_text()


def test_a_rigs_stamps_past_the_limit_name_the_pose_frame(rig_dataset, tmp_path, capsys):
    """The 2**31 s bound (test above) for a rig names the first frame of the pose."""
    import json
    import shutil

    from tests.validate.dataset.test_load import rewrite

    root = tmp_path / "ds"
    shutil.copytree(rig_dataset, root)
    late = 2**31 * 10**9

    def shift(raw: dict) -> None:
        for f in raw["frames"]:
            f["timestamp_ns"] += late if f["id"] == "0002" else 0

    rewrite(root, shift)
    index = next(k for k, f in enumerate(json.loads((root / "dataset.json").read_text())[
        "frames"]) if f["id"] == "0002")
    out = tmp_path / "bag"
    assert main(["export", str(root), "--format", "rosbag", "--no-verify", "--out",
                 str(out)]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and f"frames[{index}].timestamp_ns" in said[0], said
    assert not out.exists()
