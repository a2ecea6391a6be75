"""Relative-pose errors of a rig's cameras (validate/metrics/rig.py)."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.core.geometry import rigid, rotation_about
from omnisynth.validate.metrics.rig import camera_pairs, pair_errors, truth_extrinsics


def test_pairs_are_each_against_the_reference_then_the_chain():
    assert camera_pairs(["a", "b", "c", "d"]) == [
        ("a", "b"), ("a", "c"), ("a", "d"), ("b", "c"), ("c", "d")]
    assert camera_pairs(["a"]) == []


def test_errors_do_not_depend_on_the_reference_frame():
    """The same rig stated in another reference (a body frame, as basalt's T_imu_cam) has
    zero error; a 1 degree turn and 3 mm shift of one camera is measured as such."""
    rig = {"a": np.eye(4), "b": rigid(rotation_about(np.array([0, 0, 1.0]), 0.1),
                                      np.array([0.1, 0.0, 0.0]))}
    truth = truth_extrinsics(rig)
    body = rigid(rotation_about(np.array([1.0, 1, 0]) / np.sqrt(2), 0.7), np.array([1, 2, 3.]))
    restated = {n: body @ p for n, p in rig.items()}
    (row,) = pair_errors(restated, truth, [("a", "b")])
    assert row["rotation_error_deg"] < 1e-6 and row["translation_error_mm"] < 1e-9
    moved = dict(rig)
    moved["b"] = rig["b"] @ rigid(rotation_about(np.array([0, 1.0, 0]), np.radians(1.0)),
                                  np.array([0.0, 0.003, 0.0]))
    (row,) = pair_errors(moved, truth, [("a", "b")])
    assert row["rotation_error_deg"] == pytest.approx(1.0, abs=1e-9)
    assert row["translation_error_mm"] == pytest.approx(3.0, abs=1e-9)
    assert row["true_baseline_mm"] == pytest.approx(100.0)
