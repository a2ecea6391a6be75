"""Random views of a target (render/poses.py): bounded and reporting progress (issue 26: a
``views.max_attempts`` of 1e12 with views that never fit spun for ever, ``views.count =
100000`` took a 171 s dry run without a word)."""

from __future__ import annotations

import copy
import tomllib

import numpy as np
import pytest

from omnisynth.render import spec_fields
from omnisynth.render.scene import frame_poses
from omnisynth.render.spec import MAX_ATTEMPTS, MAX_RANDOM_VIEWS, parse_spec
from omnisynth.render.spec_fields import SpecError
from tests.conftest import SCENES

CALIB = tomllib.loads((SCENES / "orifl190_calib.toml").read_text())


def _views(**changes) -> dict:
    spec = copy.deepcopy(CALIB)
    spec["views"].update(changes)
    return spec


@pytest.mark.parametrize("key, value, bound", [
    ("max_attempts", 10**12, MAX_ATTEMPTS), ("max_attempts", 1e12, MAX_ATTEMPTS),
    ("count", 100_000, MAX_RANDOM_VIEWS)])
def test_the_loops_a_spec_sets_have_an_upper_bound(key, value, bound):
    with pytest.raises(SpecError) as err:
        parse_spec(_views(**{key: value}))
    assert str(err.value).startswith(f"views.{key}: must be an integer in [1, {bound}], got ")


def test_views_that_never_fit_give_up_after_max_attempts_with_progress(monkeypatch, capsys):
    """Poses 1-2 mm from the board never see all of it: the sampler stops at max_attempts
    with the ranges to relax, and (past PROGRESS_AFTER, here 0 steps) says how far it got."""
    for loop in spec_fields.PROGRESS_AFTER:
        monkeypatch.setitem(spec_fields.PROGRESS_AFTER, loop, 0)
    spec = parse_spec(_views(count=2, distance=[0.001, 0.002], max_attempts=300))
    with pytest.raises(SpecError, match=r"^views: only 0 of 2 poses see the whole board "
                                        r"'board' after 300 attempts"):
        frame_poses(spec)
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(line.startswith("placing views: 0/2 view") for line in lines), lines
    assert lines[-1].endswith("300 attempts")


def test_progress_does_not_change_the_views(monkeypatch, capsys):
    """The same seeded poses with progress shown and without."""
    spec = parse_spec(_views(count=5))
    quiet = frame_poses(spec)
    assert capsys.readouterr().err == ""  # a few milliseconds: no progress
    for loop in spec_fields.PROGRESS_AFTER:
        monkeypatch.setitem(spec_fields.PROGRESS_AFTER, loop, 0)
    shown = frame_poses(spec)
    assert capsys.readouterr().err.splitlines()[-1].startswith("placing views: 5/5 view")
    np.testing.assert_array_equal(np.array(quiet), np.array(shown))
