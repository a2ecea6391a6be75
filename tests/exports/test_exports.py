"""Exports read back the way the other tools read them (rosbags for the bag; basalt's and Kalibr's
rules for the EuRoC folder, cited in omnisynth/exports/euroc.py)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.core.geometry import quaternion_to_rotation


def gray(dataset, frame) -> np.ndarray:
    """The frame's gray image by the luma formula the export states (Y = 0.299 R + 0.587 G +
    0.114 B), compared to within one level: OpenCV computes it in fixed point."""
    bgr = cv2.imread(str(dataset / frame["image"])).astype(np.float64)
    return 0.114 * bgr[..., 0] + 0.587 * bgr[..., 1] + 0.299 * bgr[..., 2]


def same_gray(image: np.ndarray, expected: np.ndarray) -> bool:
    return image.shape == expected.shape and np.abs(image - expected).max() <= 1.0


def test_the_bag_reads_back_with_rosbags_byte_identical_and_stamped(room_dataset, tmp_path):
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    out = tmp_path / "bag"
    clock = ["--rate", "10", "--start-ns", "1400000000123456789"]
    assert main(["export", str(room_dataset), "--format", "rosbag", "--out", str(out),
                 *clock]) == 0
    euroc = tmp_path / "euroc"
    assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(euroc),
                 *clock]) == 0
    frames = json.loads((room_dataset / "dataset.json").read_text())["frames"]
    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(out / "omnisynth.bag") as reader:
        assert [(c.topic, c.msgtype) for c in reader.connections] == [
            ("/cam0/image_raw", "sensor_msgs/msg/Image")]
        messages = [(t, store.deserialize_ros1(raw, c.msgtype))
                    for c, t, raw in reader.messages()]
    assert len(messages) == len(frames) == 3
    for k, ((t, msg), frame) in enumerate(zip(messages, frames, strict=True)):
        expected_t = 1400000000123456789 + k * 100_000_000  # 10 Hz
        assert t == expected_t
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == expected_t
        assert (msg.encoding, msg.step, msg.header.seq) == ("mono8", msg.width, k)
        image = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.width)
        assert same_gray(image, gray(room_dataset, frame)) and image.std() > 5  # not blank
        exported = cv2.imread(str(euroc / "mav0" / "cam0" / "data" / f"{t}.png"),
                              cv2.IMREAD_UNCHANGED)
        assert bytes(msg.data) == exported.tobytes()  # the bag and the folder: same bytes


def test_the_euroc_folder_follows_basalts_and_kalibrs_readers(room_dataset, tmp_path):
    out = tmp_path / "euroc"
    assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(out)]) == 0
    raw = json.loads((room_dataset / "dataset.json").read_text())
    cam0 = out / "mav0" / "cam0"
    lines = (cam0 / "data.csv").read_text().splitlines()
    assert lines[0] == "#timestamp [ns],filename"
    rows = [line.split(",") for line in lines[1:]]
    stamps = [int(t) for t, _ in rows]
    assert stamps == sorted(stamps) and len(stamps) == len(raw["frames"])
    assert all(np.diff(stamps) == 50_000_000)  # 20 Hz by default
    for (t, name), frame in zip(rows, raw["frames"], strict=True):
        assert name == f"{t}.png" and len(t) >= 10  # Kalibr: the stem is the stamp in ns
        image = cv2.imread(str(cam0 / "data" / name), cv2.IMREAD_UNCHANGED)
        assert image.dtype == np.uint8 and image.ndim == 2  # basalt: CV_8UC1
        assert same_gray(image, gray(room_dataset, frame))
    truth = (out / "mav0" / "state_groundtruth_estimate0" / "data.csv").read_text()
    header, *records = truth.splitlines()
    assert header.startswith("#timestamp, p_RS_R_x [m]") and len(header.split(",")) == 17
    for record, frame, t in zip(records, raw["frames"], stamps, strict=True):
        values = [float(v) for v in record.split(",")]
        assert len(values) == 17 and int(record.split(",")[0]) == t
        pose = np.asarray(frame["T_world_cam"])
        assert np.allclose(values[1:4], pose[:3, 3], atol=1e-15)
        assert np.allclose(quaternion_to_rotation(values[4:8]), pose[:3, :3], atol=1e-12)
    sensor = (cam0 / "sensor.yaml").read_text()
    import yaml

    fields = yaml.safe_load(sensor)
    cam = raw["camera"]
    assert fields["resolution"] == [cam["width"], cam["height"]]
    assert fields["intrinsics"] == [cam["xi"], cam["K"][0][0], cam["K"][1][1], cam["K"][0][2],
                                    cam["K"][1][2]]
    assert "kalibr_bagcreater --folder" in (out / "README.txt").read_text()


def test_an_export_is_written_whole_or_not_at_all(room_dataset, tmp_path, capsys,
                                                  monkeypatch):
    from omnisynth import exports

    out = tmp_path / "euroc"

    def failing(dataset, folder, clock, named=None):
        (folder / "half").write_text("x")
        raise OSError(28, "No space left on device", str(folder / "half"))

    monkeypatch.setitem(exports.FORMATS, "euroc", failing)
    assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "No space left" in err[0]
    assert list(tmp_path.iterdir()) == []  # neither OUT nor its staging folder


def test_an_existing_folder_is_kept_unless_overwrite(room_dataset, tmp_path, capsys):
    out = tmp_path / "bag"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    assert main(["export", str(room_dataset), "--format", "rosbag", "--out", str(out)]) == 2
    line = capsys.readouterr().err.strip()
    assert "--out" in line and "--overwrite" in line
    assert (out / "mine.txt").read_text() == "keep"
    assert main(["export", str(room_dataset), "--format", "rosbag", "--out", str(out),
                 "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["README.txt", "omnisynth.bag"]


@pytest.mark.parametrize(("flags", "named"), [
    (("--rate", "0"), "--rate"), (("--rate", "nan"), "--rate"),
    (("--start-ns", "0"), "--start-ns"), (("--start-ns", "-5"), "--start-ns"),
])
def test_bad_clock_flags_are_one_line(room_dataset, tmp_path, capsys, flags, named):
    out = tmp_path / "x"
    assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(out),
                 *flags]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0]
    assert not out.exists()


def test_a_corrupted_dataset_is_not_exported(room_dataset, tmp_path, capsys):
    import shutil

    data = tmp_path / "ds"
    shutil.copytree(room_dataset, data)
    image = next((data / "images").iterdir())
    image.write_bytes(image.read_bytes()[:-10])
    out = tmp_path / "euroc"
    assert main(["export", str(data), "--format", "euroc", "--out", str(out)]) == 2
    assert "failed verification" in capsys.readouterr().err
    assert not out.exists()


def test_the_kalibr_export_gives_kalibrs_target_and_the_true_camchain(calib8_dataset, tmp_path):
    import yaml

    from omnisynth.validate.models.results import read_result

    out = tmp_path / "kalibr"
    assert main(["export", str(calib8_dataset), "--format", "kalibr", "--out", str(out)]) == 0
    raw = json.loads((calib8_dataset / "dataset.json").read_text())
    board = raw["targets"][0]
    target = yaml.safe_load((out / "target.yaml").read_text())
    assert target == {"target_type": "checkerboard", "targetCols": board["inner_corners"][0],
                      "targetRows": board["inner_corners"][1],
                      "rowSpacingMeters": board["square_size"],
                      "colSpacingMeters": board["square_size"]}
    assert all(isinstance(target[k], float) for k in ("rowSpacingMeters", "colSpacingMeters"))
    chain = yaml.safe_load((out / "camchain-truth.yaml").read_text())
    assert all(isinstance(v, float) for v in chain["cam0"]["intrinsics"])  # Kalibr: floats
    cam = raw["camera"]
    camera = read_result(out / "camchain-truth.yaml", cam["width"], cam["height"])
    assert camera.to_dict() == {**raw["camera"]["parameters"], "width": cam["width"],
                                "height": cam["height"]}


def test_kalibr_aprilgrid_fields_and_basalt_refuses_a_checkerboard(calib8_dataset, tmp_path,
                                                                    capsys):
    from omnisynth.exports.tools import kalibr_target

    grid = kalibr_target({"type": "aprilgrid", "tag_cols": 6, "tag_rows": 6, "tag_size": 0.088,
                          "tag_spacing": 0.3})
    assert grid == {"target_type": "aprilgrid", "tagCols": 6, "tagRows": 6, "tagSize": 0.088,
                    "tagSpacing": 0.3}
    out = tmp_path / "basalt"
    assert main(["export", str(calib8_dataset), "--format", "basalt", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "aprilgrid" in err[0] and "checkerboard" in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_the_basalt_export_of_an_aprilgrid_dataset(tmp_path):
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.models.camera_files import read_camera_file
    from tests.conftest import SCENES, with_render

    data = tmp_path / "ag"
    write_dataset(with_render(load_spec(SCENES / "basalt_aprilgrid_6x6.toml"), spp=1), data,
                  frame_limit=1)
    out = tmp_path / "basalt"
    assert main(["export", str(data), "--format", "basalt", "--out", str(out)]) == 0
    grid = json.loads((out / "aprilgrid.json").read_text())
    board = json.loads((data / "dataset.json").read_text())["targets"][0]
    assert grid == {"tagCols": board["tag_cols"], "tagRows": board["tag_rows"],
                    "tagSize": board["tag_size"], "tagSpacing": board["tag_spacing"]}
    truth = load_dataset(data).camera
    cam = next(iter(read_camera_file(out / "calibration-truth.json").cameras.values())).camera
    assert cam.MODEL == "ds" and cam.size == truth.size
    # the paper's camera has no distortion: Mei's model is then ucm, which is ds with xi = 0,
    # a closed form, so the basalt camera reproduces the truth to rounding
    grid_px = truth.pixel_grid(16).reshape(-1, 2)
    rays, ok = truth.unproject(grid_px)
    back, ok2 = cam.project(rays[ok])
    assert ok2.all() and np.abs(back - grid_px[ok]).max() < 1e-6
    assert "closed form" in (out / "README.txt").read_text()


@pytest.mark.parametrize("truth", [False, True])
def test_the_mrcal_corners_are_full_grids_in_grid_order(calib8_dataset, tmp_path, truth):
    from omnisynth.validate.dataset.load import load_dataset

    out = tmp_path / "mrcal"
    assert main(["export", str(calib8_dataset), "--format", "mrcal", "--out", str(out),
                 *(["--truth"] if truth else [])]) == 0
    dataset = load_dataset(calib8_dataset)
    cols, rows = dataset.views[0].inner_corners
    lines = (out / "corners.vnl").read_text().splitlines()
    assert lines[0] == "# filename x y level"
    by_image: dict[str, list[list[str]]] = {}
    for line in lines[1:]:
        name, *fields = line.split()
        by_image.setdefault(name, []).append(fields)
    assert sorted(by_image) == sorted(f"images/{tv.frame_id}.png" for tv in dataset.views)
    for tv in dataset.views:
        table = by_image[f"images/{tv.frame_id}.png"]
        assert (out / "images" / f"{tv.frame_id}.png").read_bytes() == tv.image.read_bytes()
        if table == [["-", "-", "-"]]:
            assert not truth or not tv.corners_valid.any()
            continue
        assert len(table) == cols * rows  # mrcal: exactly W x H rows per detected image
        corners = np.asarray(tv.corners_px, float)
        gaps = np.linalg.norm(corners[:, None] - corners[None], axis=2)
        np.fill_diagonal(gaps, np.inf)
        errors = []
        for k, (x, y, level) in enumerate(table):
            if level == "-":
                assert truth and not tv.corners_valid[k]
                continue
            # grid order: row k is object point k. A detection is nearer its own corner than
            # half the way to that corner's nearest neighbour (another order puts it a square
            # or more away); the truth's rows are the truth itself
            error = np.hypot(float(x) - corners[k, 0], float(y) - corners[k, 1])
            assert error < (1e-9 if truth else 0.5 * gaps[k].min())
            errors.append(error)
        # and the detections are the detector's: the median within 0.25 px (the classic
        # detector's mean is 0.12-0.15 px on this scene; one corner of the room's 8-spp frames
        # sits 1.04 px off, which a 1 px bound on every corner refused)
        assert truth or np.median(errors) < 0.25
    assert "mrcal-calibrate-cameras --corners-cache corners.vnl" in (
        out / "README.txt").read_text()


@pytest.mark.parametrize("fmt", ["euroc", "rosbag", "kalibr", "mrcal"])
def test_every_readme_names_the_final_folder_and_our_own_settings(calib8_dataset, tmp_path,
                                                                   fmt):
    """A README's commands name the folder where the export ends up, never the staging
    folder it was written in; the mrcal README's lens model is the one omnisynth's
    mrcal-splined calibrator uses; the EuRoC README of a checkerboard set does not suggest
    basalt's AprilGrid calibration."""
    from omnisynth.validate.calibrators.mrcal import SPLINED_LENSMODEL

    out = tmp_path / "export"
    assert main(["export", str(calib8_dataset), "--format", fmt, "--out", str(out)]) == 0
    text = (out / "README.txt").read_text()
    assert ".partial-" not in text
    if fmt != "mrcal":
        assert str(out.absolute()) in text
    else:
        assert f"In {out.absolute()}" in text and SPLINED_LENSMODEL in text
    if fmt == "euroc":
        assert "--aprilgrid" not in text and "AprilGrids only" in text


def test_the_kalibr_camchain_of_a_rig_reads_back_with_every_camera_and_extrinsic(
        rig_dataset, tmp_path):
    """Before: camchain-truth.yaml held cam0 alone. Now every camera, T_cn_cnm1 from cam1 on,
    cam_overlaps and rostopic; read back by our camchain reader (camera_files.kalibr)."""
    import yaml

    from omnisynth.core.geometry import invert
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.models.camera_files import read_camera_file
    from tests.exports.test_euroc import export

    out = tmp_path / "kalibr"
    export(rig_dataset, "kalibr", out)
    rig = load_dataset(rig_dataset).rig
    chain = yaml.safe_load((out / "camchain-truth.yaml").read_text())
    assert list(chain) == ["cam0", "cam1", "cam2"]
    back = read_camera_file(out / "camchain-truth.yaml")
    assert back.format == "kalibr" and back.reference == "cam0"
    raw = json.loads((rig_dataset / "dataset.json").read_text())
    for k, member in enumerate(rig):
        name = f"cam{k}"
        entry = chain[name]
        assert entry["rostopic"] == f"/{name}/image_raw"
        assert back.cameras[name].camera.to_dict() == member.camera.to_dict()  # bit for bit
        # every camera sees the board at every pose of this rig (the frames say so)
        assert all(any(t["corners_valid"]) for f in raw["frames"] for t in f["targets"])
        assert entry["cam_overlaps"] == [j for j in range(len(rig)) if j != k]
        if k == 0:
            assert "T_cn_cnm1" not in entry
            continue
        # X_cn = T_cn_cnm1 X_cnm1 (Kalibr's CameraCalibrator builds camN's pose as
        # baseline * cam(N-1)'s): the file's numbers are T_cn_rig T_rig_cnm1 exactly as
        # computed from dataset.json's T_rig_cam, all digits written
        stated = np.array(entry["T_cn_cnm1"])
        assert stated.tobytes() == (invert(member.T_rig_cam) @ rig[k - 1].T_rig_cam).tobytes()
        # and they carry cam(n-1)'s points into camn: X_cn = T_cn_rig X_rig
        x_prev = np.array([0.3, -0.2, 1.1, 1.0])
        x_rig = rig[k - 1].T_rig_cam @ x_prev
        assert np.allclose(stated @ x_prev, invert(member.T_rig_cam) @ x_rig, atol=1e-15)
        # the reader's pose of camn in cam0's frame: T_cam0_rig T_rig_camn, to the rounding of
        # two 4x4 products of a rigid inverse (entries <= 1, translations < 0.1 m: < 1e-15)
        expected = invert(rig[0].T_rig_cam) @ member.T_rig_cam
        assert np.abs(back.cameras[name].pose - expected).max() < 1e-15
    readme = (out / "README.txt").read_text()
    assert "--topics /cam0/image_raw /cam1/image_raw /cam2/image_raw" in readme
    assert "--models omni-radtan omni-radtan omni-radtan" in readme


def test_the_basalt_calibration_of_a_rig_poses_every_camera_in_the_rig(rig_dataset, tmp_path):
    """basalt's calibration.json of a rig: every camera with T_imu_cam = T_rig_cam (the rig's
    frame as basalt's IMU frame), read back by our basalt reader."""
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.models.camera_files import read_camera_file
    from tests.exports.test_euroc import export

    out = tmp_path / "basalt"
    export(rig_dataset, "basalt", out)
    rig = load_dataset(rig_dataset).rig
    stored = json.loads((out / "calibration-truth.json").read_text())["value0"]
    back = read_camera_file(out / "calibration-truth.json")
    assert back.format == "basalt" and back.reference == "imu"
    assert list(back.cameras) == ["cam0", "cam1", "cam2"]
    for k, member in enumerate(rig):
        cam = back.cameras[f"cam{k}"]
        # the translation as stated, bit for bit; the rotation through basalt's quaternion
        # (one rotation -> quaternion -> rotation round trip: a few ulp)
        pose = stored["T_imu_cam"][k]
        assert [pose["px"], pose["py"], pose["pz"]] == member.T_rig_cam[:3, 3].tolist()
        assert np.abs(cam.pose - member.T_rig_cam).max() < 1e-15
        # the omnidir cameras become basalt's double sphere: fitted, at the truth's size and
        # projecting as the truth does (the conversion's own tests bound it; 1e-3 px here)
        assert cam.camera.MODEL == "ds" and cam.camera.size == member.camera.size
        grid = member.camera.pixel_grid(8).reshape(-1, 2)
        rays, ok = member.camera.unproject(grid)
        px, seen = cam.camera.project(rays[ok])
        assert seen.all() and np.abs(px - grid[ok]).max() < 1e-3
    assert "--cam-types ds ds ds" in (out / "README.txt").read_text()


@pytest.mark.parametrize("fmt", ["mrcal"])
def test_a_rig_export_that_cannot_hold_it_is_one_line(rig_dataset, tmp_path, capsys, fmt):
    """mrcal: the rig's cameras share frame ids, so their images would overwrite one another
    in images/ (before: the last camera's images under the first's corners)."""
    out = tmp_path / "x"
    assert main(["export", str(rig_dataset), "--format", fmt, "--no-verify", "--out",
                 str(out)]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and "a rig (cam0, side, small)" in said[0], said
    assert not out.exists()
