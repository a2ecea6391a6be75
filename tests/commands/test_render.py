"""``omnisynth render --out``: a folder of its own, never written or emptied through a link,
never read until it hangs, no skeleton left by a check that fails."""

from __future__ import annotations

import hashlib
import os
import threading

import pytest

from omnisynth.commands import main
from tests.conftest import SCENES

SMALL = ["--resolution", "64x48", "--spp", "1"]
"""scenes/table3.toml at 64x48 and 1 spp: well under a second a frame."""


def render(out, *extra):
    return main(["render", str(SCENES / "table3.toml"), "--out", str(out), *SMALL, *extra])


def digests(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


def within(seconds, work):
    """``work()`` in a thread; fail past ``seconds`` (the old reader blocked on a FIFO)."""
    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("value", work()), daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"render still running after {seconds} s"
    return result["value"]


def test_an_images_folder_linked_to_another_dataset_is_never_written_or_emptied(tmp_path,
                                                                                capsys):
    """The old writer followed D/images into the other dataset: it overwrote its PNGs, and
    with --overwrite deleted its frames."""
    other = tmp_path / "other"
    assert render(other, "--frames", "3") == 0
    before = digests(other / "images")
    out = tmp_path / "D"
    out.mkdir()
    (out / "images").symlink_to(other / "images")
    capsys.readouterr()
    for extra in ((), ("--overwrite",)):
        assert render(out, "--frames", "2", *extra) == 2
        line = one_line(capsys)
        assert "--out" in line and "images is a symbolic link" in line
        assert digests(other / "images") == before
    assert sorted(p.name for p in out.iterdir()) == ["images"]  # nothing else made


@pytest.mark.parametrize("name", ["dataset.json", "frames/0000.json"])
def test_a_fifo_in_the_output_folder_is_one_line_not_a_hang(tmp_path, capsys, name):
    out = tmp_path / "D"
    (out / "frames").mkdir(parents=True)
    os.mkfifo(out / name)
    assert within(60, lambda: render(out, "--frames", "1")) == 2
    line = one_line(capsys)
    assert "--out" in line and ("dataset.json" in line or "frames/0000.json" in line)


def test_dev_zero_linked_as_dataset_json_is_refused(tmp_path, capsys):
    out = tmp_path / "D"
    out.mkdir()
    (out / "dataset.json").symlink_to("/dev/zero")
    assert within(60, lambda: render(out, "--frames", "1")) == 2
    assert "dataset.json (a symbolic link)" in one_line(capsys)


def test_a_deeply_nested_dataset_json_in_the_output_folder_is_one_line(tmp_path, capsys):
    out = tmp_path / "D"
    out.mkdir()
    (out / "dataset.json").write_text("[" * 200_000 + "]" * 200_000)
    assert render(out, "--frames", "1") == 2
    line = one_line(capsys)
    assert "dataset.json" in line and "RecursionError" not in line


def test_an_executor_that_fails_before_the_first_frame_leaves_no_folder(tmp_path, capsys,
                                                                       monkeypatch):
    """``--ray-address auto`` with no cluster failed when the frames started, after the
    folder and its subfolders were made: an empty skeleton stayed."""
    from omnisynth.commands import render as command
    from omnisynth.render.executors import ExecutorError, LocalExecutor

    class Unreachable(LocalExecutor):
        def run(self, spec, frames, store):
            raise ExecutorError("--ray-address auto: cannot start or reach a Ray cluster")

    monkeypatch.setattr(command, "executor_from", lambda _args: Unreachable())
    out = tmp_path / "nested" / "D"
    assert render(out, "--frames", "1") == 2
    err = capsys.readouterr().err.strip().splitlines()  # the progress line, then the error
    assert err[-1].startswith("omnisynth: error: --ray-address auto")
    assert not out.exists()
