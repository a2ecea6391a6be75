"""The records' checks of validate/dataset/verify_full.py on their own: a camera record of
every registry model (only the unified model's has K/D/xi and a Kalibr form), a rig's camera
records and the ``camera`` record that must be the first of them."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from omnisynth.render.cameras import MODELS
from omnisynth.render.dataset_format import camera_record
from omnisynth.validate.dataset.load import camera_from_record
from omnisynth.validate.dataset.verify_full import _record_camera, _rig_cameras
from tests.render.cameras.test_cameras import CASES

ONE_PER_MODEL = {c.camera.MODEL: c.camera for c in reversed(CASES)}  # each model's first case


def test_every_model_has_a_case():
    assert sorted(ONE_PER_MODEL) == sorted(MODELS)


@pytest.mark.parametrize("model", sorted(ONE_PER_MODEL))
def test_the_writers_record_of_every_model_passes_and_gives_its_camera(model):
    camera = ONE_PER_MODEL[model]
    record = camera_record(camera)
    problems = []
    assert _record_camera(record, "camera", problems) == camera and problems == []
    assert camera_from_record(record) == camera  # what the loader reads: the same camera
    assert ("K" in record) == (model == "omnidir")


@pytest.mark.parametrize("model", sorted(set(ONE_PER_MODEL) - {"omnidir"}))
def test_a_non_omnidir_record_with_an_opencv_form_is_refused(model):
    record = camera_record(ONE_PER_MODEL[model])
    record.update({"K": np.eye(3).tolist(), "D": [0, 0, 0, 0], "xi": 1.0})
    problems = []
    _record_camera(record, "rig.cameras[1].camera", problems)
    assert problems == [f"dataset.json: rig.cameras[1].camera: D, K, xi not part of a {model} "
                        "camera's record (K, D, xi and kalibr are the omnidir model's forms)"]
    del record["K"], record["D"], record["xi"], record["frame_convention"]
    problems = []
    _record_camera(record, "camera", problems)
    assert problems == ["dataset.json: camera: missing frame_convention"]


def test_a_kb4_record_names_its_own_parameters():
    record = camera_record(ONE_PER_MODEL["kb4"])
    edits = [
        (("parameters", "fx"), "190", "dataset.json: camera.parameters.fx: "),
        (("parameters", "fu"), 3.0, "dataset.json: camera.parameters: unknown key(s) 'fu'"),
        (("width",), 641, "dataset.json: camera.width: 641, but camera.parameters.width is "
                          "640"),
        (("model",), "kb5", "dataset.json: camera.model: must be one of "),
        (("parameters",), [], "dataset.json: camera.parameters: must be an object"),
    ]
    for path, value, expected in edits:
        edited = copy.deepcopy(record)
        target = edited
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
        problems = []
        _record_camera(edited, "camera", problems)
        assert len(problems) == 1 and problems[0].startswith(expected), (path, problems)


def _rig(*cameras):
    return {"camera": camera_record(cameras[0]),
            "rig": {"cameras": [{"name": f"cam{k}", "folder": f"cam{k}",
                                 "camera": camera_record(c), "T_rig_cam": np.eye(4).tolist()}
                                for k, c in enumerate(cameras)]}}


def test_a_rig_of_mixed_models_is_read_camera_by_camera():
    raw = _rig(ONE_PER_MODEL["kb4"], ONE_PER_MODEL["ds"], ONE_PER_MODEL["omnidir"])
    problems = []
    members = _rig_cameras(raw, problems)
    assert problems == []
    assert [m.camera.MODEL for m in members] == ["kb4", "ds", "omnidir"]
    raw["rig"]["cameras"][1]["camera"]["parameters"]["alpha"] = 1.5  # out of ds's range
    raw["rig"]["cameras"][2]["camera"]["xi"] = 2.0  # a unified camera's forms disagree
    problems = []
    members = _rig_cameras(raw, problems)
    assert members[1].camera is None
    assert [p.split(":")[1].strip() for p in problems] == [
        "rig.cameras[1].camera.parameters.alpha", "rig.cameras[2].camera.K/D/xi"]


def test_the_camera_record_must_be_the_first_rig_cameras():
    raw = _rig(ONE_PER_MODEL["kb4"], ONE_PER_MODEL["ds"])
    problems = []
    _rig_cameras(raw, problems)
    assert problems == []
    raw["camera"] = camera_record(ONE_PER_MODEL["ds"])
    _rig_cameras(raw, problems)
    assert len(problems) == 1 and problems[0].startswith("dataset.json: camera.")
    assert problems[0].endswith("unlike rig.cameras[0].camera (the first camera's record)")


ROLLING = {"time_offset": 0.002, "exposure": 0.0, "shutter": "rolling", "line_delay": 3e-5}


@pytest.mark.parametrize("model", sorted(ONE_PER_MODEL))
def test_a_timed_record_of_every_model_passes(model):
    """The writer's record of a timed camera (render.dataset_format._timed: ``timing`` beside
    the camera's keys) is a record of the model's (its values are FullCheck's, against the
    spec); before, a non-omnidir model's was refused for its ``timing``."""
    from omnisynth.render.dataset_format import timing_record
    from omnisynth.render.spec_types import CameraTiming

    record = {**camera_record(ONE_PER_MODEL[model]),
              "timing": timing_record(CameraTiming(**ROLLING))}
    problems = []
    assert _record_camera(record, "camera", problems) == ONE_PER_MODEL[model]
    assert problems == []


def test_a_timed_rigs_camera_record_is_the_first_cameras_with_its_timing():
    """dataset.json's ``camera`` of a rig whose first camera is timed holds that camera's
    ``timing`` (the rig entry's, beside its camera record): not a difference; a rig camera's
    own record holding one is."""
    from omnisynth.render.dataset_format import timing_record
    from omnisynth.render.spec_types import CameraTiming

    raw = _rig(ONE_PER_MODEL["kb4"], ONE_PER_MODEL["ds"])
    timing = timing_record(CameraTiming(**ROLLING))
    raw["camera"]["timing"] = raw["rig"]["cameras"][0]["timing"] = timing
    problems = []
    _rig_cameras(raw, problems)
    assert problems == []
    raw["rig"]["cameras"][1]["camera"]["timing"] = timing
    _rig_cameras(raw, problems)
    assert problems == ["dataset.json: rig.cameras[1].camera.timing: a rig camera's timing is "
                        "its entry's (rig.cameras[1].timing), not part of its camera record"]


@pytest.mark.parametrize("rate", [200.0, 333.3, 7.0])
def test_the_records_imu_span_is_the_writers_without_simulating(rate):
    """imu_span (render.imu.sample_times at imu_samples' duration) gives the span imu_files
    gives, also at rates whose period is not a whole number of ns."""
    from omnisynth.render.dataset_format import imu_files
    from omnisynth.render.spec import parse_spec
    from omnisynth.validate.dataset.verify_full import imu_span
    from tests.render.test_spec_imu import imu_data

    spec = parse_spec(imu_data({"rate_hz": rate}, frames=4))
    assert imu_span(spec) == imu_files(spec)[1]
