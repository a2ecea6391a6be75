"""Bad input to validate, motion, fit and navigate is one line (``omnisynth: error: ...``,
exit 2) naming the flag, field or file, raised before any detection, calibration, fitting or
rendering; calibration files carry their image size (issue 9, items 4 and 6)."""

from __future__ import annotations

import json
import re
import shutil

import pytest
import yaml

from omnisynth.commands import main, parser
from omnisynth.render.cameras import ORIFL190
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.results import read_calibration, read_result, write_opencv_yaml
from omnisynth.validate.records import CalibrationResult
from omnisynth.validate.validation import _write_calibration
from tests.conftest import SCENES

BIG = ORIFL190.scaled(1280, 960)


def _error(capsys, code: int, *named: str) -> str:
    """The one stderr line of a refused command; every string of ``named`` is in it."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("omnisynth: error: "), err
    assert "Traceback" not in err
    for text in named:
        assert text in lines[0], (text, lines[0])
    return lines[0]


def _never(name: str):
    def called(*_args, **_kwargs):
        raise AssertionError(f"{name} ran although the input was wrong")
    return called


@pytest.fixture
def no_long_work(monkeypatch):
    """Detection, calibration, fitting and rendering fail the test if they start."""
    from omnisynth.navigation import views
    from omnisynth.validate import validation
    from omnisynth.validate.calibrators import registry
    from omnisynth.validate.detection import observe
    from omnisynth.validate.report import fit as fit_report

    monkeypatch.setattr(observe, "observe", _never("detection"))
    monkeypatch.setattr(validation, "observe", _never("detection"))
    monkeypatch.setattr(registry, "run", _never("calibration"))
    monkeypatch.setattr(fit_report, "fit_report", _never("fitting"))
    monkeypatch.setattr(views, "teach", _never("rendering"))
    monkeypatch.setattr(views, "view_renderer", _never("rendering"))


def _verify_off(command: str) -> list[str]:
    """``--no-verify`` where the subcommand has it (an edited dataset.json is the point)."""
    sub = parser()._subparsers._group_actions[0].choices[command]
    return ["--no-verify"] if "--no-verify" in sub.format_usage() else []


# ---------------------------------------------------------------------------------------------
# calibration files: their image size
# ---------------------------------------------------------------------------------------------


def test_opencv_yaml_written_by_omnisynth_reads_back_with_its_size(tmp_path):
    path = tmp_path / "cv.yaml"
    write_opencv_yaml(path, BIG)
    assert read_calibration(path, "--result", (640, 480)) == (BIG, (1280, 960))
    assert read_result(path, 1280, 960) == BIG


def test_calibration_json_written_by_validate_states_its_size(tmp_path):
    _write_calibration(tmp_path, CalibrationResult(name="x", status="ok", camera=BIG))
    path = tmp_path / "calibration_x.json"
    data = json.loads(path.read_text())
    assert (data["camera"]["width"], data["camera"]["height"]) == (1280, 960)
    assert (data["opencv"]["width"], data["opencv"]["height"]) == (1280, 960)
    assert read_result(path, 1280, 960) == BIG
    opencv_only = tmp_path / "opencv.json"
    opencv_only.write_text(json.dumps(data["opencv"]))
    assert read_calibration(opencv_only, "--result", (640, 480)) == (BIG, (1280, 960))


def test_a_calibration_json_of_another_model_reads_back(tmp_path):
    # validate's calibration_<name>.json of a registry model that is not unified (an OpenCV
    # fisheye here) is the camera-file writer's omnisynth JSON: ``camera show`` and
    # ``--result`` read it back, parameters and size
    from omnisynth.render.cameras.kannala_brandt import KannalaBrandtCamera
    from omnisynth.validate.models.camera_files import read_camera_file

    kb4 = KannalaBrandtCamera(width=640, height=480, fx=222.4, fy=221.9, cx=327.4, cy=231.9,
                              k1=-0.04, k2=-0.006, k3=-0.001, k4=0.0002)
    name = _write_calibration(tmp_path, CalibrationResult(name="opencv-fisheye", status="ok",
                                                          camera=kb4))
    back = read_camera_file(tmp_path / name).cameras
    (camera,) = [c.camera for c in back.values()]
    assert camera.MODEL == "kb4" and camera.size == (640, 480)
    assert camera.params().tolist() == kb4.params().tolist()


def test_kalibr_resolution_is_the_size_and_a_sizeless_file_takes_the_datasets(tmp_path):
    path = tmp_path / "camchain.yaml"
    path.write_text(yaml.safe_dump({"cam0": BIG.to_kalibr()}))
    assert read_calibration(path, "--result", (640, 480)) == (BIG, (1280, 960))
    sizeless = {k: v for k, v in ORIFL190.to_kalibr().items() if k != "resolution"}
    path.write_text(yaml.safe_dump({"cam0": sizeless}))
    assert read_calibration(path, "--result", (640, 480)) == (ORIFL190, None)
    assert read_result(path, 640, 480) == ORIFL190


@pytest.mark.parametrize("writer", ["opencv", "json", "kalibr"])
def test_another_size_is_refused_or_scaled(tmp_path, writer):
    path = tmp_path / ("cal.json" if writer == "json" else "cal.yaml")
    if writer == "opencv":
        write_opencv_yaml(path, BIG)
    elif writer == "json":
        path.write_text(json.dumps({"camera": BIG.to_dict()}))
    else:
        path.write_text(yaml.safe_dump({"cam0": BIG.to_kalibr()}))
    with pytest.raises(ValidationError, match=r"--result .*cal\.\w+: calibrated for 1280x960 "
                       r"images, the dataset's are 640x480 \(pass --scale-calibration"):
        read_result(path, 640, 480)
    scaled = read_result(path, 640, 480, scale=True)
    assert scaled.size == (640, 480)
    assert scaled.fu == pytest.approx(BIG.fu / 2) and scaled.fv == pytest.approx(BIG.fv / 2)
    assert scaled.u0 == pytest.approx((BIG.u0 + 0.5) / 2 - 0.5)
    assert scaled.v0 == pytest.approx((BIG.v0 + 0.5) / 2 - 0.5)
    assert scaled.xi == BIG.xi
    assert scaled.to_dict() == pytest.approx(ORIFL190.to_dict())


# ---------------------------------------------------------------------------------------------
# read_result: every malformed file is one line naming the flag and the file
# ---------------------------------------------------------------------------------------------

KALIBR = ORIFL190.to_kalibr()
MALFORMED = {
    "list.json": (b"[1, 2]", "expected a JSON object"),
    "scalar.json": (b"3.5", "expected a JSON object"),
    "list.yaml": (b"- 1\n- 2\n", "expected a mapping"),
    "scalar.yaml": (b"42\n", "expected a mapping"),
    "binary.yaml": (bytes(range(256)), "not a text file"),
    "latin1.yaml": ("xi: 2.9  # \u00e9".encode("latin-1"), "not a text file"),
    "empty.yaml": (b"", "empty file"),
    "blank.json": (b"  \n", "empty file"),
    "bad.json": (b"{nope", "not valid JSON"),
    "bad.yaml": (b"a: [1, 2\n", "not valid YAML"),
    "missing.json": (json.dumps({"camera": {"fu": 800.0}}).encode(), "missing required key"),
    "missing_d.json": (json.dumps({"K": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "xi": 1}).encode(),
                       "D: missing"),
    "string.json": (json.dumps({"camera": {**ORIFL190.to_dict(), "fu": "870.6"}}).encode(),
                    "camera.fu: expected a number, got '870.6'"),
    "bool.json": (json.dumps({"camera": {**ORIFL190.to_dict(), "xi": True}}).encode(),
                  "camera.xi: expected a number, got True"),
    "nan.json": (b'{"camera": {"width": 640, "height": 480, "fu": NaN, "fv": 1, "u0": 1, '
                 b'"v0": 1, "xi": 1}}', "camera.fu: must be a finite number"),
    "inf.json": (b'{"K": [[Infinity, 0, 0], [0, 1, 0], [0, 0, 1]], "D": [0, 0, 0, 0], '
                 b'"xi": 1}', "K[0][0]: must be a finite number"),
    "width.json": (json.dumps({"camera": {**ORIFL190.to_dict(), "width": "640"}}).encode(),
                   "camera.width: expected an integer"),
    "kalibr4.yaml": (yaml.safe_dump({"cam0": {**KALIBR, "intrinsics": KALIBR["intrinsics"][:4]}})
                     .encode(), "cam0.intrinsics: expected a list of 5 numbers"),
    "kalibr_str.yaml": (yaml.safe_dump({"cam0": {**KALIBR, "intrinsics": [
        "2.916", *KALIBR["intrinsics"][1:]]}}).encode(), "cam0.intrinsics[0]: expected a number"),
    "kalibr_nan.yaml": (b"cam0: {camera_model: omni, intrinsics: [.nan, 870.6, 868.3, 327.4, "
                        b"231.9], resolution: [640, 480]}\n", "must be a finite number"),
    "kalibr_res.yaml": (yaml.safe_dump({"cam0": {**KALIBR, "resolution": [640]}}).encode(),
                        "cam0.resolution: expected [width, height]"),
    "kalibr_model.yaml": (b"cam0: {camera_model: pinhole, intrinsics: [1, 2, 3, 4]}\n",
                          "camera_model: expected 'omni'"),
    "cv_missing.yaml": (b"%YAML:1.0\nK: 3\n", "missing D, xi"),
    "cv_garbage.yaml": (b"%YAML:1.0\n: : : [[[\n", "not valid OpenCV FileStorage"),
    "cv_xi.yaml": (b"%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
                   b"   data: [ 800., 0., 320., 0., 800., 240., 0., 0., 1. ]\n"
                   b"D: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n"
                   b"   data: [ 0., 0., 0., 0. ]\nxi: \"2.5\"\n", "xi: must be a number"),
}


@pytest.mark.parametrize("name", MALFORMED)
def test_malformed_result_file_is_one_line_naming_flag_and_file(name, tmp_path, capsys,
                                                                 calib8_dataset, no_long_work):
    content, message = MALFORMED[name]
    path = tmp_path / name
    path.write_bytes(content)
    out = tmp_path / "report"
    code = main(["validate", str(calib8_dataset), "--result", str(path), "--out", str(out)])
    _error(capsys, code, f"--result {path}:", message)
    assert not out.exists()


def test_readers_name_the_flag_they_are_given(tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("")
    with pytest.raises(ValidationError, match=r"^--calibration .*empty\.yaml: empty file"):
        read_result(path, 640, 480, flag="--calibration")


# ---------------------------------------------------------------------------------------------
# validate
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("flags", "named"), [
    (["--calibrator", "omnisynth", "--expect-xi", "2.9", "--check", "nope"], "--check"),
    (["--calibrator", "omnisynth", "--expect-xi", "2.9", "--check", "opencv-omnidir"],
     "--check: 'opencv-omnidir' is not among the calibrators run"),
    (["--result", "x.yaml", "--expect-xi", "2.9", "--check", "omnisynth"], "--check"),
    (["--xi-tol", "0"], "--xi-tol"), (["--xi-tol", "-1"], "--xi-tol"),
    (["--xi-tol", "nan"], "--xi-tol"), (["--xi-tol", "inf"], "--xi-tol"),
    (["--noise", "-0.1"], "--noise"), (["--noise", "nan"], "--noise"),
    (["--noise", "inf"], "--noise"),
    (["--loss-scale", "0"], "--loss-scale"), (["--loss-scale", "nan"], "--loss-scale"),
    (["--loss-scale", "inf"], "--loss-scale"),
    (["--expect-xi", "nan"], "--expect-xi"), (["--expect-xi", "inf"], "--expect-xi"),
    (["--expect-xi", "-1"], "--expect-xi"),
    (["--seed", "-1", "--noise", "0.1"], "--seed"),
    (["--result", "no_such.yaml"], "--result no_such.yaml: no such file"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_validate_flags_are_checked_before_detection(flags, named, calib8_dataset, tmp_path,
                                                     capsys, no_long_work):
    out = tmp_path / "report"
    code = main(["validate", str(calib8_dataset), *flags, "--out", str(out)])
    _error(capsys, code, named)
    assert not out.exists()


def test_validate_refuses_a_result_of_another_size_before_detection(calib8_dataset, tmp_path,
                                                                    capsys, no_long_work):
    path = tmp_path / "big.yaml"
    write_opencv_yaml(path, BIG)
    out = tmp_path / "report"
    code = main(["validate", str(calib8_dataset), "--result", str(path), "--out", str(out)])
    _error(capsys, code, f"--result {path}: calibrated for 1280x960 images, the dataset's are "
           "640x480 (pass --scale-calibration to scale it)")
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# motion
# ---------------------------------------------------------------------------------------------


def _edited_table3(table3_dataset, tmp_path, edit):
    copy = tmp_path / "table3"
    shutil.copytree(table3_dataset, copy)
    data = json.loads((copy / "dataset.json").read_text())
    data["motions"] = edit(data["motions"])
    (copy / "dataset.json").write_text(json.dumps(data))
    return copy


def _drop(key):
    return lambda motions: [{k: v for k, v in m.items() if k != key} for m in motions]


def _set(key, value):
    return lambda motions: [{**m, key: value} for m in motions]


@pytest.mark.parametrize(("edit", "named"), [
    (_drop("first"), "motions[0]: missing first"),
    (_drop("second"), "motions[0]: missing second"),
    (_drop("name"), "motions[0]: missing name"),
    (_drop("T_cam1_cam2"), "motions[0]: missing T_cam1_cam2"),
    (_set("first", 0), "motions[0].first: expected a frame id"),
    (_set("second", "9999"), "motions[0].second: expected a frame id"),
    (_set("name", 3), "motions[0].name"),
    (_set("T_cam1_cam2", "identity"), "motions[0].T_cam1_cam2"),
    (_set("T_cam1_cam2", [[1, 0, 0], [0, 1, 0], [0, 0, 1]]), "motions[0].T_cam1_cam2"),
    (_set("translation_direction", [1, "0", 0]), "motions[0].translation_direction"),
    (lambda motions: [*motions, motions[0]], "motions[3].name"),  # a duplicate name
    (lambda motions: ["a"], "motions[0]: expected an object"),
    (lambda motions: {"a": motions[0]}, "no 'motions' list"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_malformed_motions_are_refused_before_detection(edit, named, table3_dataset, tmp_path,
                                                        capsys, no_long_work):
    folder = _edited_table3(table3_dataset, tmp_path, edit)
    code = main(["motion", str(folder), *_verify_off("motion"), "--out", str(tmp_path / "m")])
    _error(capsys, code, f"{folder}/dataset.json: ", named)


def test_motion_calibration_file_is_read_before_detection(table3_dataset, tmp_path, capsys,
                                                          no_long_work):
    big = tmp_path / "big.yaml"
    write_opencv_yaml(big, BIG)
    empty = tmp_path / "empty.json"
    empty.write_text("")
    for arg, named in ((str(big), f"--calibration {big}: calibrated for 1280x960"),
                       (str(empty), f"--calibration {empty}: empty file"),
                       ("nothing.yaml", "--calibration: 'nothing.yaml' is neither")):
        out = tmp_path / "m"
        code = main(["motion", str(table3_dataset), "--calibration", arg, "--out", str(out)])
        _error(capsys, code, named)
        assert not out.exists()


def test_motion_scales_a_calibration_with_scale_calibration(table3_dataset, tmp_path, capsys):
    big = tmp_path / "big.yaml"
    write_opencv_yaml(big, BIG)
    out = tmp_path / "m"
    assert main(["motion", str(table3_dataset), "--calibration", str(big),
                 "--scale-calibration", "--detector", "truth", "--out", str(out)]) == 0
    camera = json.loads((out / "motion.json").read_text())["camera"]
    assert camera == pytest.approx(ORIFL190.to_dict())


# ---------------------------------------------------------------------------------------------
# fit
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["inf", "nan", "-1", "0", "1e6"])
def test_fit_max_rp_out_of_range(value, tmp_path, capsys, no_long_work):
    out = tmp_path / "fit"
    code = main(["fit", "--out", str(out), "--max-rp", value])
    _error(capsys, code, "--max-rp: must be a number in (0, 100]")
    assert not out.exists()


def _sizeless_yaml(path):
    path.write_text(yaml.safe_dump({"cam0": {k: v for k, v in ORIFL190.to_kalibr().items()
                                             if k != "resolution"}}))
    return path


def test_fit_camera_without_a_size_needs_resolution(tmp_path, capsys, no_long_work):
    path = _sizeless_yaml(tmp_path / "sizeless.yaml")
    out = tmp_path / "fit"
    code = main(["fit", "--out", str(out), "--camera", str(path)])
    _error(capsys, code, f"--camera {path}: has no image size; pass --resolution WxH")
    assert not out.exists()


def test_fit_resolution_gives_a_sizeless_camera_its_size(tmp_path, capsys, monkeypatch):
    from omnisynth.validate.report import fit as fit_report

    seen = []

    def fake_report(out, camera, source, max_rp):
        seen.append(camera)
        (out / "fit.md").write_text("fit\n")

    monkeypatch.setattr(fit_report, "fit_report", fake_report)
    path = _sizeless_yaml(tmp_path / "sizeless.yaml")
    assert main(["fit", "--out", str(tmp_path / "fit"), "--camera", str(path),
                 "--resolution", "1280x960"]) == 0
    assert seen[0].size == (1280, 960) and seen[0].fu == ORIFL190.fu


@pytest.mark.parametrize(("flags", "named"), [
    (["--resolution", "800x600"], "--resolution 800x600: ORIFL190-3"),
    (["--resolution", "0x480"], "--resolution: width and height must be in [1, 65536]"),
    (["--resolution", "640x100000"], "--resolution: width and height must be in [1, 65536]"),
    (["--camera", "BIG", "--resolution", "640x480"],
     "--resolution 640x480: BIG is calibrated for 1280x960 images"),
    (["--camera", "no_such.yaml"], "--camera no_such.yaml: no such file"),
    (["--camera", "EMPTY"], "--camera EMPTY: empty file"),
    (["--camera", "DIR"], "--camera DIR: DIR/dataset.json: not found"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_fit_inputs_are_checked_before_fitting(flags, named, tmp_path, capsys, no_long_work):
    big, empty = tmp_path / "big.yaml", tmp_path / "empty.yaml"
    write_opencv_yaml(big, BIG)
    empty.write_text("")
    names = {"BIG": str(big), "EMPTY": str(empty), "DIR": str(tmp_path)}
    flags = [names.get(f, f) for f in flags]
    for key, value in names.items():
        named = named.replace(key, value)
    out = tmp_path / "fit"
    _error(capsys, main(["fit", "--out", str(out), *flags]), named)
    assert not out.exists()


# ---------------------------------------------------------------------------------------------
# navigate and its spec
# ---------------------------------------------------------------------------------------------

NAV_TEXT = (SCENES / "navigation.toml").read_text()


def _nav_spec(tmp_path, step_resolution=None, extra=""):
    text = NAV_TEXT
    if step_resolution is not None:
        text = re.sub(r"step_resolution = \[320, 240\]", f"step_resolution = {step_resolution}",
                      text)
        assert step_resolution in text
    path = tmp_path / "nav.toml"
    path.write_text(extra + text)
    return path


@pytest.mark.parametrize("value", ["[320]", "[320, 240, 1]", '["320", 240]', "[true, 240]",
                                   '"320x240"', "320", "[]", "[4, 240]", "[320.0, 240]"])
def test_navigation_step_resolution_is_checked(value, tmp_path, capsys, no_long_work):
    spec = _nav_spec(tmp_path, step_resolution=value)
    out = tmp_path / "nav"
    _error(capsys, main(["navigate", str(spec), "--out", str(out)]),
           "navigation.step_resolution")
    assert not out.exists()


@pytest.mark.parametrize(("field", "value"), [
    ("camera_height", "-1"), ("camera_height", '"0.4"'), ("keys", "1"), ("keys", "true"),
    ("key_spacing", "nan"), ("teach_step", "inf"), ("start", "[0, 0]"),
    ("segments", '[[1.2, "0"]]'), ("start_offset", "[0.3]"), ("speed", "0"), ("dt", "-0.2"),
    ("kp", "-1"), ("kd", '"12"'), ("point_noise_px", "-0.2"), ("min_points", "4"),
    ("min_points", "12.5"), ("step_spp", "0"), ("step_spp", "100000"),
])
def test_every_navigation_field_is_checked(field, value, tmp_path, capsys, no_long_work):
    text, count = re.subn(rf"^{field} = .*$", f"{field} = {value}", NAV_TEXT, flags=re.M)
    assert count == 1, field
    spec = tmp_path / "nav.toml"
    spec.write_text(text)
    _error(capsys, main(["navigate", str(spec), "--out", str(tmp_path / "nav")]), field)


@pytest.mark.parametrize(("flags", "named"), [
    (["--keys", "1"], "--keys: must be an integer in [2, 1000], got 1"),
    (["--keys", "9"], "--keys: 9 key images"),
    (["--variant", "nope"], "--variant: must be one of"),
    (["--calibration", "no_such.yaml"], "--calibration no_such.yaml: no such file"),
    (["--calibration", "BIG"], "--calibration BIG: calibrated for 1280x960 images, the spec's "
                               "camera images are 640x480 (pass --scale-calibration"),
], ids=lambda v: " ".join(v) if isinstance(v, list) else "")
def test_navigate_flags_are_checked_before_rendering(flags, named, tmp_path, capsys,
                                                     no_long_work):
    big = tmp_path / "big.yaml"
    write_opencv_yaml(big, BIG)
    flags = [str(big) if f == "BIG" else f for f in flags]
    out = tmp_path / "nav"
    code = main(["navigate", str(SCENES / "navigation.toml"), "--out", str(out), *flags])
    _error(capsys, code, named.replace("BIG", str(big)))
    assert not out.exists()


def test_navigate_reads_a_scaled_calibration_before_rendering(tmp_path, capsys, no_long_work):
    big = tmp_path / "big.yaml"
    write_opencv_yaml(big, BIG)
    with pytest.raises(AssertionError, match="rendering ran"):  # the file was accepted
        main(["navigate", str(SCENES / "navigation.toml"), "--out", str(tmp_path / "nav"),
              "--calibration", str(big), "--scale-calibration"])


def test_a_navigation_spec_with_views_is_refused(tmp_path, capsys, no_long_work):
    spec = _nav_spec(tmp_path, extra='views = {mode = "list", frames = []}\n')
    _error(capsys, main(["navigate", str(spec), "--out", str(tmp_path / "nav")]),
           "views: not part of a navigation spec")
