"""The dataset reader (validate/dataset/load.py) against a hostile dataset.json, as validate,
export and omnisynth.load meet it with --no-verify: read bounded (a deep file, a FIFO), names
confined to the folder (../, absolute, NUL, a symbolic link out, a frame id that is a path),
every problem one line naming dataset.json and the field."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.validate.dataset.load import check_frame_id, dataset_file, load_dataset
from omnisynth.validate.errors import ValidationError

SIZE = (64, 48)
INNER = (3, 3)


def write_tiny_dataset(root: Path, n_frames: int = 2, stamps_ns: list[int] | None = None
                       ) -> dict:
    """A hand-made dataset folder (no render): a 64x48 camera, one 3x3 checkerboard seen by
    every frame, gray noise PNGs; dataset.json as the writer lays it out (the fields load,
    the exports and omnisynth.load read). Returns dataset.json's dict."""
    (root / "images").mkdir(parents=True)
    rng = np.random.default_rng(0)
    K = [[40.0, 0.0, 31.5], [0.0, 40.0, 23.5], [0.0, 0.0, 1.0]]
    points = [[0.02 * i, 0.02 * j, 0.0] for j in range(INNER[1]) for i in range(INNER[0])]
    pose = np.eye(4)
    pose[:3, 3] = [-0.02, -0.02, 0.3]
    frames = []
    for k in range(n_frames):
        name = f"images/{k:04d}.png"
        cv2.imwrite(str(root / name), rng.integers(0, 255, (SIZE[1], SIZE[0], 3), np.uint8))
        corners = [[10.0 + 5 * i, 8.0 + 5 * j] for j in range(INNER[1]) for i in range(INNER[0])]
        frame = {"id": f"{k:04d}", "image": name, "T_cam_world": pose.tolist(),
                 "T_world_cam": np.linalg.inv(pose).tolist(),
                 "targets": [{"id": "board", "T_cam_target": pose.tolist(),
                              "object_points": points, "corners_px": corners,
                              "corners_valid": [True] * len(points)}]}
        if stamps_ns is not None:
            frame["timestamp_ns"] = stamps_ns[k]
        frames.append(frame)
    raw = {"format": "omnisynth-dataset", "format_version": 1, "name": "tiny",
           "camera": {"model": "omnidir", "width": SIZE[0], "height": SIZE[1], "K": K,
                      "D": [0.0, 0.0, 0.0, 0.0], "xi": 0.5},
           "targets": [{"id": "board", "type": "checkerboard", "inner_corners": list(INNER),
                        "square_size": 0.02, "border": 0.02,
                        "T_world_target": np.eye(4).tolist()}],
           "frames": frames}
    (root / "dataset.json").write_text(json.dumps(raw, indent=1))
    return raw


def rewrite(root: Path, change: Callable[[dict], None]) -> None:
    raw = json.loads((root / "dataset.json").read_text())
    change(raw)
    (root / "dataset.json").write_text(json.dumps(raw))


def test_a_tiny_dataset_loads(tmp_path):
    write_tiny_dataset(tmp_path / "ds")
    ds = load_dataset(tmp_path / "ds")
    assert [v.frame_id for v in ds.views] == ["0000", "0001"]
    assert ds.views[1].image == tmp_path / "ds" / "images" / "0001.png"


def test_a_deeply_nested_dataset_json_is_one_line(tmp_path, capsys):
    """json recursed until RecursionError (a traceback from validate and export)."""
    root = tmp_path / "ds"
    root.mkdir()
    (root / "dataset.json").write_text('{"frames": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(ValidationError, match="nested more than 64 deep") as err:
        load_dataset(root)
    assert str(err.value).startswith(str(root / "dataset.json")) and "\n" not in str(err.value)
    for command in (["validate", str(root), "--no-verify"],
                    ["export", str(root), "--format", "euroc", "--no-verify", "--out",
                     str(tmp_path / "out")]):
        assert main(command) == 2
        said = capsys.readouterr().err.strip().splitlines()
        assert len(said) == 1 and "nested more than 64 deep" in said[0], said
    assert not (tmp_path / "out").exists()


def test_a_dataset_json_that_is_a_fifo_is_refused_unread(tmp_path):
    root = tmp_path / "ds"
    root.mkdir()
    os.mkfifo(root / "dataset.json")
    with pytest.raises(ValidationError, match="not a regular file"):
        load_dataset(root)


@pytest.mark.parametrize("image, reason", [
    ("images/0000\x00.png", "holds a NUL character"),
    ("../outside.png", "is not a relative path inside the dataset"),
    ("/etc/passwd", "is not a relative path inside the dataset"),
    ("images/../../outside.png", "is not a relative path inside the dataset"),
    ("images\\0000.png", "is not a relative path inside the dataset"),
    (7, "is not a relative path inside the dataset"),
])
def test_image_names_stay_inside_the_dataset(tmp_path, image, reason):
    """A NUL gave ``ValueError: embedded null byte``; ../ and absolute names were read."""
    root = tmp_path / "ds"
    write_tiny_dataset(root)
    rewrite(root, lambda raw: raw["frames"][1].update(image=image))
    with pytest.raises(ValidationError) as err:
        load_dataset(root)
    text = str(err.value)
    assert text.startswith(f"{root / 'dataset.json'}: frames[1].image: ") and reason in text
    assert "\n" not in text


def test_a_symbolic_link_out_of_the_dataset_is_refused(tmp_path):
    root = tmp_path / "ds"
    write_tiny_dataset(root)
    secret = tmp_path / "secret.png"
    secret.write_bytes((root / "images" / "0001.png").read_bytes())
    (root / "images" / "0001.png").unlink()
    (root / "images" / "0001.png").symlink_to(secret)
    with pytest.raises(ValidationError, match=r"frames\[1\]\.image: 'images/0001.png' leads "
                                              "outside the dataset"):
        load_dataset(root)
    # a link inside the folder is the folder's own file: read
    (root / "images" / "0001.png").unlink()
    (root / "images" / "0001.png").symlink_to(root / "images" / "0000.png")
    assert len(load_dataset(root).views) == 2


def test_a_dataset_reached_through_a_link_still_loads(tmp_path):
    write_tiny_dataset(tmp_path / "ds")
    (tmp_path / "link").symlink_to(tmp_path / "ds")
    assert len(load_dataset(tmp_path / "link").views) == 2


@pytest.mark.parametrize("frame_id", ["../../../../outside/pwned", "a/b", "..", ".", "",
                                      "x\x00y", None, ["0"]])
def test_a_frame_id_must_be_one_file_name(tmp_path, frame_id):
    root = tmp_path / "ds"
    write_tiny_dataset(root)
    rewrite(root, lambda raw: raw["frames"][0].update(id=frame_id))
    with pytest.raises(ValidationError, match=r"frames\[0\]\.id: .* is not a frame id"):
        load_dataset(root)


def test_the_checks_name_the_field():
    root = Path("/data/ds")
    assert check_frame_id(3, "frames[0].id", root) == "3"  # an integer id names 3.png
    assert dataset_file(root, "images/a.png", "x") == root / "images" / "a.png"
    with pytest.raises(ValidationError, match=r"^/data/ds/dataset.json: frames\[2\]\.exr: "):
        dataset_file(root, "../a.exr", "frames[2].exr")


@pytest.mark.parametrize(("change", "field"), [
    (lambda raw: raw.update(camera=1), "camera: expected an object"),
    (lambda raw: raw.update(rig=5), "rig: expected an object"),
    (lambda raw: raw.update(rig={"cameras": [7]}), r"rig.cameras\[0\]: expected an object"),
    (lambda raw: raw.update(rig={"cameras": [{"name": "../up", "T_rig_cam": np.eye(4).tolist(),
                                              "camera": raw["camera"]}]}),
     r"rig.cameras\[0\].name: not a folder name"),
    (lambda raw: raw.update(camera={**raw["camera"], "model": "fisheye9"}),
     "camera.model: unknown 'fisheye9'"),
])
def test_a_malformed_camera_or_rig_record_is_one_line(tmp_path, change, field):
    """A camera or rig entry of the wrong shape is one ValidationError naming the field, never
    an AttributeError (a non-object camera record raised one before)."""
    write_tiny_dataset(tmp_path / "ds")
    rewrite(tmp_path / "ds", change)
    with pytest.raises(ValidationError, match=field):
        load_dataset(tmp_path / "ds")
