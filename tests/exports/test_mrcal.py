"""The mrcal export (omnisynth/exports/mrcal.py) names its images after the frame ids: an id
that is a path is refused, at load and again in the export, and nothing is written outside
--out, with --no-verify too."""

from __future__ import annotations

import pytest

from omnisynth.commands import main
from omnisynth.exports import mrcal
from omnisynth.exports.timing import Clock
from omnisynth.validate.dataset.load import load_dataset
from omnisynth.validate.errors import ValidationError
from tests.validate.dataset.test_load import rewrite, write_tiny_dataset

ESCAPE = "../../../../outside/pwned"


def test_the_truth_export_of_a_tiny_dataset(tmp_path):
    write_tiny_dataset(tmp_path / "ds")
    out = tmp_path / "out"
    assert main(["export", str(tmp_path / "ds"), "--format", "mrcal", "--truth", "--no-verify",
                 "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "images").iterdir()) == ["0000.png", "0001.png"]
    rows = (out / "corners.vnl").read_text().splitlines()
    assert len(rows) == 1 + 2 * 9 and rows[1].startswith("images/0000.png 10.0 8.0 0")


def test_a_frame_id_that_is_a_path_writes_nothing_outside(tmp_path, capsys):
    """Before: ``images/../../../../outside/pwned.png`` was written outside --out."""
    root = tmp_path / "a" / "b" / "c" / "ds"
    write_tiny_dataset(root)
    rewrite(root, lambda raw: raw["frames"][1].update(id=ESCAPE))
    out = tmp_path / "a" / "b" / "c" / "out"
    (tmp_path / "a" / "outside").mkdir()  # where out.partial-N/images/../../../../ leads
    assert main(["export", str(root), "--format", "mrcal", "--truth", "--no-verify", "--out",
                 str(out)]) == 2
    said = capsys.readouterr().err.strip().splitlines()
    assert len(said) == 1 and "frames[1].id" in said[0] and "is not a frame id" in said[0]
    assert not out.exists()
    assert not any(tmp_path.rglob("pwned*"))


def test_the_export_checks_the_ids_it_is_given(tmp_path):
    """A Dataset made elsewhere (or changed after loading): the export's own check."""
    write_tiny_dataset(tmp_path / "ds")
    dataset = load_dataset(tmp_path / "ds")
    dataset.raw["frames"][1]["id"] = ESCAPE
    (tmp_path / "stage").mkdir()
    with pytest.raises(ValidationError, match=r"frames\[1\]\.id: .* is not a frame id"):
        mrcal.export(dataset, tmp_path / "stage", Clock(), truth=True)
    assert not any(tmp_path.rglob("pwned*"))
    dataset.raw["frames"][1]["id"] = "0001"
    dataset.raw["frames"][1]["image"] = "../outside.png"
    (tmp_path / "stage2").mkdir()
    with pytest.raises(ValidationError, match=r"frames\[1\]\.image: '../outside.png' is not"):
        mrcal.export(dataset, tmp_path / "stage2", Clock(), truth=True)
    assert not (tmp_path / "outside.png").exists()
