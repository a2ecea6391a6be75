"""A file a user names is read bounded: regular files only, at most the cap."""

import os

import pytest

from omnisynth.core.files import (
    UnreadableFileError,
    load_json_capped,
    parse_json_bounded,
    read_capped,
    read_text_capped,
)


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


def test_the_kind_is_checked_on_the_descriptor_read_so_a_fifo_never_blocks(tmp_path):
    """A FIFO with no writer: a blocking open would hang; the non-blocking one returns and
    fstat refuses it."""
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(UnreadableFileError, match="not a regular file"):
        read_text_capped(tmp_path / "fifo", 10)
    with pytest.raises(UnreadableFileError, match="not a regular file"):
        read_capped("/dev/zero", 10)


def test_text_refuses_nul_bytes_and_bytes_that_are_not_utf8(tmp_path):
    (tmp_path / "nul").write_bytes(b"ab\x00c")
    with pytest.raises(UnreadableFileError, match="NUL byte .at byte 2"):
        read_text_capped(tmp_path / "nul", 100)
    (tmp_path / "latin").write_bytes(b"caf\xe9")
    with pytest.raises(UnreadableFileError, match="not UTF-8"):
        read_text_capped(tmp_path / "latin", 100)
    with pytest.raises(UnreadableFileError, match="name holds a NUL"):
        read_capped(str(tmp_path / "a\x00b"), 100)


def test_json_nesting_is_refused_before_the_parser_recurses(tmp_path):
    """100000 nested lists: json.loads alone raises RecursionError (a traceback)."""
    (tmp_path / "deep.json").write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(UnreadableFileError, match="nested more than 64 deep"):
        load_json_capped(tmp_path / "deep.json", 1 << 20)
    assert parse_json_bounded('{"a": "[[[[", "b": [[1]]}', max_depth=3) == {"a": "[[[[",
                                                                             "b": [[1]]}
    with pytest.raises(UnreadableFileError, match="nested more than 2 deep"):
        parse_json_bounded('{"b": [[1]]}', max_depth=2)
    with pytest.raises(UnreadableFileError, match=r"not JSON \(line 1, column 7"):
        parse_json_bounded('{"a": }')


def test_a_file_is_hashed_streamed_within_its_cap_and_a_fifo_is_refused(tmp_path):
    import hashlib

    from omnisynth.core.files import sha256_capped

    data = os.urandom(3 << 20)  # three blocks of the stream
    (tmp_path / "mesh").write_bytes(data)
    assert sha256_capped(tmp_path / "mesh", len(data)) == (hashlib.sha256(data).hexdigest(),
                                                           len(data))
    with pytest.raises(UnreadableFileError, match="more than"):
        sha256_capped(tmp_path / "mesh", len(data) - 1)
    os.mkfifo(tmp_path / "fifo")
    for path, why in ((tmp_path / "fifo", "not a regular file"),
                      ("/dev/zero", "not a regular file"), (tmp_path / "none", "cannot be read"),
                      (f"{tmp_path}/a\x00b", "NUL")):
        with pytest.raises(UnreadableFileError, match=why):
            sha256_capped(path, 1 << 20)
