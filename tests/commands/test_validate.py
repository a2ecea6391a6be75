"""``omnisynth validate --out``: the report folder is one run's, whole, or the earlier one
untouched (it was written in place: a rerun left stale calibrations beside the new report, a
full disk a new calibration beside the old report.md)."""

from __future__ import annotations

import errno
import os

import pytest

from omnisynth.commands import main

FAST = ("--noise", "0.2", "--calibrator", "opencv-omnidir-fixed")
"""Truth corners plus noise (no detector) and OpenCV's fixed-distortion solve: a few seconds."""


@pytest.mark.slow
def test_a_rerun_with_fewer_calibrators_leaves_no_earlier_file(calib8_dataset, tmp_path,
                                                               capsys):
    out = tmp_path / "report"
    assert main(["validate", str(calib8_dataset), *FAST, "--calibrator", "omnisynth",
                 "--out", str(out)]) == 0
    assert (out / "calibration_omnisynth.json").is_file()
    (out / "notes.txt").write_text("mine")  # the user's file beside the report
    capsys.readouterr()
    assert main(["validate", str(calib8_dataset), *FAST, "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err  # a folder with more is not replaced
    assert (out / "calibration_omnisynth.json").is_file() and (out / "notes.txt").is_file()
    (out / "notes.txt").unlink()  # an earlier report alone: replaced whole, no flag needed
    assert main(["validate", str(calib8_dataset), *FAST, "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "calibration_omnisynth.json" not in names
    assert "calibration_opencv-omnidir-fixed.json" in names and "report.md" in names
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]  # no stage left


@pytest.mark.slow
def test_a_full_disk_keeps_the_earlier_report_whole_and_adds_nothing(calib8_dataset, tmp_path,
                                                                      capsys, monkeypatch):
    """The disk fills when report.md is written, after the calibrations and the figures:
    the earlier report stays as it was, with no new file beside it and no stage."""
    import pathlib

    out = tmp_path / "report"
    out.mkdir()
    (out / "report.md").write_text("the earlier report")
    before = sorted(p.name for p in out.iterdir())
    real = pathlib.Path.write_text

    def full(self, *args, **kwargs):
        if self.name == "report.md":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return real(self, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    assert main(["validate", str(calib8_dataset), *FAST, "--out", str(out),
                 "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "disk is full" in err[-1] and "nothing was left behind" in err[-1]
    assert sorted(p.name for p in out.iterdir()) == before
    assert (out / "report.md").read_text() == "the earlier report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report"]


def test_a_bad_worker_count_is_one_line_before_anything_is_written(calib8_dataset, tmp_path,
                                                                    capsys, monkeypatch):
    """OMNISYNTH_WORKERS=two was a ValueError traceback from the pool's start."""
    monkeypatch.setenv("OMNISYNTH_WORKERS", "two")
    out = tmp_path / "report"
    assert main(["validate", str(calib8_dataset), *FAST, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["omnisynth: error: OMNISYNTH_WORKERS: must be an integer >= 0, got 'two'"]
    assert not out.exists()


@pytest.mark.slow
def test_ctrl_c_while_the_workers_start_is_one_line_and_leaves_nothing(calib8_dataset,
                                                                        tmp_path):
    """A Ctrl-C as detection begins, while the worker processes are still starting (they
    start at the command's start, in a background thread): the interpreter's shutdown used to
    race the start, with a traceback from the starting thread and one from a worker whose
    parent had gone. Now: exit 130, the interrupted line alone, no report folder."""
    import signal
    import subprocess
    import sys

    out = tmp_path / "report"
    command = [sys.executable, "-m", "omnisynth", "validate", str(calib8_dataset),
               "--out", str(out)]
    child = subprocess.Popen(command, stderr=subprocess.PIPE, text=True,
                             env={k: v for k, v in os.environ.items()
                                  if k != "OMNISYNTH_WORKERS"})
    first = child.stderr.readline()  # the first progress line: detection has begun
    assert first.startswith("detecting"), first
    child.send_signal(signal.SIGINT)
    rest = child.stderr.read()
    assert child.wait(timeout=60) == 130
    lines = [line for line in rest.splitlines()
             if not line.startswith(("detecting", "calibrating", "calibrator"))]
    assert lines == ["omnisynth: interrupted; nothing was written (the report folder "
                     "appears only when complete)"], rest
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []
