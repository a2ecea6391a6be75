"""The projection-uncertainty map of our solver: its algebra, and its honesty over seeded
noise trials on exact synthetic projections (issue 12)."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.render.cameras import ORIFL190
from omnisynth.validate.metrics.uncertainty import (
    GAUSSIAN_WITHIN_1_SIGMA,
    GAUSSIAN_WITHIN_2_SIGMA,
    board_aligned_errors,
    honesty,
    mahalanobis_squared,
    seen_mask,
)
from omnisynth.validate.records import UncertaintyMap
from omnisynth.validate.solver.calibration import PRESETS, calibrate, refine
from omnisynth.validate.solver.uncertainty import solver_uncertainty
from tests.synthetic import synthetic_views


def test_worst_direction_sigma_is_the_largest_eigenvalue():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 2, 2))
    cov = a @ a.transpose(0, 2, 1)
    um = UncertaintyMap(pixels=rng.uniform(0, 100, (50, 2)), covariance=cov, method="test",
                        grid_step_px=1)
    assert np.allclose(um.sigma_px(), np.sqrt(np.linalg.eigvalsh(cov)[:, -1]))


def test_gaussian_draws_give_the_chi_square_rates():
    """Draws from the predicted covariance itself are within 1 / 2 sigma at the chi-square
    rates; 200,000 draws: the binomial standard error is about 0.0011."""
    rng = np.random.default_rng(1)
    n = 200_000
    a = rng.normal(size=(n, 2, 2))
    cov = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(2)
    draws = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), rng.normal(size=(n, 2)))
    h = honesty(cov, draws)
    assert abs(h["within_1_sigma"] - GAUSSIAN_WITHIN_1_SIGMA) < 5 * 0.0011
    assert abs(h["within_2_sigma"] - GAUSSIAN_WITHIN_2_SIGMA) < 5 * 0.0011
    assert np.allclose(mahalanobis_squared(cov, draws),
                       np.einsum("ni,nij,nj->n", draws, np.linalg.inv(cov), draws))


def test_seen_mask_is_the_union_of_the_views_hulls():
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10], [5, 5]], dtype=float)
    other = square + 20
    pixels = np.array([[5, 5], [15, 15], [25, 25], [-1, 5]], dtype=float)
    assert seen_mask(pixels, [square, other]).tolist() == [True, False, True, False]


def _trial_m2(seed: int, preset: str, inflate: float = 1.0) -> np.ndarray:
    views, truth = synthetic_views(sigma=0.3, seed=500 + seed)
    sol = calibrate(views, 640, 480, PRESETS["fixed-distortion"])
    if preset == "all-free":
        sol = refine(views, sol.camera, sol.poses, PRESETS["all-free"])
    um = solver_uncertainty(sol)
    errors, ok = board_aligned_errors(sol.camera, sol.poses, ORIFL190, truth, um.pixels)
    seen = seen_mask(um.pixels, [v.image_points for v in views])
    keep = ok & seen
    return mahalanobis_squared(inflate**2 * um.covariance[keep], errors[keep])


@pytest.mark.slow
@pytest.mark.parametrize("preset", ["fixed-distortion", "all-free"])
def test_true_error_falls_within_predicted_sigmas_at_gaussian_rates(preset):
    """30 seeded trials (0.3 px noise on exact projections of the paper's camera, 20 views),
    pixels inside the corners' hulls. One calibration's error field is a single draw (every
    pixel moves together), so the test statistic is the mean over trials of each trial's
    fraction, with its standard error from the spread over trials: the Gaussian rate must
    lie within 3 standard errors. The same test on sigmas inflated 2x must fail it (the test
    can tell a wrong prediction; measured with 100 trials: 0.379 / 0.841 for the fixed
    preset against 0.393 / 0.865)."""
    trials = [_trial_m2(seed, preset) for seed in range(30)]

    def rates(m2s: list[np.ndarray], bound: float) -> tuple[float, float]:
        f = np.array([np.mean(m2 <= bound) for m2 in m2s])
        return float(f.mean()), float(f.std(ddof=1) / np.sqrt(len(f)))

    for bound, gaussian in ((1.0, GAUSSIAN_WITHIN_1_SIGMA), (4.0, GAUSSIAN_WITHIN_2_SIGMA)):
        mean, se = rates(trials, bound)
        assert abs(mean - gaussian) <= 3 * se, (bound, mean, se)
    inflated = [m2 / 4.0 for m2 in trials]  # sigma x 2: Mahalanobis^2 / 4
    mean, se = rates(inflated, 1.0)
    assert abs(mean - GAUSSIAN_WITHIN_1_SIGMA) > 3 * se, (mean, se)
