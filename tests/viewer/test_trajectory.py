"""The camera-centre views: one marker per frame, metres kept square, the axes' directions."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np

from omnisynth.viewer import trajectory

NS = {"s": "http://www.w3.org/2000/svg"}


def raw(centres, axis=(0.0, 0.0, 1.0), timestamps=False):
    frames = []
    for k, c in enumerate(centres):
        pose = np.eye(4)
        pose[:3, 2] = axis
        pose[:3, 3] = c
        frame = {"id": f"{k:04d}", "T_world_cam": pose.tolist(), "targets": [
            {"id": "board", "object_points": [[0, 0, 0], [0.35, 0, 0], [0.35, 0.25, 0],
                                              [0, 0.25, 0]]}]}
        if timestamps:
            frame["timestamp_ns"] = k
        frames.append(frame)
    return {"frames": frames, "targets": [{"id": "board", "T_world_target": np.eye(4).tolist()}]}


def dots(svg):
    root = ET.fromstring(svg)
    return [(float(c.get("cx")), float(c.get("cy")))
            for c in root.findall(".//s:g[@class='cam']/s:circle", NS)]


def test_one_marker_per_frame_numbered_in_order_and_the_board_drawn():
    views = trajectory.views(raw([[0, 0, -0.5], [0.3, 0.1, -0.4], [-0.2, -0.1, -0.6]]))
    for svg in views.values():
        root = ET.fromstring(svg)
        cams = root.findall(".//s:g[@class='cam']", NS)
        assert [g.get("data-frame") for g in cams] == ["0", "1", "2"]
        assert len(root.findall(".//s:polygon[@class='target']", NS)) == 1
        assert root.find(".//s:polyline[@class='path']", NS) is None  # not a sequence


def test_top_view_x_right_z_up_front_view_y_down():
    """Top view: larger x to the right, larger z up the page; front view: larger y down."""
    views = trajectory.views(raw([[0, 0, 0], [1, 0, 0], [0, 1, 1]]))
    top, front = dots(views["top"]), dots(views["front"])
    assert top[1][0] > top[0][0] and top[2][1] < top[0][1]  # x right; z up (page y smaller)
    assert front[2][1] > front[0][1]  # y down the page


def test_metres_are_square():
    """Equal aspect: a metre along x and along z is the same length on the page."""
    top = dots(trajectory.views(raw([[0, 0, 0], [2, 0, 0], [0, 0, 1]]))["top"])
    assert abs((top[1][0] - top[0][0]) / 2 - (top[0][1] - top[2][1])) < 0.2


def test_a_sequence_is_joined_and_ticks_are_labelled():
    svg = trajectory.views(raw([[0, 0, 0], [1, 0, 0.5], [2, 0, 0]], timestamps=True))["top"]
    root = ET.fromstring(svg)
    assert root.find(".//s:polyline[@class='path']", NS) is not None
    labels = [t.text for t in root.findall(".//s:text[@class='tick']", NS)]
    assert len(labels) >= 4 and all(re.fullmatch(r"-?[0-9.e+-]+", t) for t in labels)
