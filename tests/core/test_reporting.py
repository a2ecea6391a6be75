"""What a report or an error message shows of a value stays bounded, whatever the value; an
output folder never touches what a command reads, and its subfolders are its own."""

import os
import time

import pytest

from omnisynth.core.reporting import (
    OutputFolderError,
    check_apart,
    own_subfolder,
    prepare_output_folder,
    shown,
)


def test_shown_cuts_long_text_and_huge_integers_without_building_them():
    assert shown(870.6) == "870.6" and shown("abc") == "'abc'"
    assert shown(1305031102242104001) == "1305031102242104001"  # a TUM stamp in ns, exact
    assert len(shown("x" * 10**6)) == 60 and shown("x" * 10**6).count("...") == 1
    assert shown(10**400) == "1.00e+400" and shown(-3 * 10**5000) == "-3.00e+5000"
    start = time.perf_counter()  # str() of it would refuse (4300 digits) or take seconds
    assert shown(7 * 10**(10**6)) == "7.00e+1000000"
    assert time.perf_counter() - start < 0.5  # generous: the bound is on work, ~1 ms here


def test_shown_of_an_aliased_structure_is_bounded_in_work():
    """A YAML alias bomb: ten references to one list, nested 40 deep (10**40 leaves)."""
    value: list = [1]
    for _ in range(40):
        value = [value] * 10
    start = time.perf_counter()
    text = shown(value)
    assert len(text) <= 60 and time.perf_counter() - start < 0.5


def test_shown_survives_a_repr_that_raises():
    class Hostile:
        def __repr__(self) -> str:
            raise RuntimeError("no")

    assert shown(Hostile()).startswith("<Hostile")


@pytest.fixture
def dataset(tmp_path):
    folder = tmp_path / "ds"
    (folder / "images").mkdir(parents=True)
    (folder / "dataset.json").write_text("{}")
    return folder


@pytest.mark.parametrize(("out", "said"), [
    ("ds", "is DATASET"),                 # the input itself
    ("ds/euroc", "inside DATASET"),       # out inside the input
    ("ds/images", "inside DATASET"),
    (".", "holds DATASET"),               # the input inside out
])
def test_an_output_that_is_inside_or_holds_an_input_is_refused(dataset, tmp_path, out, said):
    with pytest.raises(OutputFolderError, match=f"--out .*{said}"):
        check_apart(tmp_path / out, [("DATASET", dataset)])
    check_apart(tmp_path / "elsewhere", [("DATASET", dataset)])  # beside it: fine
    check_apart(tmp_path / "ds-report", [("DATASET", dataset)])  # a name prefix is no parent


def test_symbolic_links_are_followed_both_ways(dataset, tmp_path):
    """An output reached through a link to the dataset, and a dataset named through a link
    into the output folder, are both the same folders."""
    (tmp_path / "alias").symlink_to(dataset)
    with pytest.raises(OutputFolderError, match="inside DATASET"):
        check_apart(tmp_path / "alias" / "euroc", [("DATASET", dataset)])
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "link-into-out").symlink_to(out)
    with pytest.raises(OutputFolderError, match="holds --result"):
        check_apart(out, [("--result", tmp_path / "link-into-out" / "cal.json")])


def test_a_file_input_inside_the_output_is_refused_and_none_is_skipped(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "spec.toml").write_text("")
    with pytest.raises(OutputFolderError, match="holds SPEC"):
        check_apart(tmp_path / "out", [("SPEC", tmp_path / "out" / "spec.toml"),
                                       ("--report", None)])
    check_apart(tmp_path / "out", [("--report", None)])


def test_a_subfolder_that_is_a_link_is_refused_and_nothing_is_written_through_it(tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    (out / "images").symlink_to(other)
    with pytest.raises(OutputFolderError, match="images is a symbolic link"):
        prepare_output_folder(out, subfolders=("images",), lock=False)
    (out / "exr").write_text("a file")
    with pytest.raises(OutputFolderError, match="exr exists and is not a folder"):
        own_subfolder(out, "exr")
    assert own_subfolder(out, "frames").is_dir() and not (out / "frames").is_symlink()
    assert not own_subfolder(out, "memory", create=False).exists()
    assert list(other.iterdir()) == []


def test_a_probe_name_planted_as_a_link_is_not_written_through(tmp_path):
    target = tmp_path / "victim.txt"
    target.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    (out / f".write-test-{os.getpid()}").symlink_to(target)
    prepare_output_folder(out, lock=False)
    assert target.read_text() == "keep"
