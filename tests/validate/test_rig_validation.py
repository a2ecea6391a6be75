"""A rig dataset's validation: each camera's report, the rig solver against the truth, scored
result files (validate/rig_validation.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from omnisynth.core.geometry import rotation_about
from omnisynth.validate.dataset.load import load_dataset
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.metrics.rig import truth_extrinsics
from omnisynth.validate.models.camera_files import NamedCamera, write_camera_file
from omnisynth.validate.rig_validation import score_result, validate_rig
from omnisynth.validate.validation import ValidationSettings

RIG_SPEC = """
name = "rig-test"
seed = 5
[[cameras]]
name = "left"
width = 160
height = 120
fu = 217.6
fv = 217.2
u0 = 81.8
v0 = 57.9
xi = 2.9
[[cameras]]
name = "right"
width = 160
height = 120
fu = 216.0
fv = 215.5
u0 = 78.1
v0 = 60.3
xi = 2.85
position = [0.064, 0.001, -0.002]
rotation_deg = [0.5, -1.0, 0.3]
[render]
spp = 1
[[targets]]
id = "board"
inner_corners = [6, 5]
square_size = 0.05
[views]
mode = "around_target"
target = "board"
count = 12
distance = [0.5, 0.8]
"""


@pytest.fixture(scope="module")
def rig_dataset(tmp_path_factory, mitsuba_llvm):
    """Twelve poses of a two-camera rig of unified fisheyes (different intrinsics, a 6.4 cm
    baseline with a small rotation), 160x120 at 1 spp: only the truth corners are used."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec

    folder = tmp_path_factory.mktemp("rig")
    (folder / "rig.toml").write_text(RIG_SPEC)
    out = folder / "dataset"
    write_dataset(load_spec(folder / "rig.toml"), out)
    return out


def _validate(dataset, tmp_path, noise, calibrators=("omnisynth",), **settings):
    out = tmp_path / "report"
    out.mkdir()
    report = validate_rig(dataset, out, ValidationSettings(
        calibrators=list(calibrators) if not settings.get("results") else [], noise=noise,
        **settings))
    return out, report


def test_truth_corners_give_the_true_extrinsics(rig_dataset, tmp_path):
    """The issue's bound: from the truth corners (noise 0) the rig's extrinsics come back to
    1e-3 mm and 1e-4 degrees (the solver converges to rounding, about 1e-10 here)."""
    out, report = _validate(rig_dataset, tmp_path, noise=0.0)
    (pair,) = report["rig"]["pairs"]
    assert report["rig"]["status"] == "ok"
    assert pair["pair"] == "left-right"
    assert pair["translation_error_mm"] < 1e-3
    assert pair["rotation_error_deg"] < 1e-4
    assert abs(pair["true_baseline_mm"] - 1000 * np.linalg.norm([0.064, 0.001, -0.002])) < 1e-9
    for name in ("left", "right"):  # each camera's own report, and the rig-refined intrinsics
        assert json.loads((out / name / "report.json").read_text())["calibrations"]
        assert report["rig"]["cameras"][name]["projection_diff_px"]["mean"] < 1e-4
    text = (out / "report.md").read_text()
    assert "left-right" in text and "[left/report.md](left/report.md)" in text


def test_noisy_corners_err_within_the_predicted_deviation(rig_dataset, tmp_path):
    """With 0.3 px of noise the errors are of the size the covariance predicts: each under
    four predicted standard deviations (RMS of the error's length: a 3-vector's error beyond
    4 sigma has a chance of about 1e-3 under the model), and not zero."""
    _, report = _validate(rig_dataset, tmp_path, noise=0.3, seed=2)
    (pair,) = report["rig"]["pairs"]
    assert 0 < pair["rotation_error_deg"] < 4 * pair["predicted_rotation_std_deg"]
    assert 0 < pair["translation_error_mm"] < 4 * pair["predicted_translation_std_mm"]
    assert 0.2 < report["rig"]["residual_sigma_px"] < 0.4  # the noise: 0.3 px per axis


def _truth(dataset):
    d = load_dataset(dataset)
    return ({m.name: m.camera for m in d.rig},
            truth_extrinsics({m.name: m.T_rig_cam for m in d.rig}))


@pytest.mark.parametrize(("fmt", "reference", "suffix"), [
    ("kalibr", "cam0", ".yaml"),  # T_cn_cnm1
    ("basalt", "imu", ".json"),  # T_imu_cam per camera, here in a body frame 1 m away
    ("opencv", None, ".yaml"),  # a stereo pair: R, T of the right camera in the left's
])
def test_a_rig_result_is_scored_pair_by_pair(rig_dataset, tmp_path, fmt, reference, suffix):
    """A rig file whose second camera is turned by 0.5 degrees and moved by 2 mm scores
    exactly that, whatever the file's reference frame, read back through our readers. basalt
    has no unified model: its cameras are the truth as double sphere, exactly (alpha = 0 is
    the unified model: validate/models/conversion.py's closed form)."""
    from omnisynth.validate.models.conversion import convert

    cameras, extrinsics = _truth(rig_dataset)
    wrong = extrinsics["right"].copy()
    wrong[:3, :3] = rotation_about(np.array([0.0, 1.0, 0.0]), np.radians(0.5)) @ wrong[:3, :3]
    wrong[:3, 3] += [0.002, 0.0, 0.0]
    body = np.eye(4) if fmt != "basalt" else np.array(
        [[0, -1, 0, 1.0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    written = {n: convert(c, "ds").camera if fmt == "basalt" else c for n, c in cameras.items()}
    path = tmp_path / f"rig{suffix}"
    write_camera_file(path, fmt, [
        NamedCamera("cam0", written["left"], cameras["left"].size, body),
        NamedCamera("cam1", written["right"], cameras["right"].size, body @ wrong)],
        reference=reference)
    entry = score_result(path, cameras, extrinsics)
    (pair,) = entry["pairs"]
    assert pair["rotation_error_deg"] == pytest.approx(0.5, abs=1e-6)
    assert pair["translation_error_mm"] == pytest.approx(2.0, abs=1e-6)
    assert entry["format"] == fmt
    assert list(entry["cameras"]) == ["left", "right"]  # matched in order
    assert entry["cameras"]["right"]["projection_diff_px"]["mean"] < 1e-9


def test_a_result_with_another_count_of_cameras_is_refused(rig_dataset, tmp_path):
    cameras, extrinsics = _truth(rig_dataset)
    path = tmp_path / "one.yaml"
    write_camera_file(path, "kalibr", cameras["left"])
    with pytest.raises(ValidationError, match=r"holds 1 camera\(s\) \(cam0\), the rig has 2"):
        score_result(path, cameras, extrinsics)


def test_a_one_camera_dataset_is_not_a_rig(calib8_dataset, tmp_path):
    with pytest.raises(ValidationError, match="not a rig dataset"):
        validate_rig(calib8_dataset, tmp_path, ValidationSettings(calibrators=["omnisynth"]))


def test_only_result_files_score_without_calibrating(rig_dataset, tmp_path):
    """`validate RIG --result FILE` without a calibrator scores the file and calibrates
    nothing (no camera folders, the rig solver skipped, saying why)."""
    cameras, extrinsics = _truth(rig_dataset)
    path = tmp_path / "camchain.yaml"
    write_camera_file(path, "kalibr", [
        NamedCamera("left", cameras["left"], cameras["left"].size, np.eye(4)),
        NamedCamera("right", cameras["right"], cameras["right"].size, extrinsics["right"])],
        reference="cam0")
    out, report = _validate(rig_dataset, tmp_path, noise=None, results=[path])
    assert report["rig"]["status"] == "skipped" and "--result" in report["rig"]["reason"]
    assert sorted(p.name for p in out.iterdir()) == ["report.json", "report.md"]
    (pair,) = report["results"][str(path)]["pairs"]
    assert pair["rotation_error_deg"] < 1e-6 and pair["translation_error_mm"] < 1e-9
    # Kalibr numbers its cameras (cam0, cam1): matched to the rig's in order
    assert report["results"][str(path)]["cameras"]["right"]["file_camera"] == "cam1"


def test_the_validate_command_on_a_rig_prints_each_pair(rig_dataset, tmp_path, capsys):
    from omnisynth.commands import main

    out = tmp_path / "cmd"
    assert main(["validate", str(rig_dataset), "--calibrator", "omnisynth", "--noise", "0",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "rig left-right: rotation error" in printed
    assert (out / "left" / "report.md").is_file() and (out / "report.md").is_file()
    # an earlier rig report, camera folders and all, is replaced without --overwrite
    assert main(["validate", str(rig_dataset), "--calibrator", "omnisynth", "--noise", "0",
                 "--out", str(out)]) == 0


@pytest.fixture(scope="module")
def imu_rig(tmp_path_factory, mitsuba_llvm):
    """tests/exports/conftest.py's three-camera rig as a C2 sequence with an IMU on it."""
    from tests.exports.conftest import write_imu_rig

    return write_imu_rig(tmp_path_factory.mktemp("imu_rig"))


def test_a_camchain_imucam_is_scored_camera_by_camera(imu_rig, tmp_path):
    """Kalibr's camchain-imucam.yaml (T_cam_imu, timeshift_cam_imu) against the truth: the
    export's own truth scores zero; a camera turned by 0.2 degrees about the IMU and a
    timeshift of 3 ms score exactly that."""
    import yaml

    from omnisynth.commands import main
    from omnisynth.core.geometry import invert
    from omnisynth.validate.rig_validation import imu_truth

    assert main(["export", str(imu_rig), "--format", "kalibr", "--out",
                 str(tmp_path / "kalibr")]) == 0
    path = tmp_path / "kalibr" / "camchain-imucam-truth.yaml"
    d = load_dataset(imu_rig)
    truth = {m.name: m.camera for m in d.rig}
    extrinsics = truth_extrinsics({m.name: m.T_rig_cam for m in d.rig})
    imu = imu_truth(d.raw, d.rig)
    entry = score_result(path, truth, extrinsics, imu)
    assert len(entry["camera_imu"]["rows"]) == len(d.rig)
    for row in entry["camera_imu"]["rows"]:
        assert row["rotation_error_deg"] < 1e-6 and row["translation_error_mm"] < 1e-9

    chain = yaml.safe_load(path.read_text())
    t_cam_imu = np.array(chain["cam1"]["T_cam_imu"])
    turn = np.eye(4)
    turn[:3, :3] = rotation_about(np.array([0.0, 0.0, 1.0]), np.radians(0.2))
    chain["cam1"]["T_cam_imu"] = (t_cam_imu @ invert(turn)).tolist()  # camera turned in imu
    chain["cam1"]["timeshift_cam_imu"] = 0.003
    edited = tmp_path / "edited.yaml"
    edited.write_text(yaml.safe_dump(chain))
    rows = {r["camera"]: r for r in score_result(edited, truth, extrinsics, imu)
            ["camera_imu"]["rows"]}
    second = d.rig[1].name
    assert rows[second]["rotation_error_deg"] == pytest.approx(0.2, abs=1e-9)
    assert rows[second]["time_offset_error_ms"] == pytest.approx(3.0, abs=1e-12)
    assert rows[d.rig[0].name]["rotation_error_deg"] < 1e-6
