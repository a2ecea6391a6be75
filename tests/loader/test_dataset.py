"""omnisynth.load against independent facts: dataset.json's own records, the camera model's
rays and projection, the files it must not open before it is asked."""

from __future__ import annotations

import importlib.metadata
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import omnisynth
from omnisynth.core.geometry import transform_points
from omnisynth.loader import dataset as loader_module
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.exr import read_exr
from omnisynth.validate.errors import ValidationError
from tests.conftest import ROOT

# Float32 hit positions carry a relative error of ~1e-7 (tests/render/test_sensor.py): at
# f = 218 px (160x120) that is ~1e-5 px; 0.05 px still catches any half-pixel convention error.
MAX_PX = 0.05


def _raw(root):
    return json.loads((root / "dataset.json").read_text())


def test_camera_poses_and_corners_are_dataset_jsons(calib8_dataset):
    raw = _raw(calib8_dataset)
    ds = omnisynth.load(calib8_dataset)
    assert len(ds) == len(raw["frames"]) == 8
    assert ds.name == raw["name"] and ds.raw == raw and ds.software == raw["software"]
    assert ds.spec == raw["spec"] and ds.seed == raw["seed"]
    assert ds.camera == UnifiedCamera.from_dict(raw["camera"]["parameters"])
    assert ds.cameras == {"cam0": ds.camera}
    assert ds.timestamps_ns is None
    assert list(ds.targets) == [t["id"] for t in raw["targets"]]
    assert ds.targets["board"].TYPE == "checkerboard"
    assert [f.id for f in ds] == [r["id"] for r in raw["frames"]] == ds.frame_ids
    corners = 0
    for record in raw["frames"]:
        frame = ds[record["id"]]
        assert frame.timestamp_ns is None and frame.camera is ds.camera
        np.testing.assert_array_equal(frame.T_cam_world, record["T_cam_world"])
        np.testing.assert_array_equal(frame.T_world_cam, record["T_world_cam"])
        assert frame.T_cam_world.dtype == np.float64 and frame.T_cam_world.shape == (4, 4)
        np.testing.assert_allclose(frame.T_world_cam @ frame.T_cam_world, np.eye(4), atol=1e-12)
        assert list(frame.targets) == [t["id"] for t in record["targets"]]
        for t in record["targets"]:
            truth = frame.targets[t["id"]]
            assert truth.target_id == t["id"] and truth.target_type == "checkerboard"
            expected = np.array([[np.nan, np.nan] if c[0] is None else c
                                 for c in t["corners_px"]], dtype=float)
            np.testing.assert_array_equal(truth.corners_px, expected)  # NaN where not seen
            np.testing.assert_array_equal(truth.corners_valid, t["corners_valid"])
            np.testing.assert_array_equal(truth.object_points, t["object_points"])
            np.testing.assert_array_equal(truth.T_cam_target, t["T_cam_target"])
            corners += int(truth.corners_valid.sum())
    assert corners > 8 * 20  # the truth is there, not an empty list
    np.testing.assert_array_equal(ds.T_world_cam, [r["T_world_cam"] for r in raw["frames"]])
    with pytest.raises(ValueError, match="read-only"):
        ds[0].T_cam_world[0, 3] = 1.0  # a frame's pose cannot change the dataset's


def test_frames_by_position_id_and_slice(calib8_dataset):
    ds = omnisynth.load(calib8_dataset)
    ids = ds.frame_ids
    assert ds[0].id == ids[0] and ds[-1].id == ids[-1] and ds[np.int64(2)].id == ids[2]
    assert [f.id for f in ds[2:5]] == ids[2:5] and ds[ids[3]].index == 3
    assert ids[1] in ds and "9999" not in ds
    with pytest.raises(KeyError, match="no frame '9999'"):
        ds["9999"]
    with pytest.raises(IndexError, match="out of range"):
        ds[len(ds)]
    with pytest.raises(TypeError):
        ds[1.0]
    assert "8 frames" in repr(ds) and ids[0] in repr(ds[0])


def test_a_sequence_without_targets_loads_with_timestamps(sequence5_dataset):
    raw = _raw(sequence5_dataset)
    ds = omnisynth.load(sequence5_dataset)
    assert len(ds) == 5 and ds.views == [] and ds.targets == {}
    stamps = [r["timestamp_ns"] for r in raw["frames"]]
    assert stamps == [0, 33_333_333, 66_666_667, 100_000_000, 133_333_333]
    np.testing.assert_array_equal(ds.timestamps_ns, stamps)
    assert ds.timestamps_ns.dtype == np.int64
    for frame, stamp in zip(ds, stamps, strict=True):
        assert frame.timestamp_ns == stamp and frame.targets == {}
        np.testing.assert_allclose(frame.T_world_cam @ frame.T_cam_world, np.eye(4),
                                   atol=1e-12)
    assert (ds.camera.width, ds.camera.height) == (160, 120)


def test_depth_is_distance_times_the_rays_z(sequence5_dataset):
    ds = omnisynth.load(sequence5_dataset)
    camera = UnifiedCamera.from_dict(_raw(sequence5_dataset)["camera"]["parameters"])
    rays, inside = camera.unproject(camera.pixel_grid())
    frame = ds[2]
    layers = read_exr(frame.exr_path)
    distance = layers["distance"]
    hit = distance > 0
    assert hit.sum() == inside.sum()  # the closed room: every valid ray hits
    np.testing.assert_array_equal(frame.distance, distance)
    np.testing.assert_allclose(frame.depth[hit], distance[hit] * rays[hit][:, 2], rtol=1e-6)
    assert (frame.depth[~hit] == 0).all()
    assert frame.depth.dtype == np.float32 and frame.depth.shape == (120, 160)
    assert (frame.depth[hit] < 0).sum() > 100  # the fisheye (xi 2.916) sees past 90 degrees
    np.testing.assert_array_equal(frame.valid, inside)  # the camera's validity mask
    np.testing.assert_array_equal(ds.rays()[inside], rays[inside])


def test_positions_reproject_to_their_pixel_centres(sequence5_dataset):
    ds = omnisynth.load(sequence5_dataset)
    frame = ds[-1]
    hit = frame.distance > 0
    world = frame.position[hit].astype(np.float64)
    cam = transform_points(frame.T_cam_world, world)
    uv, ok = ds.camera.project(cam)
    assert ok.all()
    error = np.linalg.norm(uv - ds.camera.pixel_grid()[hit], axis=1)
    assert error.max() < MAX_PX
    distance = frame.distance[hit]
    assert np.abs(np.linalg.norm(cam, axis=1) - distance).max() < 1e-4 * distance.max()
    assert np.abs(np.linalg.norm(frame.normal[hit], axis=1) - 1).max() < 1e-5
    back = transform_points(frame.T_world_cam, cam)  # T_world_cam maps them back
    np.testing.assert_allclose(back, world, atol=1e-9)
    assert frame.rgb.shape == (120, 160, 3) and frame.rgb.dtype == np.float32
    assert frame.image.shape == (120, 160, 3) and frame.image.dtype == np.uint8
    assert frame.image[hit].mean() > 10  # a lit room, not a black frame
    np.testing.assert_array_equal(frame.rgb[..., 1], read_exr(frame.exr_path)["G"])


def test_files_are_read_only_when_asked(sequence5_dataset, tmp_path, monkeypatch):
    reads = []

    def counting_exr(path):
        reads.append(("exr", path.name))
        return read_exr(path)

    real_imread = loader_module.cv2.imread

    def counting_png(path, flags):
        reads.append(("png", path))
        return real_imread(path, flags)

    monkeypatch.setattr(loader_module, "read_exr", counting_exr)
    monkeypatch.setattr(loader_module.cv2, "imread", counting_png)
    ds = omnisynth.load(sequence5_dataset)
    for frame in ds:
        assert frame.T_world_cam.shape == (4, 4) and frame.timestamp_ns is not None
    assert reads == []
    frame = ds["0001"]
    _ = frame.depth, frame.rgb, frame.position, frame.normal, frame.valid, frame.distance
    assert reads == [("exr", "0001.exr")]  # one read serves every layer
    _ = frame.image, frame.image
    assert [kind for kind, _ in reads] == ["exr", "png"]

    copy = tmp_path / "no_exr"
    shutil.copytree(sequence5_dataset, copy)
    shutil.rmtree(copy / "exr")
    ds = omnisynth.load(copy)  # the metadata needs no EXR
    assert len(ds) == 5 and ds[3].image.shape == (120, 160, 3)
    with pytest.raises(ValidationError, match=r"exr/0003\.exr: not found$"):
        _ = ds[3].depth


@pytest.mark.parametrize(("content", "message"), [
    (None, "dataset.json: not found"),
    ("{not json", "dataset.json: not readable JSON"),
    ('{"camera": 1}', "dataset.json: not an omnisynth dataset"),
    ("[1, 2]", "dataset.json: not an omnisynth dataset"),
])
def test_a_folder_that_is_no_dataset_is_one_line(tmp_path, content, message):
    if content is not None:
        (tmp_path / "dataset.json").write_text(content)
    with pytest.raises(ValidationError) as caught:
        omnisynth.load(tmp_path)
    text = str(caught.value)
    assert text.startswith(str(tmp_path / "dataset.json")) and message in text
    assert "\n" not in text and caught.value.__cause__ is None
    assert caught.value.__suppress_context__ or caught.value.__context__ is None


def test_an_unfinished_render_says_so(tmp_path):
    (tmp_path / "frames").mkdir()
    with pytest.raises(ValidationError, match="the render did not finish"):
        omnisynth.load(tmp_path)


def test_another_format_and_a_broken_exr(sequence5_dataset, tmp_path):
    copy = tmp_path / "ds"
    shutil.copytree(sequence5_dataset, copy)
    (copy / "exr" / "0002.exr").write_bytes(b"not an exr")
    with pytest.raises(ValidationError, match=r"exr/0002\.exr: not a readable EXR"):
        _ = omnisynth.load(copy)[2].rgb
    raw = _raw(copy)
    raw["format"] = "something-else"
    (copy / "dataset.json").write_text(json.dumps(raw))
    with pytest.raises(ValidationError, match="format: expected 'omnisynth-dataset'"):
        omnisynth.load(copy)


def test_import_omnisynth_is_cheap_and_load_is_lazy():
    code = ("import sys, omnisynth\n"
            "print('omnisynth.loader' in sys.modules, 'numpy' in sys.modules)\n"
            "omnisynth.load\n"
            "print('omnisynth.loader' in sys.modules, omnisynth.__version__)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.split()
    version = importlib.metadata.version("omnisynth")
    assert out == ["False", "False", "True", version]
    assert omnisynth.__version__ == version
    assert omnisynth.load is loader_module.load and omnisynth.Dataset is loader_module.Dataset
    assert "load" in dir(omnisynth)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = omnisynth.nothing


@pytest.mark.parametrize("key, name", [("exr", "../../etc/passwd"), ("exr", "/etc/passwd"),
                                       ("image", "../secret.png"), ("exr", "exr/0\x00.exr")])
def test_file_names_that_leave_the_folder_are_refused(tmp_path, key, name):
    """A frame's image and EXR are read only inside the dataset (Frame.image / .layers opened
    root / name before)."""
    from tests.validate.dataset.test_load import rewrite, write_tiny_dataset

    root = tmp_path / "ds"
    write_tiny_dataset(root)
    def change(raw: dict) -> None:
        for frame in raw["frames"]:
            frame["exr"] = f"exr/{frame['id']}.exr"
        raw["frames"][1][key] = name

    rewrite(root, change)
    with pytest.raises(ValidationError, match=rf"frames\[1\]\.{key}: ") as caught:
        omnisynth.load(root)
    assert "\n" not in str(caught.value)


def test_an_exr_linked_out_of_the_folder_is_refused(tmp_path):
    from tests.validate.dataset.test_load import rewrite, write_tiny_dataset

    root = tmp_path / "ds"
    write_tiny_dataset(root)
    (root / "exr").mkdir()
    (root / "exr" / "0000.exr").symlink_to("/etc/passwd")
    rewrite(root, lambda raw: raw["frames"][0].update(exr="exr/0000.exr"))
    with pytest.raises(ValidationError, match=r"frames\[0\]\.exr: 'exr/0000.exr' leads outside"):
        omnisynth.load(root)
