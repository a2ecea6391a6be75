"""A staged folder is whole or absent: never mixed with an earlier run, never deleting another
writer's live stage, a full disk said as such with nothing left behind."""

from __future__ import annotations

import errno
import os
from collections import namedtuple

import pytest

from omnisynth.core import locking
from omnisynth.core.reporting import OutputFolderError
from omnisynth.exports import staging
from omnisynth.exports.staging import stage_name, staged_files, staged_folder


def test_a_complete_stage_replaces_the_folder_and_leaves_nothing_of_the_earlier_run(tmp_path):
    out = tmp_path / "report"
    with staged_folder(out, overwrite=False) as stage:
        (stage / "report.md").write_text("first")
        (stage / "calibration_a.json").write_text("{}")
    with staged_folder(out, overwrite=True) as stage:
        (stage / "report.md").write_text("second")
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]  # no stale calibration
    assert (out / "report.md").read_text() == "second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_a_folder_that_is_not_empty_needs_overwrite_and_an_empty_one_does_not(tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    with staged_folder(out, overwrite=False) as stage:  # an empty folder: taken
        (stage / "a").write_text("x")
    with pytest.raises(OutputFolderError, match="not empty.*--overwrite"):
        with staged_folder(out, overwrite=False):
            raise AssertionError("never reached")
    assert (out / "a").read_text() == "x"


def test_a_failure_leaves_the_earlier_folder_and_no_stage(tmp_path):
    out = tmp_path / "report"
    out.mkdir()
    (out / "report.md").write_text("earlier")
    with pytest.raises(RuntimeError):
        with staged_folder(out, overwrite=True) as stage:
            (stage / "report.md").write_text("half")
            raise RuntimeError("boom")
    assert (out / "report.md").read_text() == "earlier"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_a_live_stage_of_another_writer_is_refused_in_one_line_and_kept(tmp_path):
    """Two writers to one OUT: the second is refused at once and never deletes the first's
    stage (the old code removed every OUT.partial-* and the first then failed)."""
    out = tmp_path / "export"
    live = stage_name(out, 4242)
    live.mkdir()
    (live / "half.png").write_text("the first writer's")
    fd = locking.hold(live)  # the first writer holds it
    try:
        with pytest.raises(OutputFolderError) as caught:
            with staged_folder(out, overwrite=False):
                raise AssertionError("never reached")
        message = str(caught.value)
        assert "\n" not in message and "being written by process 4242" in message
        assert (live / "half.png").read_text() == "the first writer's"
    finally:
        os.close(fd)


def test_a_killed_writers_stage_is_removed_by_the_next(tmp_path):
    out = tmp_path / "export"
    dead = stage_name(out, 4242)
    dead.mkdir()
    (dead / "half.png").write_text("x")
    (tmp_path / f".export.creating-{4243}").mkdir()
    with staged_folder(out, overwrite=False) as stage:
        (stage / "README.txt").write_text("done")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["export"]


def test_a_stale_stage_name_that_is_a_link_is_not_followed(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "keep.txt").write_text("keep")
    out = tmp_path / "export"
    stage_name(out, 4242).symlink_to(mine)
    with staged_folder(out, overwrite=False) as stage:
        (stage / "README.txt").write_text("done")
    assert (mine / "keep.txt").read_text() == "keep"


def test_a_full_disk_is_said_and_nothing_is_left(tmp_path):
    out = tmp_path / "export"
    with pytest.raises(OutputFolderError) as caught:
        with staged_folder(out, overwrite=False) as stage:
            (stage / "0.png").write_text("x")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(stage / "1.png"))
    assert "disk is full" in str(caught.value) and "nothing was left behind" in str(caught.value)
    assert list(tmp_path.iterdir()) == []


def test_a_write_that_fails_without_errno_on_a_full_disk_is_said_as_a_full_disk(
        tmp_path, monkeypatch):
    """OpenCV's imwrite returns False on a full disk, the export says "cannot write X.png";
    with the file system out of space that is a full disk, not a bad file."""
    from omnisynth.validate.errors import ValidationError

    full = namedtuple("statvfs", "f_bavail f_frsize f_files f_favail")(0, 4096, 100, 50)
    monkeypatch.setattr(staging.os, "statvfs", lambda _path: full)
    out = tmp_path / "export"
    with pytest.raises(OutputFolderError, match="disk is full.*cannot write 1.png"):
        with staged_folder(out, overwrite=False):
            raise ValidationError("cam0/data: cannot write 1.png")
    assert list(tmp_path.iterdir()) == []
    room = namedtuple("statvfs", "f_bavail f_frsize f_files f_favail")(1 << 20, 4096, 100, 50)
    monkeypatch.setattr(staging.os, "statvfs", lambda _path: room)
    with pytest.raises(ValidationError, match="cannot write"):  # space left: not the disk
        with staged_folder(out, overwrite=False):
            raise ValidationError("cam0/data: cannot write 1.png")


def test_a_destination_that_is_a_link_or_a_file_is_refused(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "real")
    with pytest.raises(OutputFolderError, match="symbolic link"):
        with staged_folder(tmp_path / "alias", overwrite=True):
            raise AssertionError("never reached")
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputFolderError, match="not a folder"):
        with staged_folder(tmp_path / "file", overwrite=True):
            raise AssertionError("never reached")


def test_staged_files_replace_an_earlier_report_beside_other_files(tmp_path):
    """navigate's folder keeps memory/; its report files are replaced, the index last, and a
    file the new run does not write (views.gif) does not stay from the earlier one."""
    (tmp_path / "memory").mkdir()
    (tmp_path / "memory" / "dataset.json").write_text("{}")
    for name in ("navigation.md", "navigation.json", "views.gif"):
        (tmp_path / name).write_text("earlier")
    with staged_files(tmp_path, ("navigation.json", "views.gif"), last="navigation.md") as s:
        (s / "navigation.json").write_text("new")
        (s / "navigation.md").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["memory", "navigation.json",
                                                          "navigation.md"]
    assert (tmp_path / "navigation.md").read_text() == "new"
    with pytest.raises(RuntimeError):
        with staged_files(tmp_path, ("navigation.json",), last="navigation.md") as s:
            (s / "navigation.md").write_text("half")
            raise RuntimeError("boom")
    assert (tmp_path / "navigation.md").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["memory", "navigation.json",
                                                          "navigation.md"]


def test_holds_only_recognises_an_earlier_runs_folder_and_nothing_else(tmp_path):
    from omnisynth.exports.staging import holds_only

    patterns = ("report.json", "*.png")
    out = tmp_path / "report"
    out.mkdir()
    assert not holds_only(out, patterns, "report.json")  # empty: no report.json
    (out / "report.json").write_text("{}")
    (out / "a.png").write_bytes(b"")
    assert holds_only(out, patterns, "report.json")
    (out / "notes.txt").write_text("mine")
    assert not holds_only(out, patterns, "report.json")  # a file of the user's
    (out / "notes.txt").unlink()
    (out / "b.png").symlink_to(tmp_path / "elsewhere.png")
    assert not holds_only(out, patterns, "report.json")  # a link is never ours
    (out / "b.png").unlink()
    (out / "sub.png").mkdir()
    assert not holds_only(out, patterns, "report.json")  # nor a folder
    assert not holds_only(tmp_path / "missing", patterns, "report.json")
