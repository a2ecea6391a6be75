"""``omnisynth.exports.pack``: the archive's members and their order, the same bytes every time
(tar, gzip, xz), atomic writes, and the refusals before anything is written."""

from __future__ import annotations

import hashlib
import json
import shutil
import tarfile

import pytest

from omnisynth.core.reporting import OutputFolderError
from omnisynth.exports import pack as pack_module
from omnisynth.exports.pack import pack_dataset
from omnisynth.validate.errors import ValidationError


@pytest.fixture(scope="module")
def packed(calib8_dataset, tmp_path_factory):
    """calib8 packed twice as a plain tar (two folders) and once PNG-only."""
    out = tmp_path_factory.mktemp("packs")
    for k in (1, 2):
        pack_dataset(calib8_dataset, out / f"{k}.tar")
    pack_dataset(calib8_dataset, out / "png.tar", without=("exr",))
    return out


def test_the_members_are_the_dataset_in_a_fixed_order_with_fixed_metadata(calib8_dataset,
                                                                           packed):
    top = calib8_dataset.name
    raw = json.loads((calib8_dataset / "dataset.json").read_text())
    with tarfile.open(packed / "1.tar") as tar:
        members = tar.getmembers()
    names = [m.name for m in members]
    frames = [n for f in raw["frames"] for n in (f["exr"], f"frames/{f['id']}.json", f["image"])]
    assert names == [top, *(f"{top}/{d}" for d in ("exr", "frames", "images")),
                     f"{top}/dataset.json", f"{top}/README.md", f"{top}/contact_sheet.png",
                     *(f"{top}/{n}" for n in frames)]
    for m in members:
        assert (m.mtime, m.uid, m.gid, m.uname, m.gname) == (0, 0, 0, "", "")
        assert m.mode == (0o755 if m.isdir() else 0o644) and (m.isdir() or m.isfile())
    with tarfile.open(packed / "1.tar") as tar:
        for name in ("dataset.json", *raw["files"]):
            assert tar.extractfile(f"{top}/{name}").read() == (calib8_dataset / name
                                                               ).read_bytes(), name


def test_a_png_only_pack_leaves_the_exrs_out_and_says_so(calib8_dataset, packed):
    top = calib8_dataset.name
    with tarfile.open(packed / "png.tar") as tar:
        names = tar.getnames()
        manifest = json.loads(tar.extractfile(f"{top}/pack.json").read())
        assert tar.extractfile(f"{top}/dataset.json").read() == (
            calib8_dataset / "dataset.json").read_bytes()  # the dataset's own
    assert not [n for n in names if n.endswith(".exr") or n == f"{top}/exr"]
    assert names.index(f"{top}/pack.json") == names.index(f"{top}/dataset.json") + 1
    assert manifest["format"] == "omnisynth-pack" and manifest["left_out"] == ["exr"]
    assert manifest["files_left_out"] == [f"exr/{k:04d}.exr" for k in range(8)]


@pytest.mark.slow
@pytest.mark.parametrize("compress", ["none", "gz", "xz"])
def test_packing_twice_gives_the_same_bytes(calib8_dataset, tmp_path, compress, packed):
    suffix = {"none": ".tar", "gz": ".tar.gz", "xz": ".tar.xz"}[compress]
    digests = []
    for k in (1, 2):
        out = tmp_path / f"{k}{suffix}"
        pack_dataset(calib8_dataset, out, compress=compress)
        digests.append(hashlib.sha256(out.read_bytes()).hexdigest())
        if compress == "gz":
            head = out.read_bytes()[:10]
            # RFC 1952: FLG without FNAME (no file name), MTIME 0, OS 255 (unknown)
            assert head[3] == 0 and head[4:8] == bytes(4) and head[9] == 255
    assert digests[0] == digests[1]
    assert (packed / "1.tar").read_bytes() == (packed / "2.tar").read_bytes()
    with tarfile.open(tmp_path / f"1{suffix}") as tar:  # the same members whatever the codec
        assert tar.getnames() == tarfile.open(packed / "1.tar").getnames()


def test_a_broken_dataset_is_refused_and_nothing_is_written(calib8_dataset, tmp_path):
    ds = tmp_path / "ds"
    shutil.copytree(calib8_dataset, ds)
    png = ds / "images" / "0002.png"
    png.write_bytes(png.read_bytes()[:-1] + b"\x01")
    with pytest.raises(ValidationError) as err:
        pack_dataset(ds, tmp_path / "x.tar")
    message = str(err.value)
    assert "\n" not in message and "failed verification (1 problem; first: images/0002.png: " \
        "sha256 does not match" in message
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_an_existing_archive_is_kept_unless_overwrite(calib8_dataset, tmp_path):
    out = tmp_path / "x.tar"
    out.write_text("mine\n")
    with pytest.raises(OutputFolderError, match="exists.*--overwrite"):
        pack_dataset(calib8_dataset, out)
    assert out.read_text() == "mine\n"
    pack_dataset(calib8_dataset, out, overwrite=True)
    assert tarfile.is_tarfile(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.tar"]  # no temporary left


@pytest.mark.parametrize(("out", "compress", "expected"), [
    ("x.zip", None, "must end in .tar"),
    ("x.tar.gz", "xz", "--compress xz"),
    ("ds/x.tar", None, "inside DATASET"),
    ("nowhere/x.tar", None, "does not exist"),
])
def test_bad_output_names_are_refused(calib8_dataset, tmp_path, out, compress, expected):
    ds = tmp_path / "ds"
    shutil.copytree(calib8_dataset, ds)
    before = sorted(str(p) for p in tmp_path.rglob("*"))
    with pytest.raises((ValidationError, OutputFolderError), match=expected):
        pack_dataset(ds, tmp_path / out, compress=compress)
    assert sorted(str(p) for p in tmp_path.rglob("*")) == before


def test_a_failure_while_packing_leaves_no_archive_and_no_temporary(calib8_dataset, tmp_path,
                                                                    monkeypatch):
    added = []
    real = pack_module._add

    def failing(tar, dataset, top, member):
        if len(added) == 10:
            raise KeyboardInterrupt  # Ctrl-C in the middle
        added.append(member.name)
        real(tar, dataset, top, member)

    monkeypatch.setattr(pack_module, "_add", failing)
    with pytest.raises(KeyboardInterrupt):
        pack_dataset(calib8_dataset, tmp_path / "x.tar")
    assert list(tmp_path.iterdir()) == []


def test_a_file_changed_after_verification_is_not_packed(calib8_dataset, tmp_path,
                                                         monkeypatch):
    ds = tmp_path / "ds"
    shutil.copytree(calib8_dataset, ds)
    real = pack_module._add

    def changing(tar, dataset, top, member):
        if member.name == "images/0001.png":
            path = dataset / member.name
            path.write_bytes(path.read_bytes()[:-1] + b"\x02")
        real(tar, dataset, top, member)

    monkeypatch.setattr(pack_module, "_add", changing)
    with pytest.raises(ValidationError, match="images/0001.png changed while"):
        pack_dataset(ds, tmp_path / "x.tar")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_progress_counts_the_frames_packed(calib8_dataset, tmp_path):
    seen = []
    pack_dataset(calib8_dataset, tmp_path / "x.tar",
                 progress=lambda stage, done, total: seen.append((stage, done, total)))
    assert [s for s in seen if s[0] == "packing"] == [("packing", k, 8) for k in range(1, 9)]
    assert [s for s in seen if s[0] == "verifying"] == [("verifying", k, 8) for k in range(1, 9)]
