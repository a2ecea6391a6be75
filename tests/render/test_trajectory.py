"""Sequences (views.mode = "trajectory", render/trajectory.py): TUM files and waypoints,
timestamps in dataset.json, verify and the EuRoC export; the shipped sequence spec."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.core.geometry import quaternion_to_rotation, rigid, rotation_about
from omnisynth.render.poses import look_at
from omnisynth.render.scene import build_frames
from omnisynth.render.spec import load_spec, parse_spec, read_toml
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import LookAt
from omnisynth.render.trajectory import hermite, read_tum, seconds_to_ns, write_tum
from tests.conftest import SCENES

CAMERA = dict(width=80, height=60, fu=108.8, fv=108.5, u0=40.9, v0=29.0, xi=2.916)
"""The paper's camera scaled to 80x60 (render in a fraction of a second a frame)."""


def tum_spec(tmp_path, text: str) -> dict:
    (tmp_path / "walk.tum").write_text(text)
    spec = {"name": "walk", "camera": dict(CAMERA), "render": {"spp": 1, "max_depth": 2},
            "scene": {"environment": 0.0, "room": {"size": [5.0, 3.0, 6.0], "texture_seed": 3},
                      "lights": [{"position": [0.0, -1.1, 0.0], "radius": 0.5,
                                  "radiance": 5.0}]},
            "views": {"mode": "trajectory", "file": "walk.tum"}}
    return spec


def write_toml(path, spec: dict) -> None:
    """A minimal TOML writer for the nested tables these tests use."""
    lines = [f"name = {json.dumps(spec['name'])}"]

    def table(prefix, value):
        scalars = {k: v for k, v in value.items() if not isinstance(v, dict | list)
                   or (isinstance(v, list) and not (v and isinstance(v[0], dict)))}
        lines.append(f"[{prefix}]")
        lines.extend(f"{k} = {json.dumps(v)}" for k, v in scalars.items())
        for k, v in value.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}", v)
            elif isinstance(v, list) and v and isinstance(v[0], dict):
                for item in v:
                    lines.append(f"[[{prefix}.{k}]]")
                    lines.extend(f"{a} = {json.dumps(b)}" for a, b in item.items())

    for key in ("camera", "render", "scene", "views"):
        if key in spec:
            table(key, spec[key])
    path.write_text("\n".join(lines) + "\n")


def walk_poses(n: int) -> tuple[list[int], list[np.ndarray]]:
    """n poses along a curve in the room, turning about y, at uneven 1.3e9 s stamps."""
    stamps = [1_305_031_102_175_304_000 + round(k * 33.4e6) + (k % 2) * 1000 for k in range(n)]
    poses = [rigid(rotation_about(np.array([0.0, 1.0, 0.0]), 0.4 * k),
                   np.array([0.3 * np.sin(k), 0.1, 0.2 * k - 0.5])) for k in range(n)]
    return stamps, poses


def test_tum_text_round_trips_exactly():
    stamps, poses = walk_poses(5)
    read_stamps, read_poses = read_tum(write_tum(stamps, poses), "views.file")
    assert list(read_stamps) == stamps
    for a, b in zip(read_poses, poses, strict=True):
        # the quaternion is printed with every digit, its rotation rebuilt in float64
        np.testing.assert_allclose(a, b, atol=1e-15)


def test_tum_timestamps_are_decimal_seconds_converted_exactly():
    assert seconds_to_ns("1305031102.175304") == 1_305_031_102_175_304_000
    assert seconds_to_ns("0.1") == 100_000_000  # float(0.1) * 1e9 is 100000000.00000001
    assert seconds_to_ns("1e-9") == 1
    line = "1305031102.175304 1.0 2.0 3.0 0.0 0.0 0.7071067811865476 0.7071067811865476"
    stamps, poses = read_tum(f"# a comment\n\n{line}\n", "views.file")
    assert stamps == (1_305_031_102_175_304_000,)
    # qx qy qz qw: a quarter turn about z takes the camera's x axis to the world's y
    np.testing.assert_allclose(poses[0][:3, 0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(poses[0][:3, 3], [1.0, 2.0, 3.0])


@pytest.mark.parametrize(("text", "message"), [
    ("1 0 0 0 0 0 0\n", "views.file line 1: must be 'timestamp tx ty tz qx qy qz qw' "
                        "(8 numbers), got 7 field(s)"),
    ("1 0 0 x 0 0 0 1\n", "views.file line 1: not numbers"),
    ("2 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", "views.file line 2: timestamps must increase"),
    ("1 0 0 0 1 0 0 1\n", "views.file line 1: the quaternion (qx qy qz qw) has norm 1.414"),
    ("1 0 0 nan 0 0 0 1\n", "views.file line 1: coordinates must be finite"),
    ("# nothing\n", "views.file: no poses"),
])
def test_bad_tum_lines_name_the_line(text, message):
    with pytest.raises(SpecError) as err:
        read_tum(text, "views.file")
    assert str(err.value).startswith(message)


def test_the_hermite_spline_passes_through_its_points_with_continuous_velocity():
    times = np.array([0.0, 1.0, 2.5, 3.0])
    points = np.array([[0.0, 0, 0], [1, 2, 0], [2, 0, 1], [4, 1, 1]])
    np.testing.assert_allclose(hermite(times, points, times), points, atol=1e-15)
    h = 1e-6  # one-sided differences at the inner knots agree to O(h) (second derivative ~10)
    for t in times[1:-1]:
        left = (hermite(times, points, np.array([t]))
                - hermite(times, points, np.array([t - h]))) / h
        right = (hermite(times, points, np.array([t + h]))
                 - hermite(times, points, np.array([t]))) / h
        np.testing.assert_allclose(left, right, atol=1e-4)


def test_waypoints_are_sampled_at_the_rate_and_pass_through_the_waypoints():
    spec = load_spec(SCENES / "room_sequence.toml")
    frames = build_frames(spec)
    assert len(frames) == 301  # 10 s at 30 Hz, both ends
    assert [f.timestamp_ns for f in frames[:4]] == [0, 33_333_333, 66_666_667, 100_000_000]
    assert frames[-1].timestamp_ns == 10_000_000_000
    waypoints = read_toml(SCENES / "room_sequence.toml")["views"]["waypoints"]
    for w in waypoints:  # every 1.25 s is a frame (k = 37.5 is not: odd ones are skipped)
        k = round(w["time"] * 30)
        if abs(k - w["time"] * 30) < 1e-9:
            expected = look_at(LookAt(origin=np.array(w["origin"]),
                                      target=np.array(w["target"]),
                                      up=np.array([0.0, -1.0, 0.0])))
            np.testing.assert_allclose(frames[k].T_world_cam, expected, atol=1e-12)
    steps = np.linalg.norm(np.diff([f.T_world_cam[:3, 3] for f in frames], axis=0), axis=1)
    assert steps.max() < 0.05 and steps.min() > 0.01  # smooth: 0.3 to 1.5 m/s, no stops


@pytest.mark.parametrize(("views", "message"), [
    ({"mode": "trajectory"}, "views: a trajectory needs exactly one of views.file"),
    ({"mode": "trajectory", "file": "walk.tum", "rate_hz": 30.0}, "views.rate_hz: only with"),
    ({"mode": "trajectory", "waypoints": [{"time": 0, "origin": [0, 0, 0],
                                           "target": [0, 0, 1]}] * 2, "rate_hz": 30.0},
     "views.waypoints[1].time: must be greater than the previous waypoint's (0 s), got 0"),
    ({"mode": "trajectory", "waypoints": [{"time": 0, "origin": [0, 0, 0],
                                           "target": [0, 0, 1]}]}, "views.rate_hz: required"),
    ({"mode": "trajectory", "file": "missing.tum"}, "views.file: cannot read"),
    ({"mode": "trajectory", "file": "a\x00b"}, "views.file: must be a file name (relative to the "
                                               "spec's folder, no NUL byte), got 'a\\x00b'"),
])
def test_bad_trajectory_fields_name_the_field(tmp_path, views, message):
    spec = tum_spec(tmp_path, "1 0 0 0 0 0 0 1\n")
    spec["views"] = views
    with pytest.raises(SpecError) as err:
        parse_spec(spec, base=tmp_path)
    assert str(err.value).startswith(message)


@pytest.fixture(scope="module")
def tum_dataset(tmp_path_factory, mitsuba_llvm):
    root = tmp_path_factory.mktemp("tum")
    stamps, poses = walk_poses(4)
    spec = tum_spec(root, write_tum(stamps, poses))
    write_toml(root / "walk.toml", spec)
    out = root / "ds"
    assert main(["render", str(root / "walk.toml"), "--out", str(out)]) == 0
    return out, stamps, poses


@pytest.mark.slow
def test_a_tum_sequence_keeps_its_timestamps_and_poses_and_verifies(tum_dataset, tmp_path):
    from omnisynth.validate.dataset.verify import verify_dataset

    out, stamps, poses = tum_dataset
    data = json.loads((out / "dataset.json").read_text())
    assert [f["timestamp_ns"] for f in data["frames"]] == stamps
    for frame, pose in zip(data["frames"], poses, strict=True):
        np.testing.assert_allclose(frame["T_world_cam"], pose, atol=1e-15)
    assert list(data["inputs"]) == ["walk.tum"]
    # the dataset carries its trajectory: it verifies away from the spec and the TUM file
    moved = tmp_path / "moved"
    shutil.copytree(out, moved)
    assert verify_dataset(moved) == []
    data["frames"][2]["timestamp_ns"] += 1
    (moved / "dataset.json").write_text(json.dumps(data))
    assert verify_dataset(moved) == [
        f"dataset.json: frames[2] (0002).timestamp_ns: {stamps[2] + 1} is not the spec's "
        f"timestamp ({stamps[2]} ns)"]


def test_an_edited_trajectory_changes_the_run_key(tmp_path):
    from omnisynth.render.dataset_format import run_key

    stamps, poses = walk_poses(3)
    a = parse_spec(tum_spec(tmp_path, write_tum(stamps, poses)), base=tmp_path)
    b = parse_spec(tum_spec(tmp_path, write_tum([*stamps[:2], stamps[2] + 1], poses)),
                   base=tmp_path)
    assert run_key(a, {}) != run_key(b, {})  # same poses, one timestamp 1 ns later


def test_the_euroc_export_stamps_images_and_ground_truth_with_the_sequence(tum_dataset,
                                                                            tmp_path):
    out, stamps, poses = tum_dataset
    euroc = tmp_path / "euroc"
    assert main(["export", str(out), "--format", "euroc", "--out", str(euroc)]) == 0
    cam0 = euroc / "mav0" / "cam0"
    rows = (cam0 / "data.csv").read_text().splitlines()[1:]
    assert rows == [f"{t},{t}.png" for t in stamps]
    assert sorted(p.name for p in (cam0 / "data").iterdir()) == sorted(f"{t}.png"
                                                                        for t in stamps)
    truth = (euroc / "mav0" / "state_groundtruth_estimate0" / "data.csv").read_text()
    lines = truth.splitlines()
    assert lines[0].startswith("#timestamp, p_RS_R_x [m]")
    for line, t, pose in zip(lines[1:], stamps, poses, strict=True):
        values = line.split(",")
        assert int(values[0]) == t and len(values) == 17
        np.testing.assert_allclose([float(v) for v in values[1:4]], pose[:3, 3], atol=1e-15)
        rotation = quaternion_to_rotation(np.array([float(v) for v in values[4:8]]))
        np.testing.assert_allclose(rotation, pose[:3, :3], atol=1e-15)
    rate = float((cam0 / "sensor.yaml").read_text().split("rate_hz: ")[1].split()[0])
    assert rate == pytest.approx(1e9 / np.median(np.diff(stamps)))


def in_child(code: str, timeout: float = 60.0) -> str:
    """The stdout of ``code`` run by this Python in a child with at most 2 GiB of address
    space and ``timeout`` seconds: a hang or a runaway allocation fails the test instead of
    stopping the test run (a hang raises subprocess.TimeoutExpired, the child is killed)."""
    import resource
    import subprocess
    import sys

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))

    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


READ_TUM_IN_CHILD = """
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.trajectory import read_tum
try:
    read_tum({text!r}, "views.file")
    print("accepted")
except SpecError as err:
    print(err)
"""


@pytest.mark.parametrize("stamp", ["1e999990", "1e10000000", "1e-999999999", "-1", "inf",
                                   "nan", "1" * 100, "10000000000.000000001"])
def test_a_timestamp_out_of_range_is_refused_before_its_exact_value_is_built(stamp):
    """1e999990 hung (its exact nanoseconds, a million-digit integer, were built before the
    range check) and 1e10000000 raised decimal.Overflow; both are now one line at once (the
    child's 20 s are far above the milliseconds it takes). 1e-999999999 is 0 s (in range),
    and the next stamp, 1 s, follows it."""
    text = f"{stamp} 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n"
    line = in_child(READ_TUM_IN_CHILD.format(text=text), timeout=20).strip()
    if stamp == "1e-999999999":
        assert line == "accepted"
    else:
        assert line.startswith("views.file line 1: timestamp must be a number of seconds in "
                               "[0, 1e+10], got "), line
        assert len(line) < 200


def test_a_fifo_or_a_device_as_the_trajectory_is_refused_without_reading_it(tmp_path):
    """A FIFO hung the spec's reading (open blocks for a writer) and /dev/zero read until the
    memory ran out (its st_size is 0); both are one line naming views.file."""
    import os

    os.mkfifo(tmp_path / "fifo.tum")
    for name in ("fifo.tum", "/dev/zero"):
        spec = tum_spec(tmp_path, "1 0 0 0 0 0 0 1\n")
        spec["views"]["file"] = name
        code = ("from pathlib import Path\nfrom omnisynth.render.spec import parse_spec\n"
                "from omnisynth.render.spec_fields import SpecError\n"
                f"try:\n    parse_spec({spec!r}, base=Path({str(tmp_path)!r}))\n"
                "except SpecError as err:\n    print(err)\n")
        line = in_child(code, timeout=30).strip()
        assert line.startswith("views.file: cannot read ") and line.endswith(
            ": not a regular file"), line


def test_a_long_trajectory_reports_progress_while_it_is_read_and_interpolated(monkeypatch,
                                                                              capsys):
    """A million-frame trajectory was silent for over a minute; past PROGRESS_AFTER (here 0 steps)
    reading the TUM file, interpolating waypoints and computing the truth each report."""
    from omnisynth.render import spec_fields

    for loop in spec_fields.PROGRESS_AFTER:
        monkeypatch.setitem(spec_fields.PROGRESS_AFTER, loop, 0)
    stamps, poses = walk_poses(50)
    read_tum(write_tum(stamps, poses), "views.file")
    lines = capsys.readouterr().err.splitlines()
    assert lines[-1].startswith("reading views.file: 51/51 line (100 %)"), lines  # + header
    build_frames(load_spec(SCENES / "room_sequence.toml"))
    lines = capsys.readouterr().err.splitlines()
    assert any(x.startswith("interpolating views.waypoints: 301/301 frame") for x in lines)
    assert lines[-1].startswith("computing the frames' truth: 301/301 frame"), lines


# ---------------------------------------------------------------------------------------------
# views.interpolation: "catmull-rom" (the default, unchanged) or "bspline" (render/spline.py)
# ---------------------------------------------------------------------------------------------


def _room_views(**changes) -> dict:
    data = read_toml(SCENES / "room_sequence.toml")
    data["views"].update(changes)
    return data


def test_catmull_rom_is_the_default_and_keeps_the_interpolated_poses_bit_for_bit():
    from omnisynth.render.spec import INTERPOLATIONS
    from omnisynth.render.trajectory import interpolate

    assert INTERPOLATIONS[0] == "catmull-rom"
    spec = load_spec(SCENES / "room_sequence.toml")
    views = spec.views
    assert views.interpolation == "catmull-rom" and views.spline is None
    stamps, poses = interpolate([w for w in _waypoints(read_toml(
        SCENES / "room_sequence.toml"))], 30.0)
    assert views.timestamps_ns == stamps
    assert all(np.array_equal(a, b) for a, b in zip(views.poses, poses, strict=True))
    explicit = parse_spec(_room_views(interpolation="catmull-rom"))
    assert all(np.array_equal(a, b) for a, b in zip(explicit.views.poses, poses, strict=True))


def _waypoints(data: dict) -> list:
    from omnisynth.render.spec_types import Waypoint

    return [Waypoint(time=w["time"], view=LookAt(
        origin=np.array(w["origin"], dtype=float), target=np.array(w["target"], dtype=float),
        up=np.array(w.get("up", [0, -1, 0]), dtype=float))) for w in data["views"]["waypoints"]]


def test_bspline_poses_are_the_splines_and_follow_the_waypoints_curve():
    from omnisynth.render.dataset_format import run_key
    from omnisynth.render.spec import DEFAULT_KNOT_S

    c1 = load_spec(SCENES / "room_sequence.toml")
    spec = parse_spec(_room_views(interpolation="bspline"))
    views = spec.views
    assert views.interpolation == "bspline" and views.timestamps_ns == c1.views.timestamps_ns
    assert views.spline.knot_ns == round(DEFAULT_KNOT_S * 1e9)
    expected = views.spline.poses(np.array(views.timestamps_ns))
    assert all(np.array_equal(a, b) for a, b in zip(views.poses, expected, strict=True))
    # near the C1 curve: DEFAULT_KNOT_S's documented 0.07 mm and 0.002 degrees on this loop
    offsets = [np.linalg.norm(a[:3, 3] - b[:3, 3]) for a, b in zip(views.poses, c1.views.poses,
                                                                   strict=True)]
    assert 1e-7 < max(offsets) < 1e-4
    turns = [np.degrees(np.arccos(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1) / 2, -1, 1)))
             for a, b in zip(views.poses, c1.views.poses, strict=True)]
    assert max(turns) < 0.005
    assert run_key(spec, {}) != run_key(c1, {})


def test_bspline_fitted_to_a_tum_file_keeps_its_stamps(tmp_path):
    stamps, poses = walk_poses(8)
    data = tum_spec(tmp_path, write_tum(stamps, poses))
    data["views"].update(interpolation="bspline", knot_s=0.02)  # finer than the 33 ms poses
    views = parse_spec(data, base=tmp_path).views
    assert views.timestamps_ns == tuple(stamps) and views.spline.start_ns == stamps[0]
    expected = views.spline.poses(np.array(stamps))
    assert all(np.array_equal(a, b) for a, b in zip(views.poses, expected, strict=True))
    # more control points than poses: the fit passes through them (the smoothing's 1e-9 aside)
    for got, pose in zip(views.poses, poses, strict=True):
        np.testing.assert_allclose(got, pose, atol=1e-6)


@pytest.mark.parametrize(("changes", "message"), [
    ({"interpolation": "linear"}, "views.interpolation: must be one of catmull-rom, bspline, got "
                                  "'linear'"),
    ({"knot_s": 0.1}, 'views.knot_s: only with interpolation = "bspline"'),
    ({"interpolation": "bspline", "knot_s": 0.0}, "views.knot_s: must be a number in [0.001, "
                                                  "60.0], got 0.0"),
    ({"interpolation": "bspline", "knot_s": "fast"}, "views.knot_s: must be a number in"),
])
def test_bad_interpolation_fields_name_the_field(changes, message):
    with pytest.raises(SpecError) as err:
        parse_spec(_room_views(**changes))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_a_one_pose_tum_file_cannot_be_a_bspline(tmp_path):
    data = tum_spec(tmp_path, "1 0 0 0 0 0 0 1\n")
    data["views"]["interpolation"] = "bspline"
    with pytest.raises(SpecError, match='views.file: interpolation = "bspline" needs at least '
                                        "2 poses, got 1"):
        parse_spec(data, base=tmp_path)
