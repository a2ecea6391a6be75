"""A session's board from Kalibr's target YAML or our [[targets]] TOML."""

import pytest

from omnisynth.render.targets import AprilGrid, Checkerboard
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.photos.target_file import read_target

CHECKER = ("target_type: 'checkerboard'\ntargetCols: 4\ntargetRows: 6\n"
           "rowSpacingMeters: 0.03\ncolSpacingMeters: 0.03\n")


def test_kalibr_checkerboard_and_aprilgrid(tmp_path):
    (tmp_path / "c.yaml").write_text(CHECKER)
    board = read_target(tmp_path / "c.yaml")
    assert isinstance(board, Checkerboard)
    assert board.inner_corners == (4, 6) and board.square_size == 0.03
    (tmp_path / "a.yaml").write_text("target_type: 'aprilgrid'\ntagCols: 6\ntagRows: 6\n"
                                     "tagSize: 0.088\ntagSpacing: 0.3\n")
    grid = read_target(tmp_path / "a.yaml")
    assert isinstance(grid, AprilGrid) and (grid.tag_cols, grid.tag_size) == (6, 0.088)


def test_toml_in_the_specs_form(tmp_path):
    (tmp_path / "t.toml").write_text("[[targets]]\nid = 'b'\ninner_corners = [8, 6]\n"
                                     "square_size = 0.05\nborder = 0.05\n")
    board = read_target(tmp_path / "t.toml")
    assert (board.id, board.inner_corners, board.border) == ("b", (8, 6), 0.05)
    (tmp_path / "u.toml").write_text("inner_corners = [8, 6]\nsquare_size = 0.05\n")
    assert read_target(tmp_path / "u.toml").border == 0.05  # one square by default


@pytest.mark.parametrize(("text", "expect"), [
    (CHECKER.replace("0.03\ncol", "0.04\ncol"), "must be equal"),
    (CHECKER.replace("targetRows: 6", "targetRows: 1"), "targetCols/targetRows"),
    (CHECKER + "extra: 1\n", "unknown field 'extra'"),
    ("- 1\n- 2\n", "not a Kalibr target"),
])
def test_bad_fields_are_named(tmp_path, text, expect):
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ValidationError, match=expect):
        read_target(tmp_path / "c.yaml")
