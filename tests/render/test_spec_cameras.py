"""A spec's cameras (render/spec_cameras.py): ``[camera]`` of any registry model, a rig of
``[[cameras]]`` (names, poses in the rig), and every bad camera table refused with one line
naming the field. :func:`rig_data` is the small two-camera rig other tests render."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_cameras import MAX_RIG_CAMERAS, RESERVED_NAMES
from omnisynth.render.spec_fields import SpecError

LEFT = {"name": "left", "width": 64, "height": 48, "fu": 87.0, "fv": 87.0, "xi": 2.9,
        "u0": 31.5, "v0": 23.5}
"""A 64 x 48 omnidir camera (the shipped ORIFL190's field of view on a tiny sensor)."""
RIGHT = {"name": "right", "width": 48, "height": 40, "fu": 65.0, "fv": 72.0, "xi": 2.9,
         "u0": 23.5, "v0": 19.5, "position": [0.064, 0.0, 0.0], "rotation_deg": [0.0, 5.0, 0.0]}
"""Another size (48 x 40) and intrinsics, 64 mm to the right and turned 5 degrees: a
size, an intrinsic or a pose taken from the wrong camera shows."""


def rig_data(cameras: list[dict] | None = None, noise: bool = True, count: int = 2) -> dict:
    """A spec (as parse_spec takes it) of a rig (default: LEFT and RIGHT) seeing a board from
    ``count`` random rig poses at 1 spp; ``noise``: a noise model, so that each frame's PNG
    depends on its random stream."""
    data = {"name": "tiny-rig", "seed": 3,
            "cameras": copy.deepcopy(cameras if cameras is not None else [LEFT, RIGHT]),
            "render": {"spp": 1},
            "targets": [{"id": "board", "inner_corners": [6, 5], "square_size": 0.05}],
            "views": {"mode": "around_target", "target": "board", "count": count,
                      "distance": [0.6, 0.8]}}
    if noise:
        data["response"] = {"noise": {"full_well": 2000.0, "read_noise": 2.0}}
    return data


def one_camera_data() -> dict:
    """rig_data's spec with its first camera as ``[camera]`` (no rig)."""
    data = rig_data()
    camera = data.pop("cameras")[0]
    del camera["name"]
    data["camera"] = camera
    return data


def test_a_rig_parses_with_names_models_and_poses():
    spec = parse_spec(rig_data())
    assert [m.name for m in spec.rig] == ["left", "right"]
    assert spec.camera == spec.rig[0].camera and spec.frame_cameras == spec.rig
    assert spec.rig[1].camera.size == (48, 40) and spec.rig[1].camera.fv == 72.0
    assert np.array_equal(spec.rig[0].T_rig_cam, np.eye(4))
    pose = spec.rig[1].T_rig_cam
    assert np.allclose(pose[:3, 3], [0.064, 0, 0])
    angle = np.degrees(np.arccos(pose[0, 0]))  # a turn about y: R[0, 0] = cos(angle)
    assert angle == pytest.approx(5.0) and pose[0, 2] > 0  # +5 deg about y: R[0, 2] = sin


def test_default_names_and_a_pose_matrix():
    first, second = (dict(LEFT), dict(LEFT))
    del first["name"], second["name"]
    pose = np.eye(4)
    pose[:3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]  # 90 degrees about y
    pose[:3, 3] = [0.1, 0.0, -0.02]
    second["T_rig_cam"] = pose.tolist()
    spec = parse_spec(rig_data([first, second]))
    assert [m.name for m in spec.rig] == ["cam0", "cam1"]
    assert np.array_equal(spec.rig[1].T_rig_cam, pose)


def test_a_one_camera_spec_takes_a_model_and_has_no_rig():
    spec = parse_spec(one_camera_data())
    assert spec.rig is None and spec.camera.MODEL == "omnidir"
    assert [m.name for m in spec.frame_cameras] == [""]
    data = one_camera_data()
    data["camera"]["model"] = "omnidir"  # the default, said
    assert parse_spec(data).camera == spec.camera


def _cameras(*changes):
    """rig_data with each (camera index, key, value) set (value None deletes the key)."""
    data = rig_data()
    for k, key, value in changes:
        if value is None:
            del data["cameras"][k][key]
        else:
            data["cameras"][k][key] = value
    return data


def _with_both():
    data = rig_data()
    data["camera"] = {k: v for k, v in LEFT.items() if k != "name"}
    return data


def _with_neither():
    data = rig_data()
    del data["cameras"]
    return data


def _too_many():
    camera = {k: v for k, v in LEFT.items() if k != "name"}
    return rig_data([camera] * (MAX_RIG_CAMERAS + 1))


SKEWED = np.eye(4)
SKEWED[0, 1] = 0.01  # a shear: R^T R - I is 0.01 off
NOT_LAST_ROW = np.eye(4)
NOT_LAST_ROW[3, 0] = 0.5
MIRROR = np.diag([1.0, 1.0, -1.0, 1.0])  # orthonormal, det -1

BAD = [
    ("both", _with_both, ("spec", "[camera]", "[[cameras]]", "not both")),
    ("neither", _with_neither, ("spec", "[camera]", "[[cameras]]", "neither")),
    ("empty", lambda: rig_data([]), ("cameras", "non-empty")),
    ("not-a-list", lambda: {**rig_data(), "cameras": {"name": "a"}}, ("cameras",)),
    ("not-a-table", lambda: rig_data([LEFT, 3]), ("cameras[1]", "table")),
    ("too-many", _too_many, ("cameras", str(MAX_RIG_CAMERAS), str(MAX_RIG_CAMERAS + 1))),
    ("duplicate-name", lambda: _cameras((1, "name", "left")), ("cameras[1].name", "'left'")),
    ("reserved-name", lambda: _cameras((0, "name", "images")), ("cameras[0].name", "images")),
    ("name-with-slash", lambda: _cameras((0, "name", "a/b")), ("cameras[0].name", "a/b")),
    ("name-dotdot", lambda: _cameras((0, "name", "..")), ("cameras[0].name",)),
    ("name-number", lambda: _cameras((1, "name", 7)), ("cameras[1].name", "7")),
    ("name-too-long", lambda: _cameras((1, "name", "c" * 33)), ("cameras[1].name", "32")),
    ("name-empty", lambda: _cameras((1, "name", "")), ("cameras[1].name",)),
    ("non-rigid", lambda: _cameras((1, "position", None), (1, "rotation_deg", None),
                                   (1, "T_rig_cam", SKEWED.tolist())),
     ("cameras[1].T_rig_cam", "rigid")),
    ("last-row", lambda: _cameras((1, "position", None), (1, "rotation_deg", None),
                                  (1, "T_rig_cam", NOT_LAST_ROW.tolist())),
     ("cameras[1].T_rig_cam", "0 0 0 1")),
    ("mirror", lambda: _cameras((1, "position", None), (1, "rotation_deg", None),
                                (1, "T_rig_cam", MIRROR.tolist())),
     ("cameras[1].T_rig_cam", "det -1 (a reflection)")),
    ("T-3-rows", lambda: _cameras((0, "T_rig_cam", np.eye(4)[:3].tolist())),
     ("cameras[0].T_rig_cam", "4 rows")),
    ("T-row-of-3", lambda: _cameras((0, "T_rig_cam", [[1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0],
                                                      [0, 0, 0, 1]])),
     ("cameras[0].T_rig_cam[0]",)),
    ("T-nan", lambda: _cameras((0, "T_rig_cam", [[float("nan")] * 4] * 4)),
     ("cameras[0].T_rig_cam",)),
    ("T-and-position", lambda: _cameras((1, "T_rig_cam", np.eye(4).tolist())),
     ("cameras[1]", "T_rig_cam", "position", "not both")),
    ("position-2", lambda: _cameras((1, "position", [0.1, 0.0])), ("cameras[1].position",)),
    ("rotation-string", lambda: _cameras((1, "rotation_deg", "5")),
     ("cameras[1].rotation_deg",)),
    ("bad-model", lambda: _cameras((0, "model", "fisheye")),
     ("cameras[0].model", "fisheye", "omnidir", "kb4")),
    ("model-number", lambda: _cameras((1, "model", 3)), ("cameras[1].model",)),
    ("missing-parameter", lambda: _cameras((1, "fu", None)), ("cameras[1]", "fu", "missing")),
    ("unknown-key", lambda: _cameras((1, "focal", 3.0)), ("cameras[1]", "focal")),
    ("parameter-of-another-model", lambda: _cameras((0, "model", "kb4")),
     ("cameras[0]", "unknown", "fu")),
    ("negative-focal", lambda: _cameras((1, "fu", -65.0)), ("cameras[1].fu",)),
    ("width-zero", lambda: _cameras((1, "width", 0)), ("cameras[1].width",)),
    ("sees-nothing", lambda: _cameras((1, "u0", 5000.0)), ("cameras[1]", "valid region")),
]


@pytest.mark.parametrize(("make", "named"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_camera_table_is_one_line_naming_the_field(make, named):
    with pytest.raises(SpecError) as err:
        parse_spec(make())
    message = str(err.value)
    assert "\n" not in message and message.strip() == message
    for part in named:
        assert part in message, message


def test_every_reserved_name_is_refused():
    for name in sorted(RESERVED_NAMES):
        with pytest.raises(SpecError, match=r"cameras\[0\]\.name"):
            parse_spec(_cameras((0, "name", name)))


# -- time: time_offset, exposure, shutter, line_delay -------------------------------------------

def timed_data(camera_extra: dict, rig: bool = False, interpolation: str = "bspline") -> dict:
    """A three-frame bspline sequence (tests/render/test_frame_renderer.py: moving_spec) with
    ``camera_extra`` in its [camera] table, or in a one-camera [[cameras]] rig."""
    from tests.render.test_frame_renderer import moving_spec

    data = moving_spec(camera_extra)
    data["views"]["interpolation"] = interpolation
    if rig:
        data["cameras"] = [data.pop("camera")]
    return data


def test_the_time_fields_are_read_in_seconds_and_rounded_to_the_ns():
    from omnisynth.render.spec_types import CameraTiming

    spec = parse_spec(timed_data({"time_offset": -0.0031234567891, "exposure": 0.002,
                                  "shutter": "rolling", "line_delay": 3.2e-5}))
    assert spec.camera_timing == CameraTiming(time_offset=-0.003123457, exposure=0.002,
                                              shutter="rolling", line_delay=3.2e-5)
    rig = parse_spec(timed_data({"exposure": 0.001}, rig=True))
    assert rig.frame_cameras[0].timing.exposure == 0.001
    assert parse_spec(timed_data({})).camera_timing.trivial


@pytest.mark.parametrize(("extra", "message"), [
    ({"time_offset": 2.0}, r"camera\.time_offset: must be a number in \[-1.0, 1.0\]"),
    ({"exposure": -1e-3}, r"camera\.exposure: must be a number in \[0.0, 0.1\]"),
    ({"exposure": "1ms"}, r"camera\.exposure: must be a number"),
    ({"shutter": "curtain"}, r"camera\.shutter: must be one of global, rolling"),
    ({"shutter": "rolling"}, r"camera\.line_delay: required with shutter = \"rolling\""),
    ({"shutter": "rolling", "line_delay": 0.0}, r"camera\.line_delay: must be a number in \(0"),
    ({"shutter": "rolling", "line_delay": 1e-3}, r"camera\.line_delay: must be a number in"),
    ({"line_delay": 1e-5}, r"camera\.line_delay: only with shutter = \"rolling\""),
])
def test_a_bad_time_field_is_one_line_naming_it(extra, message):
    with pytest.raises(SpecError, match=message) as err:
        parse_spec(timed_data(extra))
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("rig", [False, True])
def test_time_needs_a_bspline_trajectory(rig):
    where = r"cameras\[0\]" if rig else "camera"
    with pytest.raises(SpecError, match=where + r': time_offset, exposure and a rolling shutter '
                       r'need views.mode = "trajectory" with interpolation = "bspline"'):
        parse_spec(timed_data({"exposure": 1e-3}, rig=rig, interpolation="catmull-rom"))
    parse_spec(timed_data({"exposure": 0.0, "shutter": "global"}, rig=rig,
                          interpolation="catmull-rom"))  # the defaults need nothing
