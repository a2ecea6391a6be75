"""mrcal's .cameramodel read by a bounded literal reader (validate/models/camera_files/mrcal.py:
parse_literal), never ast.literal_eval of the whole text: the same values, in the memory of
the values themselves; too many values, too deep, or anything but a literal refused in one
line."""

from __future__ import annotations

import ast

import pytest

from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import read_camera_file
from omnisynth.validate.models.camera_files.mrcal import (
    MAX_LITERAL_DEPTH,
    MAX_LITERAL_VALUES,
    LiteralError,
    parse_literal,
)
from tests.validate.models.camera_files.bounded import run_bounded

LITERALS = [
    "{'a': [1, -2.5, 0x10, 1e3, +4,], 'b': (1,), 'c': (3), 'd': b'xy' b'z', 'e': None}",
    "# a comment\n{\n    'lensmodel':  'LENSMODEL_OPENCV4',\n    # more\n    'x': [ 1, 2, ],\n}\n",
    "{'s': 'it\\'s' \"q\" '''tri\nple''', 'r': rb'\\x', 1: True, 2.5: False, (1, 2): ()}",
    "[1_000, 0o17, 0b101, .5, 5., 1.5e-3, 1E+2, [], {}, [[]]]",
]


@pytest.mark.parametrize("text", LITERALS)
def test_literals_read_as_python_reads_them(text):
    assert parse_literal(text) == ast.literal_eval(text)


@pytest.mark.parametrize("text, reason", [
    ("{'a': 1", "ends inside the value"),
    ("[1 2]", "expected ',' or ']'"),
    ("{'a': f'x{1}'}", "unexpected 'f'"),
    ("1" * 5000, "not a number"),  # Python's 4300-digit limit, not a hang
    ("[1j]", "complex"),
    ("[-x]", "sign '-' before no number"),
    ("{1: 2}\n3", "more after the value"),
    ("['abc", "unexpected"),
    ("__import__('os')", "unexpected"),
    ("{[1]: 2}", "a dict key that is a list"),
    ("'\\N{no such name}'", "not a plain string"),
    ("[" * (MAX_LITERAL_DEPTH + 1) + "]" * (MAX_LITERAL_DEPTH + 1), "nested more than"),
])
def test_what_is_not_a_literal_is_one_line(text, reason):
    with pytest.raises(LiteralError, match=None) as err:
        parse_literal(text)
    assert reason in str(err.value) and "\n" not in str(err.value)


def test_the_value_count_is_bounded():
    with pytest.raises(LiteralError, match="more than 10 values"):
        parse_literal("[" + "0," * 10 + "]", max_values=10)
    assert parse_literal("[" + "0," * 9 + "]", max_values=10) == [0] * 9


def test_a_4_mib_list_is_refused_in_bounded_memory(tmp_path):
    """ast.literal_eval of this file peaked at 2.1 GB (measured); the reader stops at
    MAX_LITERAL_VALUES values with a one-line error."""
    path = tmp_path / "big.cameramodel"
    n = (4 << 20) // 2
    path.write_text("{'lensmodel': 'LENSMODEL_PINHOLE', 'intrinsics': [" + "0," * n +
                    "], 'extrinsics': [0, 0, 0, 0, 0, 0], 'imagersize': [64, 48]}\n")
    out = run_bounded(f"""
try:
    read_camera_file({str(path)!r})
except ValidationError as err:
    result = str(err)
""", timeout=120)
    assert out["result"] is not None
    assert f"more than {MAX_LITERAL_VALUES} values" in out["result"]
    assert out["peak_rss_mb"] < 1000


def test_a_cameramodel_with_optimization_inputs_reads(tmp_path):
    """mrcal writes its whole solve as one bytes literal (base85): one value, read."""
    path = tmp_path / "cam.cameramodel"
    path.write_text("{\n    'lensmodel':  'LENSMODEL_OPENCV4',\n"
                    "    'intrinsics': [ 300, 301, 32, 24, 0.1, -0.01, 0.001, 0.002,],\n"
                    "    'extrinsics': [ 0, 0, 0, 0, 0, 0,],\n    'imagersize': [ 64, 48,],\n"
                    "    'icam_intrinsics': 0,\n"
                    f"    'optimization_inputs': b'{'x' * 200_000}',\n}}\n")
    camera = read_camera_file(path).camera().camera
    assert (camera.fu, camera.fv, camera.k1, camera.p2) == (300.0, 301.0, 0.1, 0.002)


def test_a_python_expression_is_not_evaluated(tmp_path):
    path = tmp_path / "evil.cameramodel"
    marker = tmp_path / "ran"
    path.write_text(f"{{'lensmodel': __import__('pathlib').Path({str(marker)!r}).touch()}}\n")
    with pytest.raises(ValidationError, match="not a mrcal .cameramodel"):
        read_camera_file(path)
    assert not marker.exists()
