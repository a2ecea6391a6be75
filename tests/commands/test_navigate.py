"""``omnisynth navigate --out``: its memory/ is its own, and the spec it reads stays outside."""

from __future__ import annotations

from omnisynth.commands import main
from tests.conftest import SCENES


def test_a_memory_folder_linked_to_another_dataset_is_refused_before_any_work(tmp_path,
                                                                              capsys):
    """navigate renders its memory into DIR/memory (resumable, with --overwrite removing
    stale frames): a link there would have been written and emptied through."""
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep.png").write_bytes(b"theirs")
    out = tmp_path / "nav"
    out.mkdir()
    (out / "memory").symlink_to(other)
    assert main(["navigate", str(SCENES / "navigation.toml"), "--out", str(out), "--keys", "2",
                 "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "memory is a symbolic link" in err[0]
    assert sorted(p.name for p in other.iterdir()) == ["keep.png"]
    assert sorted(p.name for p in out.iterdir()) == ["memory"]
