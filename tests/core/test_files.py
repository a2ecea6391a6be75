"""A file a user names is read bounded: regular files only, at most the cap."""

import os

import pytest

from omnisynth.core.files import UnreadableFileError, read_capped


def test_a_regular_file_within_the_cap_is_read(tmp_path):
    (tmp_path / "a").write_bytes(b"x" * 10)
    assert read_capped(tmp_path / "a", 10) == b"x" * 10
    with pytest.raises(UnreadableFileError, match="more than"):
        read_capped(tmp_path / "a", 9)


def test_a_fifo_a_folder_and_a_missing_file_are_refused_without_reading(tmp_path):
    os.mkfifo(tmp_path / "fifo")  # opening it would block: the kind is checked first
    for path, why in ((tmp_path / "fifo", "not a regular file"), (tmp_path, "not a regular"),
                      (tmp_path / "none", "cannot be read")):
        with pytest.raises(UnreadableFileError, match=why):
            read_capped(path, 1 << 20)
