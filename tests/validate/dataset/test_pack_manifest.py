"""A PNG-only pack (``pack --without exr``): verify checks every file that is there, that the
EXRs missing are exactly those pack.json names, and says that the EXR checks were skipped."""

from __future__ import annotations

import json
import shutil
import tarfile

import pytest

from omnisynth.exports.pack import pack_dataset
from omnisynth.validate.dataset.archive import verify_archive
from omnisynth.validate.dataset.verify import verify_dataset


@pytest.fixture(scope="module")
def png_pack(calib8_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("png") / "calib8-png.tar"
    pack_dataset(calib8_dataset, out, without=("exr",))
    return out


@pytest.fixture
def png_folder(png_pack, tmp_path):
    with tarfile.open(png_pack) as tar:
        tar.extractall(tmp_path, filter="data")
    (folder,) = tmp_path.iterdir()
    return folder


def test_a_png_only_pack_verifies_and_says_what_was_skipped(png_pack):
    check = verify_archive(png_pack)
    assert check.problems == []
    assert check.notes == [
        "skipped for 8 frames: the EXR checks (layers, size, finite values, the valid mask) "
        "and the check that each PNG is the camera response of its EXR, because pack.json "
        "says the EXRs were left out (a PNG-only pack); every file that is here was checked"]
    assert (check.files, check.left_out) == (18, 8)
    quick = verify_archive(png_pack, full=False)
    assert quick.problems == [] and "the EXR header checks" in quick.notes[0]


def test_the_unpacked_png_only_folder_verifies_with_the_same_note(png_folder):
    notes = []
    assert verify_dataset(png_folder, notes=notes) == []
    assert len(notes) == 1 and "camera response of its EXR" in notes[0]


def test_a_png_only_pack_still_checks_the_pngs(png_folder):
    png = png_folder / "images" / "0004.png"
    png.write_bytes(png.read_bytes()[:-1] + b"\x00")
    assert verify_dataset(png_folder) == [
        "images/0004.png: sha256 does not match dataset.json (changed or replaced)"]


def test_the_exrs_missing_must_be_exactly_those_pack_json_names(png_folder, calib8_dataset):
    manifest = json.loads((png_folder / "pack.json").read_text())
    manifest["files_left_out"].remove("exr/0005.exr")
    (png_folder / "pack.json").write_text(json.dumps(manifest))
    assert verify_dataset(png_folder) == [
        "pack.json: files_left_out: must be exactly every frame's EXR (8); it names 1 frame "
        "EXR(s) not named (first 'exr/0005.exr')",
        "exr/0005.exr: missing (dataset.json lists it)"]
    manifest["files_left_out"].append("exr/0005.exr")
    (png_folder / "pack.json").write_text(json.dumps(manifest))
    (png_folder / "exr").mkdir()
    shutil.copy(calib8_dataset / "exr" / "0005.exr", png_folder / "exr" / "0005.exr")
    assert verify_dataset(png_folder) == [
        "exr/0005.exr: present, but pack.json says it was left out"]


@pytest.mark.parametrize(("content", "expected"), [
    ("{not json", "pack.json: not JSON"),
    ('{"format": "zip"}', "pack.json: format: expected 'omnisynth-pack', got 'zip'"),
    ('{"format": "omnisynth-pack", "pack_version": 9}', "pack.json: pack_version: 9 is not"),
    ('{"format": "omnisynth-pack", "pack_version": 1, "left_out": ["png"], '
     '"files_left_out": []}', "pack.json: left_out: must list what was left out, of exr"),
])
def test_a_broken_pack_json_is_a_problem_and_every_exr_is_then_expected(png_folder, content,
                                                                        expected):
    (png_folder / "pack.json").write_text(content)
    problems = verify_dataset(png_folder, full=False)
    assert problems[0].startswith(expected), problems
    assert problems[1:] == [f"exr/{k:04d}.exr: missing (dataset.json lists it)"
                            for k in range(8)]
