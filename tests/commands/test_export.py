"""``omnisynth export --out``: two writers to one folder, and a full disk, each one clear line
with nothing lost or left behind."""

from __future__ import annotations

import os
from collections import namedtuple

from omnisynth.commands import main
from omnisynth.core import locking
from omnisynth.exports.staging import stage_name


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def test_a_second_export_to_the_same_folder_is_refused_and_the_first_is_untouched(
        room_dataset, tmp_path, capsys):
    """The old second export deleted the first's live staging folder, and the first then
    failed with "cannot write X.png"."""
    out = tmp_path / "euroc"
    first = stage_name(out, 31337)  # the first export, half-way: its stage, locked
    (first / "mav0").mkdir(parents=True)
    (first / "mav0" / "0.png").write_bytes(b"half")
    fd = locking.hold(first)
    try:
        assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(out)]) == 2
        line = one_line(capsys)
        assert "--out" in line and "being written by process 31337" in line
        assert (first / "mav0" / "0.png").read_bytes() == b"half"
        assert sorted(p.name for p in tmp_path.iterdir()) == [first.name]
    finally:
        os.close(fd)
    # once the first is gone (killed: its lock released), the next export proceeds
    assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["euroc"]


def test_a_full_disk_during_an_export_is_said_as_such_and_leaves_nothing(
        room_dataset, tmp_path, capsys, monkeypatch):
    """OpenCV's imwrite returns False on a full disk; the export said "cannot write X.png"."""
    from omnisynth.exports import euroc, staging

    monkeypatch.setattr(euroc.cv2, "imwrite", lambda *_args: False)
    full = namedtuple("statvfs", "f_bavail f_frsize f_files f_favail")(0, 4096, 100, 0)
    monkeypatch.setattr(staging.os, "statvfs", lambda _path: full)
    out = tmp_path / "euroc"
    assert main(["export", str(room_dataset), "--format", "euroc", "--out", str(out)]) == 2
    line = one_line(capsys)
    assert "--out" in line and "disk is full" in line and "nothing was left behind" in line
    assert list(tmp_path.iterdir()) == []
