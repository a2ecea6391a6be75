"""The dataset card: README.md's content, its sha256sum line run as written, the contact sheet
(size, labels, thumbnails, sampling, bytes), and the spec's [dataset] table carried into
dataset.json and the card without changing a frame."""

from __future__ import annotations

import hashlib
import io
import json
import re
import shutil
import subprocess
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from omnisynth.core.version import __version__
from omnisynth.render.dataset_card import (
    LABEL_HEIGHT,
    SHEET_KEY,
    SHEET_MAX_FRAMES,
    SHEET_MAX_WIDTH,
    VERIFY_SHA256SUM,
    VERIFY_SHA256SUM_JQ,
    card_files,
    label_image,
    sampled_frames,
    sheet_layout,
)
from omnisynth.render.dataset_folder import sha256_file
from omnisynth.render.dataset_format import CARD_CONTACT_SHEET, CARD_README, FORMAT_VERSION
from tests.conftest import SCENES

LICENSED = """
[dataset]
license = "CC-BY-4.0"
authors = ["Ada Lovelace", "Charles Babbage"]
description = \"\"\"
A calibration set for the unified model.

Made for the tests.
\"\"\"
"""


def _sh_blocks(text: str) -> list[str]:
    return [line for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S)
            for line in block.splitlines() if line.strip()]


def test_the_card_states_the_dataset(calib8_dataset):
    card = (calib8_dataset / CARD_README).read_text()
    raw = json.loads((calib8_dataset / "dataset.json").read_text())
    assert card.startswith("<!-- omnisynth dataset card")
    assert "\n# orifl190_calib\n" in card and raw["description"] in card
    rows = dict(re.findall(r"^\| ([a-z ]+) \| (.*) \|$", card, flags=re.M))
    assert rows["camera model"].startswith("`omnidir`: the unified sphere model")
    assert rows["lens parameters"].startswith("xi = 2.916, fu = 870.6, fv = 868.34, s = 0, "
                                              "u0 = 327.37, v0 = 231.87, k1 = 0")
    assert rows["image size"] == "640 x 480 pixels"
    # the image sees rays up to 109.9 degrees off the axis (the model's circle: 220.1 degrees,
    # cut by the image's edges; 88.6 % of the pixels inside it): camera show's figure, on
    # every pixel of the 640 x 480 image
    assert rows["field of view"].startswith("219.9 degrees over the image")
    assert "220.1 degrees" in rows["field of view"] and "88.6 %" in rows["field of view"]
    assert rows["frames"].startswith("8: `images/NNNN.png`")
    assert rows["targets"] == ("1: `board`, checkerboard, 8 x 6 inner corners (48 corners), "
                               "50 mm squares, printed 0.55 x 0.45 m")
    assert rows["rendering"].startswith("8 samples per pixel, Mitsuba variant `llvm_ad_rgb`, "
                                        "max depth 2, seed 2007")
    assert rows["spec"].startswith("`orifl190_calib.toml`")
    assert rows["licence"].startswith("not stated") and rows["authors"].startswith("not stated")
    assert (f"omnisynth {__version__}, dataset format {FORMAT_VERSION}, Mitsuba "
            in rows["software"])
    assert "omnisynth verify ." in _sh_blocks(card)
    assert 'dataset = omnisynth.load(".")  # this folder; from elsewhere, its path' in card
    assert calib8_dataset.name not in card  # the card does not depend on the folder's name
    assert VERIFY_SHA256SUM in _sh_blocks(card) and VERIFY_SHA256SUM_JQ in _sh_blocks(card)
    for name in (CARD_README, CARD_CONTACT_SHEET):
        assert raw["files"][name] == sha256_file(calib8_dataset / name)


@pytest.mark.parametrize("tool", ["python3", "jq"])
def test_the_cards_sha256sum_line_checks_every_file_as_written(calib8_dataset, tmp_path, tool):
    """The card's own command line, taken from README.md and run by the shell in the folder:
    every listed file OK; then a changed image FAILED, by name."""
    if shutil.which(tool) is None or shutil.which("sha256sum") is None:
        pytest.skip(f"{tool} or sha256sum is not installed")
    folder = tmp_path / "ds"
    shutil.copytree(calib8_dataset, folder)
    line = next(c for c in _sh_blocks((folder / CARD_README).read_text())
                if c.startswith(tool) and "sha256sum -c" in c)
    files = json.loads((folder / "dataset.json").read_text())["files"]
    ok = subprocess.run(line, shell=True, cwd=folder, capture_output=True, text=True,
                        timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert sorted(ok.stdout.splitlines()) == sorted(f"{name}: OK" for name in files)
    png = folder / "images" / "0003.png"
    png.write_bytes(png.read_bytes()[:-1] + b"\x00")
    bad = subprocess.run(line, shell=True, cwd=folder, capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode != 0 and "images/0003.png: FAILED" in bad.stdout


def test_the_contact_sheet_holds_every_frame_labelled(calib8_dataset):
    data = (calib8_dataset / CARD_CONTACT_SHEET).read_bytes()
    raw = json.loads((calib8_dataset / "dataset.json").read_text())
    with Image.open(io.BytesIO(data)) as img:
        img.load()
        sheet, text = np.asarray(img.convert("RGB")), dict(img.text)
        assert img.mode == "RGB"
    layout = json.loads(text[SHEET_KEY])
    ids = [f["id"] for f in raw["frames"]]
    assert [cell["id"] for cell in layout["frames"]] == ids and layout["of"] == 8
    cols, rows, w, h = sheet_layout(8, 640, 480)
    assert (cols, rows) == (3, 3) and sheet.shape[1] <= SHEET_MAX_WIDTH
    assert sheet.shape[:2] == (4 + rows * (h + LABEL_HEIGHT + 4), 4 + cols * (w + 4))
    for cell, frame in zip(layout["frames"], raw["frames"], strict=True):
        x, y = cell["x"], cell["y"]
        assert (cell["width"], cell["height"]) == (w, h)
        label = sheet[y + h:y + h + LABEL_HEIGHT, x:x + w]
        assert np.array_equal(label, label_image(frame["id"], w)), frame["id"]
        assert (label < 128).any()  # there is text in it
        bgr = cv2.imread(str(calib8_dataset / frame["image"]), cv2.IMREAD_COLOR)
        thumb = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)[:, :, ::-1]
        assert np.array_equal(sheet[y:y + h, x:x + w], thumb), frame["id"]
    labels = {f["id"]: label_image(f["id"], w) for f in raw["frames"]}
    assert len({v.tobytes() for v in labels.values()}) == 8  # each id its own label


def test_a_long_dataset_shows_an_even_sample_of_at_most_64_frames():
    chosen = sampled_frames(301)
    assert len(chosen) == SHEET_MAX_FRAMES == len(set(chosen))
    assert chosen[0] == 0 and chosen[-1] == 300 and chosen == sorted(chosen)
    steps = np.diff(chosen)
    assert steps.min() >= 4 and steps.max() <= 5  # even: 300 / 63 = 4.76
    assert sampled_frames(25) == list(range(25))
    cols, rows, w, h = sheet_layout(64, 4096, 3072)
    assert (cols, rows) == (8, 8) and 4 + cols * (w + 4) <= SHEET_MAX_WIDTH
    assert sheet_layout(1, 640, 480)[2:] == (640, 480)  # never enlarged


def test_the_card_files_are_the_same_bytes_every_time(calib8_dataset):
    raw = json.loads((calib8_dataset / "dataset.json").read_text())
    again = card_files(calib8_dataset, raw, "orifl190_calib.toml")
    for name, data in again.items():
        assert hashlib.sha256(data).hexdigest() == raw["files"][name], name


def _spec(tmp_path: Path, extra: str = ""):
    from omnisynth.render.overrides import Overrides, apply_overrides
    from omnisynth.render.spec import load_spec

    path = tmp_path / "orifl190_calib.toml"
    path.write_text((SCENES / "orifl190_calib.toml").read_text() + extra)
    return apply_overrides(load_spec(path), Overrides(resolution=(80, 60), spp=1))


def test_the_dataset_table_reaches_dataset_json_and_the_card_and_changes_no_frame(
        tmp_path, mitsuba_llvm):
    """[dataset] is carried into dataset.json and the card; the frames (images, EXRs,
    sidecars with their run key) are byte for byte those of the same spec without it."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.validate.dataset.verify import verify_dataset

    plain, licensed = tmp_path / "plain" / "ds", tmp_path / "licensed" / "ds"
    for folder in (plain, licensed):
        folder.parent.mkdir()
    write_dataset(_spec(plain.parent), plain, frame_limit=2)
    data = write_dataset(_spec(licensed.parent, LICENSED), licensed, frame_limit=2)
    assert data["dataset"] == {"license": "CC-BY-4.0",
                               "authors": ["Ada Lovelace", "Charles Babbage"],
                               "description": "A calibration set for the unified model.\n\n"
                                              "Made for the tests."}
    assert tomllib.loads(LICENSED)["dataset"]["license"] == data["spec"]["dataset"]["license"]
    card = (licensed / CARD_README).read_text()
    assert "| licence | `CC-BY-4.0` (SPDX) |" in card
    assert "| authors | Ada Lovelace, Charles Babbage |" in card
    assert "A calibration set for the unified model.\n\nMade for the tests.\n" in card
    before = json.loads((plain / "dataset.json").read_text())
    assert "dataset" not in before and data["run_key"] == before["run_key"]
    frame_files = sorted(str(p.relative_to(plain)) for sub in ("images", "exr", "frames")
                         for p in (plain / sub).iterdir())
    assert len(frame_files) == 6
    for name in frame_files:
        assert (plain / name).read_bytes() == (licensed / name).read_bytes(), name
    assert verify_dataset(licensed) == []
    # an edited licence in dataset.json is caught by the full check
    raw = json.loads((licensed / "dataset.json").read_text())
    raw["dataset"]["license"] = "MIT"
    (licensed / "dataset.json").write_text(json.dumps(raw))
    assert verify_dataset(licensed) == ["dataset.json: dataset.license: 'MIT', unlike the "
                                        "spec's [dataset]"]


def test_the_cards_verify_and_load_lines_work_in_the_folder(calib8_dataset, monkeypatch,
                                                            capsys):
    from omnisynth.commands import main

    card = (calib8_dataset / CARD_README).read_text()
    verify = next(c for c in _sh_blocks(card) if c.startswith("omnisynth verify"))
    monkeypatch.chdir(calib8_dataset)
    assert main(verify.split()[1:]) == 0
    assert capsys.readouterr().out.startswith(".: ok (8 frames, 18 files")
    load = re.search(r"^dataset = (omnisynth\.load\(.*?\))", card, flags=re.M).group(1)
    assert load == 'omnisynth.load(".")'
