"""The ROS1 bag (omnisynth/exports/rosbag.py) holds stamps up to 2**31 s: a later one is a
one-line error naming where it comes from, before anything is written (it was a struct.error
from rosbags' serializer)."""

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
