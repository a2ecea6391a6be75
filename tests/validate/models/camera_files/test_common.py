"""The YAML every camera-file format reads (validate/models/camera_files/common.py), bounded:
aliases expanded past MAX_YAML_NODES, recursive aliases and deep nesting refused while
composing; none at all in OpenCV's FileStorage dialect; parser messages cut, never the file's
lines."""

from __future__ import annotations

import pytest

from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import read_camera_file
from omnisynth.validate.models.camera_files.common import (
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    FileStorageYamlLoader,
    brief,
    load_yaml,
)
from tests.validate.models.camera_files.bounded import run_bounded


def alias_bomb(levels: int = 8, width: int = 9) -> str:
    """Nested anchors: level k is a list of ``width`` aliases of level k - 1 (``width ** levels``
    leaves in about 70 bytes a level)."""
    lines = ["a0: &a0 [" + ", ".join(["x"] * width) + "]"]
    for k in range(1, levels + 1):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


KALIBR_BOMB = alias_bomb() + ("cam0: {camera_model: omni, intrinsics: *a8, distortion_model: "
                              "radtan, distortion_coeffs: [0, 0, 0, 0], resolution: [64, 48]}\n")
CAMODOCAL_BOMB = ("%YAML:1.0\nmodel_type: MEI\n" + alias_bomb() +
                  "image_width: 64\nimage_height: 48\nmirror_parameters: {xi: *a8}\n"
                  "distortion_parameters: {k1: 0, k2: 0, p1: 0, p2: 0}\n"
                  "projection_parameters: {gamma1: 1, gamma2: 1, u0: 1, v0: 1}\n")


def test_an_alias_bomb_is_refused_while_it_is_composed():
    assert len(KALIBR_BOMB) < 700  # 9**8 = 43 million leaves once expanded
    with pytest.raises(ValidationError, match=f"more than {MAX_YAML_NODES} values once its "
                                              "aliases are expanded"):
        load_yaml(KALIBR_BOMB)


def test_aliases_within_the_bound_still_read():
    """A hand-written camchain may share a list by an anchor: read as PyYAML reads it."""
    data = load_yaml("base: &r [64, 48]\ncam0: {resolution: *r}\ncam1: {resolution: *r}\n")
    assert data["cam0"]["resolution"] == data["cam1"]["resolution"] == [64, 48]
    # the bound counts expanded values: 3 levels of 10 aliases of 10 are 1111 nodes, read
    assert isinstance(load_yaml(alias_bomb(levels=3, width=10)), dict)


def test_a_recursive_alias_and_deep_nesting_are_refused():
    with pytest.raises(ValidationError, match="recursive value"):
        load_yaml("a: &a [1, *a]\n")
    with pytest.raises(ValidationError, match=f"nested more than {MAX_YAML_DEPTH} deep"):
        load_yaml("a: " + "[" * (MAX_YAML_DEPTH + 1) + "]" * (MAX_YAML_DEPTH + 1) + "\n")
    with pytest.raises(ValidationError, match="nested more than"):  # not a RecursionError
        load_yaml("[" * 5000 + "]" * 5000)


def test_opencv_filestorage_dialect_has_no_aliases():
    """OpenCV's reader (and so camodocal, VINS) reads ``*a`` as a string: refused, so no file
    means one thing here and another to its tool."""
    with pytest.raises(ValidationError, match=r"an alias \(\*NAME\)"):
        load_yaml("a: &x 3\nb: *x\n", FileStorageYamlLoader)
    assert load_yaml("a: 3\nb: [1, 2]\n", FileStorageYamlLoader) == {"a": 3, "b": [1, 2]}


@pytest.mark.parametrize("name, text, expected", [
    ("kalibr.yaml", KALIBR_BOMB, "aliases are expanded"),
    ("camodocal.yaml", CAMODOCAL_BOMB, "OpenCV's FileStorage does not read"),
])
def test_camera_show_convert_and_result_of_an_alias_bomb_are_one_line_and_bounded(
        tmp_path, name, text, expected):
    """camera show / convert read through read_camera_file, validate --result through
    read_result: each a one-line error naming the file, in bounded memory and time."""
    path = tmp_path / name
    path.write_text(text)
    out = run_bounded(f"""
said = []
for read in (lambda: read_camera_file({str(path)!r}),
             lambda: read_result({str(path)!r}, 64, 48)):
    try:
        read()
    except ValidationError as err:
        said.append(str(err))
result = said
""", timeout=60)
    assert len(out["result"]) == 2
    for message in out["result"]:
        assert "\n" not in message and str(path) in message and expected in message
        assert len(message) < 300
    assert out["peak_rss_mb"] < 1000


def test_parser_messages_do_not_echo_the_file(tmp_path):
    """PyYAML quotes the alias or tag it could not use: cut to a few words."""
    for text in ("cam0: *" + "S" * 3000 + "\n", "cam0: !" + "T" * 3000 + " 1\n"):
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        with pytest.raises(ValidationError) as err:
            read_camera_file(path)
        assert len(str(err.value)) < 200 + len(str(path)) and "S" * 100 not in str(err.value)
        assert "T" * 100 not in str(err.value)


def test_yaml_line_numbers_count_the_directive():
    with pytest.raises(ValidationError, match="line 2"):
        load_yaml("%YAML:1.0\nK: a: [\n", FileStorageYamlLoader)


def test_brief_is_one_bounded_line():
    assert brief("a\n  b") == "a b"
    assert len(brief("x" * 10**6)) == 80 and brief("x" * 10**6).endswith("...")
