"""Our calibration solver on exact synthetic projections of the paper's camera."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.render.cameras import ORIFL190
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.metrics.compare import pose_errors
from omnisynth.validate.solver.calibration import PRESETS, initial_guess, refine, xi_profile
from tests.synthetic import synthetic_views


def test_exact_data_recovers_every_parameter():
    views, truth = synthetic_views()
    result = backends.run("omnisynth", CalibrationInput(views, 640, 480))
    assert result.status == "ok"
    est, true = result.camera.params(), ORIFL190.params()
    scale = np.maximum(np.abs(true), 1.0)  # relative, and absolute for the zero terms
    assert np.max(np.abs(est - true) / scale) < 1e-6
    assert result.rms_px < 1e-6
    errors = pose_errors(result.poses, truth)
    assert max(e["rotation_deg"] for e in errors.values()) < 1e-6
    assert max(e["translation_m"] for e in errors.values()) < 1e-8


def test_initialisation_does_not_need_xi_near_one():
    views, _ = synthetic_views()
    camera, _ = initial_guess(views, 640, 480)
    assert abs(camera.xi - ORIFL190.xi) < 0.6  # the grid lands near 2.9, not near 1


@pytest.mark.slow
def test_noisy_views_recover_xi_in_95_percent_of_trials():
    hits = 0
    trials = 20
    for seed in range(trials):
        views, _ = synthetic_views(sigma=0.3, seed=100 + seed)
        camera, poses = initial_guess(views, 640, 480)
        sol = refine(views, camera, poses, PRESETS["fixed-distortion"])
        hits += abs(sol.camera.xi - ORIFL190.xi) < 0.1
    assert hits >= 0.95 * trials


def test_a_view_whose_pose_flipped_is_reinitialised():
    views, truth = synthetic_views(sigma=0.1, seed=3)
    camera, poses = initial_guess(views, 640, 480)
    bad = "v05"
    flipped = poses[bad].copy()
    # the planar ambiguity: the same board mirrored through the camera's view direction
    flipped[:3, :3] = flipped[:3, :3] @ np.diag([-1.0, 1.0, -1.0])
    flipped[:3, 3] = -flipped[:3, 3]
    poses[bad] = flipped
    sol = refine(views, camera, poses, PRESETS["fixed-distortion"])
    # the plane-to-ray homography recovers the true pose: the view is re-initialised and kept
    assert sol.reinitialised == [bad] and sol.rejected == []
    assert abs(sol.camera.xi - ORIFL190.xi) < 0.05
    assert pose_errors({bad: sol.poses[bad]}, truth)[bad]["rotation_deg"] < 0.5


@pytest.mark.slow
def test_distortion_free_profile_has_the_false_minimum_and_we_avoid_it():
    views, _ = synthetic_views()
    # OpenCV, all free, falls into the false minimum (DESIGN.md §3: near xi = 1.3-1.4)
    opencv = backends.run("opencv-omnidir", CalibrationInput(views, 640, 480))
    assert opencv.status == "ok" and opencv.camera.xi < 2.0
    ours = backends.run("omnisynth-free", CalibrationInput(views, 640, 480))
    assert ours.status == "ok" and abs(ours.camera.xi - ORIFL190.xi) < 1e-3
    profile = ours.profiles["all-free"]
    assert abs(profile.xi[profile.best()] - ORIFL190.xi) <= 0.125  # grid step 0.25
    # away from the truth, every xi from 1.25 to 4 still fits within 0.25 px with k1, k2 free
    mid = (profile.xi >= 1.25) & (profile.xi <= 4.0)
    assert np.nanmax(profile.rms_px[mid]) < 0.25


@pytest.mark.slow
def test_flat_profile_is_reported_as_untrustworthy():
    views, _ = synthetic_views(sigma=0.5, seed=7, n_views=8)
    result = backends.run("omnisynth-free", CalibrationInput(views, 640, 480))
    assert result.status == "ok"
    assert result.xi_trusted is False
    assert any("too flat to trust xi" in note for note in result.notes)


def test_opencv_failure_is_a_failed_result_not_a_crash():
    views, _ = synthetic_views(n_views=4)
    rng = np.random.default_rng(0)
    for view in views:  # corners scrambled: no camera explains them
        view.image_points = rng.uniform(0, 480, view.image_points.shape)
    result = backends.run("opencv-omnidir", CalibrationInput(views, 640, 480))
    assert result.status == "failed" and result.reason


def test_too_few_views():
    views, _ = synthetic_views(n_views=2)
    result = backends.run("omnisynth", CalibrationInput(views, 640, 480))
    assert result.status == "failed" and "at least 3" in result.reason


@pytest.mark.parametrize("preset", ["fixed-distortion", "all-free"])
def test_profile_returns_the_truth_as_its_minimum_on_exact_data(preset):
    views, _ = synthetic_views(n_views=10)
    camera, poses = initial_guess(views, 640, 480)
    start = refine(views, camera, poses, PRESETS["fixed-distortion"])
    profile = xi_profile(views, start, np.array([2.5, 2.916, 3.3]), PRESETS[preset])
    assert profile.best() == 1 and profile.rms_px[1] < 1e-6


def test_robust_loss_resists_an_outlier_corner():
    views, _ = synthetic_views(sigma=0.1, seed=9)
    for k in range(0, 20, 2):  # a wrong corner in every other view, 4 px off: too small for
        views[k].image_points[7] += np.array([4.0, -3.0])  # the bad-view rejection (1 px RMS)
    plain = backends.run("omnisynth", CalibrationInput(views, 640, 480))
    robust = backends.run("omnisynth", CalibrationInput(views, 640, 480, loss="huber",
                                                        loss_scale=0.3))
    assert not plain.dropped_views and not robust.dropped_views
    plain_err = np.abs(plain.camera.params() - ORIFL190.params())[:6]
    robust_err = np.abs(robust.camera.params() - ORIFL190.params())[:6]
    assert robust_err[5] < plain_err[5] and robust_err.sum() < plain_err.sum()
