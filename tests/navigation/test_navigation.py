"""Visual navigation (Section V): the unicycle, the error conventions, a shortened closed loop."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.navigation import load_navigation_spec, navigate
from omnisynth.navigation.robot import RobotPose, relative_errors, step_unicycle
from tests.conftest import SCENES

NAV = SCENES / "navigation.toml"


def test_unicycle_integration_is_exact():
    start = RobotPose(0.2, -0.1, 0.3)
    exact = step_unicycle(start, 0.1, 0.5, 2.0)
    pose = start
    for _ in range(20000):  # fine Euler steps converge to the arc
        pose = RobotPose(pose.x + 0.1 * 1e-4 * math.sin(pose.phi),
                         pose.z + 0.1 * 1e-4 * math.cos(pose.phi), pose.phi + 0.5 * 1e-4)
    assert abs(pose.x - exact.x) < 1e-5 and abs(pose.z - exact.z) < 1e-5
    assert abs(pose.phi - exact.phi) < 1e-12


def test_error_conventions():
    key = RobotPose(0.0, 0.0, 0.0)
    y, theta, longitudinal = relative_errors(RobotPose(0.3, -1.0, math.radians(10)), key)
    assert (y, longitudinal) == pytest.approx((0.3, -1.0)) and theta == pytest.approx(
        math.radians(10))
    turned = RobotPose(0.0, 0.0, math.pi / 2)  # heading +x: the key's right is -z
    y, _, longitudinal = relative_errors(RobotPose(0.0, -0.2, math.pi / 2), turned)
    assert y == pytest.approx(0.2) and longitudinal == pytest.approx(0.0)


@pytest.mark.slow
def test_shortened_route_regulates_errors_before_the_key(tmp_path):
    out = tmp_path / "nav"
    assert main(["navigate", str(NAV), "--out", str(out), "--keys", "2"]) == 0
    report = json.loads((out / "navigation.json").read_text())
    assert report["status"] == "arrived"
    assert len(report["key_errors"]) == 1
    key = report["key_errors"][0]
    assert abs(key["y_m"]) < 0.03 and abs(key["theta_deg"]) < 2.0
    assert report["rms_y_error_m"] < 0.01 and report["rms_theta_error_deg"] < 0.5
    for name in ("trajectory.png", "errors.png", "views.gif", "navigation.md"):
        assert (out / name).is_file(), name
    memory = json.loads((out / "memory" / "dataset.json").read_text())  # a dataset
    assert memory["key_images"] == ["0000", "0004"] and len(memory["frames"]) == 5


@pytest.mark.slow
def test_lost_key_image_stops_and_keeps_the_trajectory(tmp_path, capsys):
    text = NAV.read_text().replace("min_points = 12", "min_points = 400")
    spec_path = tmp_path / "nav.toml"
    spec_path.write_text(text)
    out = tmp_path / "nav"
    assert main(["navigate", str(spec_path), "--out", str(out), "--keys", "2"]) == 1
    report = json.loads((out / "navigation.json").read_text())
    assert report["status"] == "lost" and "lost" in report["message"]
    assert "min_points" in capsys.readouterr().out


def test_losing_points_mid_route(tmp_path):
    """Posters removed from the second key image's view: the loop stops there, not later."""
    spec = load_navigation_spec(NAV, keys=3)
    result = navigate(spec, spec.dataset.camera)
    assert result.status == "arrived"
    strict = dataclasses.replace(load_navigation_spec(NAV, keys=3), min_points=130)
    lost = navigate(strict, strict.dataset.camera)
    assert lost.status == "lost" and lost.steps  # some progress, then a clear stop
    assert "lost at t =" in lost.message


def test_bad_navigation_spec(tmp_path, capsys):
    spec_path = tmp_path / "nav.toml"
    spec_path.write_text(NAV.read_text().replace("keys = 4", "keys = 40"))
    assert main(["navigate", str(spec_path), "--out", str(tmp_path / "o")]) == 2
    assert "route.keys: 40 key images" in capsys.readouterr().err


def test_detecting_tracker_finds_the_near_poster_where_it_projects(tmp_path, mitsuba_llvm):
    import cv2

    from omnisynth.navigation import DetectingTracker, SimulatedTracker
    from omnisynth.navigation.robot import camera_pose
    from omnisynth.render.dataset import write_dataset

    spec = load_navigation_spec(NAV, keys=2)
    memory = write_dataset(spec.dataset, tmp_path)
    frame = memory["frames"][-1]  # the second key image, 0.25 m steps: frame 0004
    gray = cv2.imread(str(tmp_path / frame["image"]), cv2.IMREAD_GRAYSCALE)
    pose = camera_pose(spec.key_poses()[1], spec.camera_height)
    detected = DetectingTracker(spec, render_gray=None).corners(pose, gray=gray)
    exact = dataclasses.replace(spec, point_noise_px=0.0)
    truth = SimulatedTracker(exact, np.random.default_rng(0)).corners(pose)
    assert {k[0] for k in detected} == {"p2"}  # the poster 0.6 m ahead; the far ones are slivers
    errors = [float(np.linalg.norm(detected[k] - truth[k])) for k in detected]
    assert len(errors) == 35 and max(errors) < 0.5
