"""``verify_archive``: a pack is checked without unpacking it beside itself (a private temporary
folder, removed after), every problem names the member, and members that could escape the
folder (links, absolute names, ``..``) are refused and never written."""

from __future__ import annotations

import io
import json
import lzma
import subprocess
import tarfile
import tempfile

import pytest

from omnisynth.exports.pack import pack_dataset
from omnisynth.validate.dataset.archive import archive_suffix, is_archive, verify_archive
from omnisynth.validate.dataset.verify import verify_dataset

SHA = "sha256 does not match dataset.json (changed or replaced)"


@pytest.fixture(scope="module")
def archive(calib8_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("archive") / "calib8.tar"
    pack_dataset(calib8_dataset, out)
    return out


@pytest.fixture
def private_tmp(tmp_path, monkeypatch):
    """tempfile's folder for this test, to see what verify leaves there."""
    folder = tmp_path / "tmpdir"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def test_a_pack_verifies_in_a_temporary_folder_it_removes(archive, calib8_dataset,
                                                          private_tmp):
    check = verify_archive(archive)
    assert check.problems == [] and check.notes == []
    assert check.top == calib8_dataset.name and (check.frames, check.files) == (8, 18)
    assert check.members == 4 + 3 + 3 * 8
    assert list(private_tmp.iterdir()) == []
    assert sorted(p.name for p in archive.parent.iterdir()) == ["calib8.tar"]


def test_the_pack_unpacked_by_tar_verifies(archive, tmp_path):
    done = subprocess.run(["tar", "xf", str(archive), "-C", str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    (folder,) = tmp_path.iterdir()
    assert verify_dataset(folder) == []


def test_a_tampered_member_is_named(archive, tmp_path, private_tmp):
    data = bytearray(archive.read_bytes())
    with tarfile.open(archive) as tar:
        member = next(m for m in tar.getmembers() if m.name.endswith("images/0003.png"))
    data[member.offset_data + member.size // 2] ^= 0xFF  # one bit of the image, in place
    bad = tmp_path / "bad.tar"
    bad.write_bytes(bytes(data))
    check = verify_archive(bad, full=False)
    assert check.problems == [f"{member.name}: {SHA}"]
    assert list(private_tmp.iterdir()) == []


def test_a_truncated_compressed_pack_is_a_problem(archive, tmp_path, private_tmp):
    xz = tmp_path / "cut.tar.xz"
    xz.write_bytes(lzma.compress(archive.read_bytes(), preset=0)[:200_000])
    check = verify_archive(xz)
    assert check.problems == ["cut.tar.xz: not a complete tar archive (unexpected end of "
                              "data)"]
    assert list(private_tmp.iterdir()) == []


def _tar(path, members):
    """A tar of (name, bytes | None for a folder | ("symlink", target))."""
    with tarfile.open(path, "w") as tar:
        for name, content in members:
            info = tarfile.TarInfo(name)
            if content is None:
                info.type = tarfile.DIRTYPE
                tar.addfile(info)
            elif isinstance(content, tuple):
                info.type, info.linkname = tarfile.SYMTYPE, content[1]
                tar.addfile(info)
            else:
                info.size = len(content)
                tar.addfile(info, io.BytesIO(content))


def test_members_that_could_leave_the_folder_are_refused_and_not_written(archive, tmp_path,
                                                                          private_tmp):
    with tarfile.open(archive) as tar:
        top = tar.getnames()[0]
        raw = tar.extractfile(f"{top}/dataset.json").read()
    evil = tmp_path / "evil.tar"
    _tar(evil, [(top, None), (f"{top}/dataset.json", raw),
                (f"{top}/images", None), (f"{top}/images/link.png", ("symlink", "/etc/passwd")),
                (f"{top}/../escaped.txt", b"x"), ("/tmp/absolute.txt", b"x"),
                ("elsewhere/file.txt", b"x"), (f"{top}/notes.txt", b"x")])
    problems = verify_archive(evil).problems
    assert "evil.tar: member 'calib8_0/../escaped.txt'".replace("calib8_0", top) in " ".join(
        problems)
    assert any("'/tmp/absolute.txt': not a relative name" in p for p in problems)
    assert any("'elsewhere/file.txt': outside the dataset's folder" in p for p in problems)
    assert f"{top}/images/link.png: a symbolic link to '/etc/passwd'; a pack holds only " \
        "folders and regular files (not unpacked)" in problems
    assert f"{top}/notes.txt: not part of the dataset (dataset.json does not list it)" \
        in problems
    assert f"{top}/images/0000.png: missing (dataset.json lists it)" in problems
    assert not (tmp_path / "escaped.txt").exists() and list(private_tmp.iterdir()) == []


def test_what_is_an_archive():
    from pathlib import Path

    assert archive_suffix(Path("a.tar.xz")) == ".tar.xz" and archive_suffix(Path("a.TGZ"))
    assert archive_suffix(Path(".tar")) is None and archive_suffix(Path("a.zip")) is None
    assert not is_archive(Path("/nonexistent.tar"))


def test_an_empty_archive_holds_no_dataset(tmp_path):
    empty = tmp_path / "empty.tar"
    _tar(empty, [])
    assert verify_archive(empty).problems == ["empty.tar: an empty archive (no dataset folder "
                                              "in it)"]
    assert json.dumps(verify_archive(empty).notes) == "[]"


def test_a_rig_pack_holds_every_cameras_sidecars_and_verifies(tmp_path, mitsuba_llvm):
    """A rig's frames' resume records are ``cam/frames/ID.json``: packed (so a render can
    resume into the unpacked folder) and accepted as the dataset's; a PNG-only pack too."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import rig_data

    dataset = tmp_path / "rig"
    write_dataset(parse_spec(rig_data()), dataset)
    sidecars = sorted(p.relative_to(dataset).as_posix() for p in dataset.glob("*/frames/*"))
    assert len(sidecars) == 4
    for without in ((), ("exr",)):
        out = tmp_path / f"rig{len(without)}.tar"
        pack_dataset(dataset, out, without=without)
        with tarfile.open(out) as tar:
            names = sorted(m.name.split("/", 1)[1] for m in tar.getmembers()
                           if "/frames/" in m.name and m.isfile())
        assert names == sidecars
        check = verify_archive(out)
        assert check.problems == [] and check.frames == 4
