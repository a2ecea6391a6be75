"""``omnisynth view``: the site written and announced, verify first (--no-verify skips it),
an existing site replaced only with --overwrite."""

from __future__ import annotations

import shutil

import pytest

from omnisynth.commands import main

pytestmark = pytest.mark.slow  # on the rendered calib8 dataset


def test_view_writes_the_site_with_progress_and_replaces_it_only_when_asked(
        calib8_dataset, tmp_path, capsys):
    site = tmp_path / "site"
    assert main(["view", str(calib8_dataset), "--out", str(site)]) == 0
    out, err = capsys.readouterr()
    assert out.startswith(f"wrote the viewer of 8 frames to {site} (")
    assert (site / "index.html").as_uri() in out
    assert "writing: 8/8 frame" in err  # the progress, frames written
    assert sorted(p.name for p in site.iterdir()) == [
        "images", "index.html", "layers", "legend-distance.png", "thumbs", "viewer.css",
        "viewer.js"]
    assert main(["view", str(calib8_dataset), "--out", str(site)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["view", str(calib8_dataset), "--out", str(site), "--overwrite"]) == 0


def test_a_dataset_that_fails_verification_is_refused_unless_no_verify(calib8_dataset,
                                                                       tmp_path, capsys):
    ds = tmp_path / "ds"
    shutil.copytree(calib8_dataset, ds)
    with open(ds / "images" / "0003.png", "ab") as f:  # after IEND: still a readable PNG
        f.write(b"changed")
    site = tmp_path / "site"
    assert main(["view", str(ds), "--out", str(site)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "failed verification" in err and "0003.png" in err
    assert not site.exists()
    assert main(["view", str(ds), "--out", str(site), "--no-verify"]) == 0
    assert (site / "index.html").is_file()
