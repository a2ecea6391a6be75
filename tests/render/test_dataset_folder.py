"""The dataset folder's own rules: atomic writes that never follow a planted link, a folder
holding links, FIFOs or devices is not ours (and never read until memory runs out or hangs),
resume reads bounded, an empty skeleton removed."""

from __future__ import annotations

import json
import os
import threading

import pytest

from omnisynth.core.reporting import OutputFolderError
from omnisynth.render.dataset_folder import (
    SUBFOLDERS,
    atomic_write_bytes,
    check_folder_is_ours,
    complete_frame,
    read_record,
    remove_empty_skeleton,
    remove_stale_frames,
    temporary_name,
)
from omnisynth.render.dataset_format import DatasetError

KEY = "k" * 64


def within(seconds: float, work):
    """Run ``work`` in a thread and fail (instead of hanging the suite) past ``seconds``."""
    result = {}

    def run():
        try:
            result["value"] = work()
        except BaseException as err:  # handed back to the test
            result["error"] = err

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"still running after {seconds} s (a FIFO read blocks)"
    if "error" in result:
        raise result["error"]
    return result.get("value")


def test_an_atomic_write_replaces_a_link_and_never_writes_through_one(tmp_path):
    victim = tmp_path / "victim.png"
    victim.write_bytes(b"theirs")
    out = tmp_path / "out"
    out.mkdir()
    (out / "0000.png").symlink_to(victim)
    temporary_name(out / "0001.png").symlink_to(victim)  # a link planted at the temporary
    atomic_write_bytes(out / "0000.png", b"ours")
    atomic_write_bytes(out / "0001.png", b"ours")
    assert victim.read_bytes() == b"theirs"
    assert not (out / "0000.png").is_symlink() and (out / "0000.png").read_bytes() == b"ours"
    assert (out / "0001.png").read_bytes() == b"ours"


@pytest.mark.parametrize("name", ["dataset.json", "frames/0000.json"])
def test_a_fifo_or_device_in_place_of_a_record_is_not_read(tmp_path, name):
    """A FIFO as dataset.json or a sidecar blocked the old reader forever; /dev/zero read
    until memory ran out."""
    out = tmp_path / "out"
    (out / "frames").mkdir(parents=True)
    os.mkfifo(out / name)
    assert within(5, lambda: read_record(out / name)) is None
    (out / name).unlink()
    (out / name).symlink_to("/dev/zero")
    assert within(5, lambda: read_record(out / name)) is None


def test_a_fifo_dataset_json_is_refused_in_one_line_without_hanging(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "dataset.json")
    with pytest.raises(DatasetError, match="dataset.json is not an omnisynth dataset"):
        within(5, lambda: check_folder_is_ours(out, KEY, overwrite=False))
    within(5, lambda: remove_stale_frames_in(out))  # --overwrite: removed, never read
    assert not (out / "dataset.json").exists()


def remove_stale_frames_in(out):
    for sub in SUBFOLDERS:
        (out / sub).mkdir(exist_ok=True)
    return remove_stale_frames(out, KEY, set())


def test_a_deeply_nested_dataset_json_is_one_error_not_a_recursion(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "dataset.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(DatasetError, match="not an omnisynth dataset"):
        check_folder_is_ours(out, KEY, overwrite=False)


def test_links_in_the_folder_are_not_ours(tmp_path):
    other = tmp_path / "other"
    (other / "images").mkdir(parents=True)
    (other / "images" / "0000.png").write_bytes(b"theirs")
    out = tmp_path / "out"
    out.mkdir()
    (out / "images").symlink_to(other / "images")
    for overwrite in (False, True):  # --overwrite never writes or removes through a link
        with pytest.raises(OutputFolderError, match="images is a symbolic link"):
            check_folder_is_ours(out, KEY, overwrite)
    (out / "images").unlink()
    (out / "images").mkdir()
    (out / "images" / "0000.png").symlink_to(other / "images" / "0000.png")
    with pytest.raises(DatasetError, match="images/0000.png"):
        check_folder_is_ours(out, KEY, overwrite=False)


def test_a_frame_whose_image_is_a_link_or_names_another_file_is_not_complete(tmp_path):
    import hashlib

    out = tmp_path / "out"
    for sub in SUBFOLDERS:
        (out / sub).mkdir(parents=True)
    outside = tmp_path / "outside.png"
    outside.write_bytes(b"png")
    (out / "exr" / "0000.exr").write_bytes(b"exr")
    digest = {n: hashlib.sha256(b).hexdigest() for n, b in (("png", b"png"), ("exr", b"exr"))}

    def sidecar(image):
        record = {"run_key": KEY, "image": image, "exr": "exr/0000.exr",
                  "sha256": {image: digest["png"], "exr/0000.exr": digest["exr"]}}
        (out / "frames" / "0000.json").write_text(json.dumps(record))

    (out / "images" / "0000.png").symlink_to(outside)
    sidecar("images/0000.png")
    assert complete_frame(out, "0000", KEY) is None  # a link
    sidecar("../outside.png")
    assert complete_frame(out, "0000", KEY) is None  # not the frame's own name
    (out / "images" / "0000.png").unlink()
    (out / "images" / "0000.png").write_bytes(b"png")
    sidecar("images/0000.png")
    assert complete_frame(out, "0000", KEY) is not None  # the control: a real frame is kept


def test_only_an_empty_skeleton_is_removed(tmp_path):
    out = tmp_path / "out"
    for sub in SUBFOLDERS:
        (out / sub).mkdir(parents=True)
    assert remove_empty_skeleton(out) and not out.exists()
    for sub in SUBFOLDERS:
        (out / sub).mkdir(parents=True)
    (out / "images" / "0000.png").write_bytes(b"a frame")
    assert not remove_empty_skeleton(out) and (out / "images" / "0000.png").exists()
