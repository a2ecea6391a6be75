"""``omnisynth pack`` end to end: pack, verify the archive, unpack it elsewhere with tar, verify
the folder; a PNG-only pack's verify says what it skipped; a tampered archive fails verify
naming the member."""

from __future__ import annotations

import subprocess
import tarfile

import pytest

from omnisynth.commands import main


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".tar", ".tar.xz"])
def test_pack_verify_unpack_verify(calib8_dataset, tmp_path, capsys, suffix):
    out = tmp_path / f"calib8{suffix}"
    assert main(["pack", str(calib8_dataset), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith(f"wrote {out}: 8 frames, 31 members, ")
    assert captured.out.rstrip().endswith(f"check it with 'omnisynth verify {out}'")
    assert "packing: 8/8 frame" in captured.err  # progress (plain lines: not a terminal)
    assert main(["verify", str(out)]) == 0
    assert capsys.readouterr().out.startswith(f"{out}: ok (8 frames, 18 files, 31 members, "
                                              "checked in")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    done = subprocess.run(["tar", "xf", str(out), "-C", str(elsewhere)], capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    folder = elsewhere / calib8_dataset.name
    assert main(["verify", str(folder)]) == 0
    assert capsys.readouterr().out.startswith(f"{folder}: ok (8 frames, 18 files, checked")


def test_a_png_only_pack_verify_says_the_response_check_was_skipped(calib8_dataset, tmp_path,
                                                                    capsys):
    out = tmp_path / "png.tar.gz"
    assert main(["pack", str(calib8_dataset), "--out", str(out), "--without", "exr"]) == 0
    assert "without exr (see pack.json)" in capsys.readouterr().out
    assert main(["verify", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("skipped for 8 frames: ") and "camera response" in lines[0]
    assert lines[1].startswith(f"{out}: ok (8 frames, 10 files, 23 members, checked in")
    assert lines[1].endswith("; some checks skipped, see above)")


def test_a_tampered_archive_fails_verify_naming_the_member(calib8_dataset, tmp_path, capsys):
    out = tmp_path / "calib8.tar"
    assert main(["pack", str(calib8_dataset), "--out", str(out)]) == 0
    with tarfile.open(out) as tar:
        member = next(m for m in tar.getmembers() if m.name.endswith("exr/0006.exr"))
    data = bytearray(out.read_bytes())
    data[member.offset_data + member.size // 2] ^= 0x01  # a pixel, not the header
    out.write_bytes(bytes(data))
    capsys.readouterr()
    assert main(["verify", "--quick", str(out)]) == 1
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"{member.name}: sha256 does not match dataset.json (changed or "
                        "replaced)")
    assert lines[-1].startswith(f"{out}: 1 problem (checked in")
