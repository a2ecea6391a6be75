"""The EuRoC export (omnisynth/exports/euroc.py) reads only the dataset's own images: names
that leave the folder are refused, at load and again where the export reads them. A rig's
folder has one ``mav0/camK`` per camera and reads back (our sensor.yaml reader) bit for bit."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.core.geometry import quaternion_to_rotation
from omnisynth.exports import euroc
from omnisynth.exports.timing import Clock
from omnisynth.validate.dataset.load import load_dataset
from omnisynth.validate.errors import ValidationError
from tests.validate.dataset.test_load import rewrite, write_tiny_dataset


@pytest.mark.parametrize("name", ["../secret.png", "SECRET", "images/../../secret.png"])
def test_an_image_outside_the_dataset_is_not_read(tmp_path, capsys, name):
    """Before: with --no-verify the secret image became mav0/cam0/data/<t>.png."""
    root = tmp_path / "ds"
    write_tiny_dataset(root)
    secret = tmp_path / "secret.png"
    secret.write_bytes((root / "images" / "0000.png").read_bytes())
    rewrite(root, lambda raw: raw["frames"][0].update(
        image=str(secret) if name == "SECRET" else name))
    out = tmp_path / "out"
    assert main(["export", str(root), "--format", "euroc", "--no-verify", "--out",
                 str(out)]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and "frames[0].image" in said[0], said
    assert not out.exists()


def test_the_export_checks_the_names_it_reads(tmp_path):
    write_tiny_dataset(tmp_path / "ds")
    dataset = load_dataset(tmp_path / "ds")
    (tmp_path / "ds" / "images" / "0001.png").unlink()
    (tmp_path / "ds" / "images" / "0001.png").symlink_to(tmp_path / "ds" / "images" / ".."
                                                         / ".." / "elsewhere.png")
    (tmp_path / "stage").mkdir()
    with pytest.raises(ValidationError, match=r"frames\[1\]\.image: 'images/0001.png' leads "
                                              "outside the dataset"):
        euroc.export(dataset, tmp_path / "stage", Clock())


# ---------------------------------------------------------------------------------------------
# Rigs (issue 22, item 5)
# ---------------------------------------------------------------------------------------------

def export(dataset, fmt: str, out, *flags: str) -> None:
    """``omnisynth export`` of a rig. --no-verify: verify's rig support is another item of
    issue 22 (today it refuses the rig's repeated frame ids)."""
    assert main(["export", str(dataset), "--format", fmt, "--no-verify", "--out", str(out),
                 *flags]) == 0


def test_a_rig_gives_one_cam_folder_per_camera_that_reads_back_bit_for_bit(rig_dataset,
                                                                            tmp_path):
    """Before: the rig's 9 frames went into mav0/cam0 as 9 images on 9 stamps, the ground
    truth was each camera's pose and sensor.yaml held the first camera alone."""
    import json

    import yaml

    from tests.exports.test_exports import gray, same_gray

    out = tmp_path / "euroc"
    export(rig_dataset, "euroc", out)
    raw = json.loads((rig_dataset / "dataset.json").read_text())
    rig = load_dataset(rig_dataset).rig
    assert sorted(p.name for p in (out / "mav0").iterdir()) == [
        "cam0", "cam1", "cam2", "state_groundtruth_estimate0"]
    # the rig's poses, stamped with the sequence's own timestamps (shifted by the default
    # --start-ns as the first is 0: omnisynth/exports/timing.py)
    own = sorted({f["timestamp_ns"] for f in raw["frames"]})
    expected = [10**18 + t for t in own]
    for k, member in enumerate(rig):
        cam = out / "mav0" / f"cam{k}"
        lines = (cam / "data.csv").read_text().splitlines()
        assert lines[0] == "#timestamp [ns],filename"
        assert lines[1:] == [f"{t},{t}.png" for t in expected]  # every camera: the same stamps
        mine = [f for f in raw["frames"] if f["camera"] == member.name]
        for t, frame in zip(expected, mine, strict=True):
            image = cv2.imread(str(cam / "data" / f"{t}.png"), cv2.IMREAD_UNCHANGED)
            assert image.shape == (member.camera.height, member.camera.width)
            assert same_gray(image, gray(rig_dataset, frame))
        text = (cam / "sensor.yaml").read_text()
        assert yaml.safe_load(text)["T_BS"]["rows"] == 4
    # our reader gives back every camera and its pose in the rig bit for bit
    back = euroc.read_euroc_cameras(out)
    assert [c.name for c in back] == ["cam0", "cam1", "cam2"]
    for c, member in zip(back, rig, strict=True):
        assert c.camera.MODEL == member.camera.MODEL
        assert c.camera.to_dict() == member.camera.to_dict()  # == on floats: bit for bit
        assert c.T_BS.tobytes() == np.asarray(member.T_rig_cam, dtype=float).tobytes()
        assert c.rate_hz == 10.0  # 1e9 / the 0.1 s interval
    assert back[1].camera.k1 == -1e-05 and not np.array_equal(back[1].T_BS, np.eye(4))
    # the body is the rig: one row per rig pose, T_world_rig
    header, *rows = (out / "mav0" / "state_groundtruth_estimate0" / "data.csv").read_text(
        ).splitlines()
    poses = [f["T_world_rig"] for f in raw["frames"] if f["camera"] == "cam0"]
    assert len(rows) == len(poses) == 3
    for row, t, pose in zip(rows, expected, poses, strict=True):
        values = row.split(",")
        assert int(values[0]) == t
        assert [float(v) for v in values[1:4]] == [r[3] for r in pose[:3]]  # repr: exact
        rotation = quaternion_to_rotation([float(v) for v in values[4:8]])
        assert np.allclose(rotation, np.asarray(pose)[:3, :3], atol=1e-12)  # q: rounded
    readme = (out / "README.txt").read_text()
    assert "cam1  <- rig camera side" in readme and str(out.absolute()) in readme
    assert "--topics /cam0/image_raw /cam1/image_raw /cam2/image_raw" in readme
    assert "cam0 and mav0/cam1 only" in readme  # basalt reads two cameras


def test_a_one_camera_sensor_yaml_reads_back(tmp_path):
    """The one-camera folder (unchanged) reads with the same reader: T_BS the identity."""
    root = tmp_path / "ds"
    raw = write_tiny_dataset(root)
    out = tmp_path / "euroc"
    assert main(["export", str(root), "--format", "euroc", "--no-verify", "--out",
                 str(out)]) == 0
    (cam,) = euroc.read_euroc_cameras(out)
    assert cam.camera.to_dict() == load_dataset(root).camera.to_dict()
    assert np.array_equal(cam.T_BS, np.eye(4)) and cam.camera.xi == raw["camera"]["xi"]


@pytest.mark.parametrize(("change", "named"), [
    (lambda d: d.update(T_BS={"rows": 4, "cols": 4, "data": [1.0] * 15}), "T_BS"),
    (lambda d: d["T_BS"].update(data=[2.0] + [0.0] * 15), "T_BS.data"),
    (lambda d: d.update(distortion_model="fisheye"), "distortion_model"),
    (lambda d: d.update(intrinsics=[1.0, 2.0]), "intrinsics"),
    (lambda d: d.update(rate_hz=-1), "rate_hz"),
    (lambda d: d.pop("resolution"), "resolution"),
    (lambda d: d.update(sensor_type="imu"), "sensor_type"),
])
def test_a_bad_sensor_yaml_is_one_line_naming_the_field(tmp_path, change, named):
    import yaml

    root = tmp_path / "ds"
    write_tiny_dataset(root)
    out = tmp_path / "euroc"
    assert main(["export", str(root), "--format", "euroc", "--no-verify", "--out",
                 str(out)]) == 0
    path = out / "mav0" / "cam0" / "sensor.yaml"
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValidationError) as err:
        euroc.read_sensor_yaml(path)
    line = str(err.value)
    assert "\n" not in line and line.startswith(str(path)) and named in line, line


def test_frames_of_one_rig_pose_must_agree(rig_dataset, tmp_path):
    """A rig pose's frames share T_world_rig and the stamp; a camera the rig lacks, or one
    twice at a pose, is named; nothing is written."""
    import json
    import shutil

    cases = [(lambda r: r["frames"][1]["T_world_rig"][0].__setitem__(3, 9.0),
              "frames[1]: pose 0000 of camera 'side' has another T_world_rig"),
             (lambda r: r["frames"][2].update(camera="nope"), "frames[2].camera"),
             (lambda r: r["frames"][2].update(camera="cam0"), "frames[2]: camera 'cam0' at "
                                                              "pose 0000 twice")]
    for k, (change, said) in enumerate(cases):
        root = tmp_path / f"ds{k}"
        shutil.copytree(rig_dataset, root)
        raw = json.loads((root / "dataset.json").read_text())
        change(raw)
        (root / "dataset.json").write_text(json.dumps(raw))
        with pytest.raises(ValidationError, match=re.escape(said)):
            euroc.rig_poses(load_dataset(root))


def test_sensor_yaml_numbers_are_floats_to_yaml_1_1():
    """PyYAML (YAML 1.1) reads ``1e-05`` as a string: every number of a one-camera sensor.yaml
    is written so that it reads back as the same float (``1.0e-05``), all digits kept."""
    from types import SimpleNamespace

    import yaml

    from omnisynth.exports.euroc import sensor_yaml
    from omnisynth.render.cameras import UnifiedCamera

    camera = UnifiedCamera(width=64, height=48, fu=87.0, fv=86.5, u0=31.5, v0=23.5, xi=2.9,
                           k1=-1e-05, k2=3e-07, p1=1e-300, p2=0.0)
    text = sensor_yaml(SimpleNamespace(camera=camera, name="tiny"), 20.0)
    data = yaml.safe_load(text)
    assert data["distortion_coefficients"] == [-1e-05, 3e-07, 1e-300, 0.0]
    assert all(isinstance(v, float) for v in data["distortion_coefficients"] + data["intrinsics"])
    assert data["intrinsics"] == [2.9, 87.0, 86.5, 31.5, 23.5] and data["rate_hz"] == 20.0
