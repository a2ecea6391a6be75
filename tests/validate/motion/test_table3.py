"""Motion from two views (the paper's Table III): exact data, pure rotation, rendered views."""

from __future__ import annotations

import json

import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.core.geometry import transform_points
from omnisynth.render.scene import build_frames, motion_transform
from omnisynth.render.spec import load_spec
from omnisynth.validate.motion.homography import estimate_motion, motion_errors
from tests.conftest import SCENES

TABLE3 = load_spec(SCENES / "table3.toml")


def _rays(points):
    return points / np.linalg.norm(points, axis=1, keepdims=True)


def _exact_rays(k):
    frames = build_frames(TABLE3)
    obj = TABLE3.targets[0].board.object_points()
    x1 = _rays(transform_points(frames[0].targets[0].T_cam_target, obj))
    x2 = _rays(transform_points(frames[k].targets[0].T_cam_target, obj))
    return x1, x2, motion_transform(TABLE3.views.motions[k - 1])


@pytest.mark.parametrize("k", [1, 2, 3], ids=["a", "b", "c"])
def test_exact_correspondences_give_exact_motion(k):
    x1, x2, truth = _exact_rays(k)
    est = estimate_motion(x1, x2)
    errors = motion_errors(est, truth)
    assert errors["rotation_error_deg"] < 1e-6
    if k == 2:
        assert est.pure_rotation and errors["translation_error_deg"] is None
    else:
        assert not est.pure_rotation and errors["translation_error_deg"] < 1e-6


def test_decomposition_with_rays_beyond_90_degrees():
    """A plane seen at up to ~100 degrees off-axis, motion with all three rotation axes."""
    rng = np.random.default_rng(4)
    n1 = np.array([1.0, 0.0, 0.15])
    n1 /= np.linalg.norm(n1)
    pts = rng.uniform(-1, 1, (60, 3))
    pts = pts - np.outer(pts @ n1 - 0.5, n1)  # on the plane n1 . X = 0.5, to the side
    x1 = _rays(pts)
    assert (x1[:, 2] < 0).any()  # some rays point behind the image plane
    truth = np.eye(4)
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    truth[:3, :3] = np.eye(3) + np.sin(0.4) * k + (1 - np.cos(0.4)) * (k @ k)
    truth[:3, 3] = [-0.1, 0.05, 0.12]
    x2 = _rays((pts - truth[:3, 3]) @ truth[:3, :3])  # X2 = R^T (X1 - t)
    est = estimate_motion(x1, x2)
    errors = motion_errors(est, truth)
    assert errors["rotation_error_deg"] < 1e-6 and errors["translation_error_deg"] < 1e-6
    assert np.allclose(est.normal, n1, atol=1e-8)


def test_small_translation_is_not_mistaken_for_rotation_with_noise_free_rays():
    x1, x2, truth = _exact_rays(1)
    est = estimate_motion(x1, x2)
    assert est.gric["homography"] < est.gric["rotation"]


def _motion_report(folder):
    return json.loads((folder / "motion.json").read_text())["cases"]


@pytest.mark.slow
def test_rendered_views_with_the_true_calibration(table3_dataset, tmp_path):
    assert main(["motion", str(table3_dataset), "--out", str(tmp_path)]) == 0
    cases = _motion_report(tmp_path)
    assert cases["b"]["pure_rotation"] is True
    for name, case in cases.items():
        assert case["status"] == "ok", name
        assert case["rotation_error_deg"] < 0.5, name
        if name != "b":
            assert case["translation_error_deg"] < 0.5, name
    assert "| a |" in (tmp_path / "motion.md").read_text()


@pytest.mark.slow
def test_rendered_views_with_a_recovered_calibration(table3_dataset, calib8_dataset, tmp_path):
    report = tmp_path / "calib"
    assert main(["validate", str(calib8_dataset), "--calibrator", "omnisynth", "--out",
                 str(report)]) == 0
    out = tmp_path / "motion"
    assert main(["motion", str(table3_dataset), "--calibration",
                 str(report / "calibration_omnisynth.json"), "--out", str(out)]) == 0
    cases = _motion_report(out)
    assert set(cases) == {"a", "b", "c"}
    for name, case in cases.items():
        assert case["status"] == "ok", name
        assert case["rotation_error_deg"] < 1.0, name
        # the pure rotation (b) is recognised as one, the others keep their translation
        assert case["pure_rotation"] is (name == "b"), name
        if name != "b":
            assert case["translation_error_deg"] < 1.0, name


def test_dataset_without_motions(calib8_dataset, capsys):
    assert main(["motion", str(calib8_dataset)]) == 2
    assert "no 'motions'" in capsys.readouterr().err
