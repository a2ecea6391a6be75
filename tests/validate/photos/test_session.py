"""``omnisynth calibrate`` and ``omnisynth twin`` end to end: on rendered images treated as
photographs (the truth known, so the report can be checked), and on BoofCV's real fisheye
photographs where ../shared holds them."""

import json
import shutil
from pathlib import Path

import pytest

from omnisynth.commands import main

BOOFCV = (Path(__file__).resolve().parents[3] / ".." / "shared" / "real_fisheye"
          / "lessthanoptimal__BoofCV-Data" / "chessboard").resolve()
BOOFCV_TARGET = Path(__file__).resolve().parents[2] / "data" / "real" / "boofcv_chessboard" \
    / "target.yaml"


@pytest.fixture(scope="module")
def photos(calib8_dataset, tmp_path_factory):
    """The calib8 renders as a folder of photographs, one of them a truncated JPEG."""
    root = tmp_path_factory.mktemp("photos")
    for png in sorted((calib8_dataset / "images").glob("*.png")):
        shutil.copy(png, root / png.name)
    (root / "broken.jpg").write_bytes(b"\xff\xd8\xff\xe0" + bytes(200))
    target = root.parent / "board.yaml"
    target.write_text("target_type: 'checkerboard'\ntargetCols: 8\ntargetRows: 6\n"
                      "rowSpacingMeters: 0.05\ncolSpacingMeters: 0.05\n")
    return root, target


@pytest.fixture(scope="module")
def session(photos, tmp_path_factory):
    root, target = photos
    out = tmp_path_factory.mktemp("cal") / "cal"
    code = main(["calibrate", str(root), "--target", str(target), "--out", str(out),
                 "--calibrator", "omnisynth", "--calibrator", "opencv-fisheye",
                 "--format", "kalibr", "--format", "opencv", "--format", "mrcal"])
    assert code == 0
    return out


def test_a_bad_image_among_good_ones_is_reported_and_skipped(session):
    report = json.loads((session / "report.json").read_text())
    assert report["images"]["read"] == 8
    assert [Path(s["image"]).name for s in report["images"]["skipped"]] == ["broken.jpg"]
    assert "skipped" in (session / "report.md").read_text()


def test_calibrations_in_every_format_and_the_truth_recovered(session, calib8_dataset):
    report = json.loads((session / "report.json").read_text())
    truth = json.loads((calib8_dataset / "dataset.json").read_text())["camera"]
    ours = report["calibrations"]["omnisynth"]
    assert ours["status"] == "ok" and ours["views_used"] >= 7
    # 8 views of detected corners: the centre within 2 px (validate's own 8-view runs
    # recover u0, v0 within about 1 px)
    assert abs(ours["u0"] - truth["K"][0][2]) < 2 and abs(ours["v0"] - truth["K"][1][2]) < 2
    for name in ("omnisynth", "opencv-fisheye"):
        files = {f["format"]: f["file"] for f in report["calibrations"][name]["files"]}
        assert set(files) == {"kalibr", "opencv", "mrcal"}
        assert (session / files["kalibr"]).is_file() and (session / files["opencv"]).is_file()
    # the paper's 220-degree lens is no pinhole: mrcal's models it holds without a splined
    # one (OPENCV4/5/8) miss it by far more than 0.5 px, so no mrcal file is written for it
    mrcal = next(f for f in report["calibrations"]["omnisynth"]["files"]
                 if f["format"] == "mrcal")
    assert mrcal["file"] is None and "within 0.5 px" in mrcal["reason"]
    pair = report["agreement"][0]
    assert {pair["a"], pair["b"]} == {"omnisynth", "opencv-fisheye"}
    assert pair["mean_px"] < 1.0  # both fit the same corners: they agree where they were
    assert report["detection"]["classic"]["images_with_view"] >= 7


def test_the_twin_knows_its_true_error(session, tmp_path):
    out = tmp_path / "twin"
    assert main(["twin", str(session), "--out", str(out), "--spp", "4"]) == 0
    twin = json.loads((out / "twin.json").read_text())
    c = twin["comparison"]["omnisynth"]
    # the twin's corners are detected in renders of the recovered camera: its true error is
    # detection noise over its views, a fraction of a pixel; a view whose corners were put in
    # the other of a symmetric board's two orders would make it tens of pixels
    assert c["true_error_covered_mean_px"] < 0.5
    # the twin may lose one view of those it rendered: cv2.findChessboardCorners misses a
    # marginal board at the rim in some noise draws (the twin's frame 0: found in 46 of 60
    # draws of format 1's noise, 0 of 60 of format 2's, 20 of 20 at 16 spp); two lost views
    # would be a matching or board-order fault
    assert twin["views"] >= 7 and c["views"] >= twin["views"] - 1
    assert 0 < c["twin_rms_px"] < 1.0
    report = (session / "report.md").read_text()
    assert "## The twin" in report
    assert json.loads((session / "report.json").read_text())["twin"]["calibrator"] == \
        "omnisynth"
    assert main(["verify", str(out / "render")]) == 0  # the twin's render is a dataset


def test_the_twin_refuses_a_changed_photograph_and_its_own_folder(session, photos, tmp_path,
                                                                   capsys):
    root, _ = photos
    cal = tmp_path / "cal"
    shutil.copytree(session, cal)
    assert main(["twin", str(cal), "--out", str(cal / "twin")]) == 2
    assert "outside the calibration folder" in capsys.readouterr().err
    first = sorted(root.glob("*.png"))[0]
    kept = first.read_bytes()
    try:
        first.write_bytes(kept + b"\0")  # the same picture, other bytes: not what was seen
        assert main(["twin", str(cal), "--out", str(tmp_path / "twin")]) == 2
        assert "changed since calibrate" in capsys.readouterr().err
    finally:
        first.write_bytes(kept)
    assert not (tmp_path / "twin").exists()


def test_out_never_holds_or_sits_in_the_inputs(photos, tmp_path, capsys):
    root, target = photos
    before = sorted(p.name for p in root.iterdir())
    for out in (root, root / "report", target.parent):
        assert main(["calibrate", str(root), "--target", str(target), "--out", str(out),
                     "--overwrite"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("omnisynth: error: --out") and len(err.splitlines()) == 1
    assert sorted(p.name for p in root.iterdir()) == before


def test_every_calibration_failing_is_an_error(photos, tmp_path, capsys):
    root, target = photos
    two = tmp_path / "two"
    two.mkdir()
    for png in sorted(root.glob("*.png"))[:2]:
        shutil.copy(png, two / png.name)
    assert main(["calibrate", str(two), "--target", str(target), "--out",
                 str(tmp_path / "cal"), "--calibrator", "omnisynth"]) == 2
    assert "no calibration succeeded" in capsys.readouterr().err
    assert not (tmp_path / "cal").exists()


@pytest.mark.skipif(not BOOFCV.is_dir(), reason="BoofCV's photographs (../shared) absent")
def test_boofcv_real_photographs(tmp_path):
    out = tmp_path / "cal"
    assert main(["calibrate", str(BOOFCV), "--target", str(BOOFCV_TARGET), "--out", str(out),
                 "--calibrator", "omnisynth", "--calibrator", "opencv-omnidir",
                 "--calibrator", "opencv-fisheye"]) == 0
    report = json.loads((out / "report.json").read_text())
    cal = report["calibrations"]
    assert all(e["status"] == "ok" for e in cal.values())
    unified = max(cal["omnisynth"]["views_used"], cal["opencv-omnidir"]["views_used"])
    assert cal["opencv-fisheye"]["views_used"] >= 0.9 * unified  # issue 21's bar
    assert report["detection"]["classic"]["images_with_view"] >= 24
    assert all(a["mean_px"] < 1.0 for a in report["agreement"])
