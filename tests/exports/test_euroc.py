"""The EuRoC export (omnisynth/exports/euroc.py) reads only the dataset's own images: names
that leave the folder are refused, at load and again where the export reads them."""

from __future__ import annotations

import pytest

from omnisynth.commands import main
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
