"""``omnisynth validate`` on a small rendered dataset, and calibrations made elsewhere."""

from __future__ import annotations

import json

import pytest
import yaml

from omnisynth.commands import main
from omnisynth.render.cameras import ORIFL190
from omnisynth.validate.models.results import read_result, write_opencv_yaml


@pytest.fixture(scope="module")
def small_dataset(calib8_dataset):
    return calib8_dataset


def _report(folder):
    return json.loads((folder / "report.json").read_text())


@pytest.mark.slow
def test_validate_writes_report_with_every_field(small_dataset, tmp_path, capsys):
    out = tmp_path / "report"
    code = main(["validate", str(small_dataset), "--calibrator", "omnisynth",
                 "--calibrator", "omnisynth-free", "--calibrator", "opencv-omnidir",
                 "--out", str(out), "--compare-detectors",
                 "--expect-xi", "2.916", "--xi-tol", "0.1"])
    assert code == 0, capsys.readouterr().err
    report = _report(out)
    entry = report["calibrations"]["omnisynth"]
    for key in ("status", "xi", "fu", "fv", "u0", "v0", "s", "D", "errors", "rms_px",
                "projection_diff_px", "pose_errors", "seconds", "std"):
        assert key in entry, key
    assert entry["status"] == "ok" and abs(entry["errors"]["xi"]) < 0.1
    assert set(entry["projection_diff_px"]) >= {"mean", "max"}
    assert len(entry["pose_errors"]) == entry["views_used"]
    # OpenCV's all-free solve runs on these views and is judged the same way; its xi trades
    # off against k1 (measured: xi 1.19, k1 -0.47), so it is judged by how it maps pixels:
    # measured rms 0.15 px (detector noise ~0.1 px) and mean projection difference 0.79 px
    opencv = report["calibrations"]["opencv-omnidir"]
    assert opencv["status"] == "ok", opencv.get("reason")
    assert opencv["rms_px"] < 0.5 and opencv["projection_diff_px"]["mean"] < 2.0
    free = report["calibrations"]["omnisynth-free"]
    assert set(free["xi_profile"]) == {"all-free", "fixed-distortion"}
    assert isinstance(free["xi_trusted"], bool) and len(free["xi_profile_interval"]) == 2
    assert set(report["detection"]) == {"classic", "sb"}  # --compare-detectors
    assert report["check"]["passed"] is True
    for name in ("report.md", "residuals.png", "error_vs_angle.png", "r_theta.png",
                 "xi_profile.png", "uncertainty.png"):
        assert (out / name).is_file(), name
    assert "| omnisynth | ok |" in (out / "report.md").read_text()
    # our calibrators report a projection-uncertainty map; OpenCV's do not
    for name in ("omnisynth", "omnisynth-free"):
        u = report["calibrations"][name]["uncertainty"]
        sigma = u["sigma_px"]
        assert 0 < sigma["centre"] <= sigma["mean"] * 3 and sigma["mean"] <= sigma["max"]
        assert 0 < u["seen_fraction"] < 1
        assert set(u["honesty"]["seen"]) >= {"within_1_sigma", "within_2_sigma", "pixels"}
    assert "uncertainty" not in report["calibrations"]["opencv-omnidir"]
    assert "## Projection uncertainty" in (out / "report.md").read_text()


def test_expect_xi_miss_gives_non_zero_exit(small_dataset, tmp_path):
    code = main(["validate", str(small_dataset), "--noise", "0.2", "--calibrator",
                 "opencv-omnidir-fixed", "--out", str(tmp_path), "--expect-xi", "1.0",
                 "--xi-tol", "0.05"])
    assert code == 1
    assert _report(tmp_path)["check"]["passed"] is False


def test_result_files_with_wrong_xi_or_shifted_centre_are_reported(small_dataset, tmp_path):
    wrong_xi = tmp_path / "wrong_xi.yaml"
    write_opencv_yaml(wrong_xi, ORIFL190.with_params({"xi": 2.6}))
    shifted = tmp_path / "camchain.yaml"
    kalibr = ORIFL190.with_params({"u0": ORIFL190.u0 + 4.0}).to_kalibr()
    shifted.write_text(yaml.safe_dump({"cam0": kalibr}))
    exact = tmp_path / "exact.json"
    exact.write_text(json.dumps({"camera": ORIFL190.to_dict()}))
    out = tmp_path / "r"
    assert main(["validate", str(small_dataset), "--result", str(wrong_xi), "--result",
                 str(shifted), "--result", str(exact), "--out", str(out)]) == 0
    results = _report(out)["results"]
    bad_xi, bad_centre, good = results[str(wrong_xi)], results[str(shifted)], results[str(exact)]
    assert abs(bad_xi["errors"]["xi"] + 0.316) < 1e-9
    assert bad_xi["projection_diff_px"]["max"] > 5.0
    assert abs(bad_centre["errors"]["u0"] - 4.0) < 1e-9
    assert abs(bad_centre["projection_diff_px"]["mean"] - 4.0) < 0.01  # a pure shift
    assert good["projection_diff_px"]["max"] < 1e-6


def test_result_readers_round_trip(tmp_path):
    cam = ORIFL190.with_params({"k1": -0.01, "p2": 0.001})
    path = tmp_path / "cv.yaml"
    write_opencv_yaml(path, cam)
    assert read_result(path, 640, 480) == cam
    path = tmp_path / "kalibr.yaml"
    path.write_text(yaml.safe_dump({"cam0": cam.to_kalibr()}))
    assert read_result(path, 640, 480) == cam


@pytest.mark.parametrize(("content", "message"), [
    ("cam0: {camera_model: pinhole, intrinsics: [1, 2, 3, 4]}", "camera_model: expected 'omni'"),
    ("just text", "not a calibration"),
    ("%YAML:1.0\nK: 3\n", "missing"),
    ('{"camera": {"fu": -1}}', "malformed"),
])
def test_malformed_result_files_give_one_clear_message(small_dataset, tmp_path, capsys, content,
                                                       message):
    suffix = ".json" if content.startswith("{") else ".yaml"
    path = tmp_path / f"bad{suffix}"
    path.write_text(content)
    assert main(["validate", str(small_dataset), "--result", str(path), "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("omnisynth: error: ") and message in err and "Traceback" not in err


def test_missing_inputs(tmp_path, capsys):
    assert main(["validate", str(tmp_path)]) == 2
    assert "dataset.json: not found" in capsys.readouterr().err
    (tmp_path / "frames").mkdir()
    assert main(["validate", str(tmp_path)]) == 2
    assert "render did not finish" in capsys.readouterr().err
    assert main(["validate", str(tmp_path), "--result", str(tmp_path / "none.yaml")]) == 2


@pytest.mark.slow
def test_the_default_report_goes_beside_the_dataset_and_truth_corners_detect_nothing(
        small_dataset, tmp_path, capsys, monkeypatch):
    """Without --out the report is ``DATASET-report`` next to the dataset, which stays what
    render wrote (it still verifies in full); with --noise (truth corners) no image detector
    runs, and without --compare-detectors only the calibrated detector does."""
    import shutil

    from omnisynth.validate.dataset.verify import verify_dataset
    from omnisynth.validate.detection import observe

    dataset = tmp_path / "calib8"
    shutil.copytree(small_dataset, dataset)
    before = sorted(p.relative_to(dataset) for p in dataset.rglob("*"))
    ran = []
    real = observe.detect_view

    def counting(gray, truth, cols, rows, detector):
        ran.append(detector)
        return real(gray, truth, cols, rows, detector)

    monkeypatch.setattr(observe, "detect_view", counting)
    assert main(["validate", str(dataset), "--calibrator", "omnisynth", "--noise", "0.3"]) == 0
    assert ran == []
    report = _report(tmp_path / "calib8-report")
    assert report["detection"] == {} and report["calibrations"]["omnisynth"]["status"] == "ok"
    assert sorted(p.relative_to(dataset) for p in dataset.rglob("*")) == before
    assert verify_dataset(dataset) == []
    out = tmp_path / "classic"
    assert main(["validate", str(dataset), "--calibrator", "omnisynth", "--out", str(out)]) == 0
    assert set(ran) == {"classic"} and list(_report(out)["detection"]) == ["classic"]
    ran.clear()
    assert main(["validate", str(dataset), "--calibrator", "omnisynth", "--out",
                 str(tmp_path / "both"), "--compare-detectors"]) == 0
    assert set(ran) == {"classic", "sb"}
    assert list(_report(tmp_path / "both")["detection"]) == ["classic", "sb"]
    capsys.readouterr()


def _numbers_alike(a, b, path=""):
    """Equal structures; floats equal to 1e-9 relative (a worker adds with one BLAS and one
    OpenCV thread: the registry measured 1e-13); run times left out."""
    if isinstance(a, dict):
        keys = set(a) - {"seconds", "timings"}
        assert keys == set(b) - {"seconds", "timings"}, path
        for k in keys:
            _numbers_alike(a[k], b[k], f"{path}/{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _numbers_alike(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-12), path
    else:
        assert a == b, path


@pytest.mark.slow
def test_calibrators_and_figures_side_by_side_give_the_serial_report(small_dataset, tmp_path,
                                                                    monkeypatch):
    """The worker processes (calibrators in waves, figures side by side) against everything
    inline in one process (``OMNISYNTH_WORKERS=0``): the same report and the same figures,
    and where the time went."""
    names = ["--calibrator", "omnisynth", "--calibrator", "omnisynth-free",
             "--calibrator", "opencv-omnidir-fixed"]
    assert main(["validate", str(small_dataset), *names, "--out", str(tmp_path / "pool"),
                 "--no-verify"]) == 0
    monkeypatch.setenv("OMNISYNTH_WORKERS", "0")
    assert main(["validate", str(small_dataset), *names, "--out", str(tmp_path / "inline"),
                 "--no-verify"]) == 0
    pooled, inline = _report(tmp_path / "pool"), _report(tmp_path / "inline")
    _numbers_alike(inline, pooled)
    assert pooled["plots"] == inline["plots"] and len(pooled["plots"]) >= 5
    for name in pooled["plots"]:
        assert (tmp_path / "pool" / name).stat().st_size > 10_000
    times = pooled["timings"]
    assert set(times) == {"detection_s", "calibration_s", "figures_s", "figures_wall_s"}
    assert set(times["figures_s"]) == set(pooled["plots"])
    assert "Times (wall): detection" in (tmp_path / "pool" / "report.md").read_text()
