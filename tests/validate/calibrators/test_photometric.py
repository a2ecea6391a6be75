"""omnisynth-photometric: its derivatives against central differences, its convergence on a
small synthetic case, and its effect on a rendered (Mitsuba) dataset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from omnisynth.core.geometry import rodrigues
from omnisynth.render.cameras import ORIFL190
from omnisynth.render.response import apply_response
from omnisynth.render.spec_types import Response
from omnisynth.render.targets import Checkerboard
from omnisynth.validate.calibrators.photometric.board_albedo import BlurredAlbedo
from omnisynth.validate.calibrators.photometric.fit import (
    Observation,
    PhotometricSettings,
    evaluate,
    linear_image,
    prepare_views,
    solve,
)
from omnisynth.validate.calibrators.photometric.plane_render import board_hits
from tests.synthetic import synthetic_views

DISTORTED = np.array([520.0, 518.0, 0.7, 402.5, 297.3, 1.7, -0.12, 0.03, 4e-4, -3e-4])
BOARD = Checkerboard(id="board", inner_corners=(8, 6), square_size=0.05, border=0.05)


def _central(fun, x: np.ndarray, k: int, h: float) -> np.ndarray:
    step = np.zeros_like(x)
    step[k] = h
    return (fun(x + step) - fun(x - step)) / (2 * h)


def test_hit_point_derivatives_match_central_differences():
    rotation = rodrigues(np.array([0.3, -0.2, 0.1]))
    translation = np.array([-0.1, 0.05, 0.6])
    pixels = np.random.default_rng(0).uniform([250, 150], [550, 450], (300, 2))
    hits = board_hits(DISTORTED, pixels, rotation, translation)
    assert hits.ok.all()
    for k in range(10):
        numeric = _central(lambda p: board_hits(p, pixels, rotation, translation, False).xy,
                           DISTORTED, k, 1e-6 * max(1.0, abs(DISTORTED[k])))
        # central differences of smooth closed forms: ~1e-9 relative (measured 1e-12-7e-9)
        assert np.max(np.abs(numeric - hits.d_params[:, :, k])) < 1e-6 * max(
            1.0, np.max(np.abs(numeric)))
    for k in range(6):
        def moved(delta: np.ndarray) -> np.ndarray:
            return board_hits(DISTORTED, pixels, rodrigues(delta[:3]) @ rotation,
                              translation + delta[3:], False).xy

        numeric = _central(moved, np.zeros(6), k, 1e-6)
        assert np.max(np.abs(numeric - hits.d_pose[:, :, k])) < 1e-6 * max(
            1.0, np.max(np.abs(numeric)))


def test_blurred_albedo_gradient_is_the_interpolants_derivative():
    albedo = BlurredAlbedo.of(BOARD, 0.004)
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-0.05, 0.4, 500), rng.uniform(-0.05, 0.3, 500)
    a, ax, ay = albedo.evaluate(x, y)
    h = 1e-7
    assert np.allclose(ax, (albedo.evaluate(x + h, y)[0] - albedo.evaluate(x - h, y)[0])
                       / (2 * h), rtol=1e-4, atol=1e-3)
    assert np.allclose(ay, (albedo.evaluate(x, y + h)[0] - albedo.evaluate(x, y - h)[0])
                       / (2 * h), rtol=1e-4, atol=1e-3)
    # far from every edge the blur leaves the printed albedo: the middle of a square
    sharp = BOARD.albedo_at(np.array([0.025, 0.075]), np.array([0.025, 0.025]))
    assert np.allclose(albedo.value(np.array([0.025, 0.075]), np.array([0.025, 0.025])),
                       sharp, atol=1e-6)


def test_response_inverse_round_trips_to_the_8_bit_step():
    linear = np.linspace(0.005, 0.99, 400).reshape(20, 20, 1).repeat(3, axis=2)
    png = apply_response(linear, Response(exposure=1.0, curve="srgb", gamma=2.2, noise=None),
                         np.random.default_rng(0))
    back, usable = linear_image(png, {"exposure": 1.0, "curve": "srgb"})
    # half an 8-bit step of sRGB, in linear units, is at most 0.5 / 255 * dL/dc <= 0.0047
    assert usable.all() and np.max(np.abs(back - linear[:, :, 0])) < 0.0047


def _synthetic_case(sigma_px: float, noise: float, seed: int = 0, lens: tuple = (),
                    blur: tuple | None = None, n_views: int = 3):
    """``n_views`` views of the checkerboard by the paper's camera scaled to 160x120, the
    observations rendered by the photometric model itself at the truth (shading 0.6 plus a
    gradient, offset 0.02; vignetting coefficients ``lens``; image blur ``blur[k]`` pixels in
    view k, else ``sigma_px``) plus Gaussian noise; the settings start the blur at
    ``sigma_px``."""
    camera = ORIFL190.scaled(160, 120)
    _, truth = synthetic_views(n_views=n_views)
    poses = [truth[k] for k in sorted(truth)]
    settings = PhotometricSettings(fixed_groups=("skew", "radial", "tangential"),
                                   blur_sigma_px=sigma_px, circle_erosion_px=4.0)
    grid = camera.pixel_grid(1)
    blank = np.zeros(grid.shape[:2])
    usable = np.ones_like(blank, dtype=bool)
    observations = [Observation(f"v{k}", "board", BOARD, blank, usable, pose)
                    for k, pose in enumerate(poses)]
    views, _ = prepare_views(observations, camera, settings)
    photo = np.array([0.6, 0.05, -0.03, 0.0, 0.0, 0.0, 0.02])
    rng = np.random.default_rng(seed)
    for k, (view, pose) in enumerate(zip(views, poses, strict=True)):
        if blur is not None:
            photo = np.append(photo[:7], np.log(blur[k]))
        # every candidate pixel observed where it hits the board (no margin), so that a pixel
        # the fit's margin lets in later has its true value, not the board centre's
        margin, view.margin_m = view.margin_m, 0.0
        r, mask, _, _ = evaluate(view, camera.params(), pose[:3, :3], pose[:3, 3], photo, False,
                                 lens)
        view.observed = r + view.observed + rng.normal(0, noise, len(r))  # r = I - 0
        view.margin_m = margin
    return camera, poses, views, settings


def test_residual_jacobian_matches_central_differences():
    camera, poses, views, _ = _synthetic_case(1.0, 0.0)
    view, pose = views[0], poses[0]
    photo = np.array([0.55, 0.02, 0.01, -0.01, 0.0, 0.02, 0.03])
    params = camera.params()
    r, mask, j_params, j_block = evaluate(view, params, pose[:3, :3], pose[:3, 3], photo)
    for k in (0, 3, 4, 5):  # fu, u0, v0, xi
        numeric = _central(lambda p: evaluate(view, p, pose[:3, :3], pose[:3, 3], photo,
                                              False)[0], params, k, 1e-6 * max(1, params[k]))
        scale = max(1e-3, np.max(np.abs(numeric[mask])))
        # relative 1e-4: Keys' interpolant is C1, so its second derivative jumps at grid
        # nodes and a central difference straddling one is O(h) off
        assert np.max(np.abs(numeric - j_params[:, k])[mask]) < 1e-4 * scale, k

    def block(delta: np.ndarray) -> np.ndarray:
        return evaluate(view, params, rodrigues(delta[:3]) @ pose[:3, :3],
                        pose[:3, 3] + delta[3:6], photo + delta[6:], False)[0]

    for k in range(13):
        numeric = _central(block, np.zeros(13), k, 1e-6)
        scale = max(1e-3, np.max(np.abs(numeric[mask])))
        assert np.max(np.abs(numeric - j_block[:, k])[mask]) < 1e-4 * scale, k


def test_recovers_a_perturbed_xi_on_a_small_synthetic_case():
    camera, poses, views, settings = _synthetic_case(1.0, 0.002)
    start = camera.with_params({"xi": camera.xi + 0.02, "u0": camera.u0 + 0.5})
    fit = solve(views, start, poses, settings)
    assert fit.converged and fit.iterations <= 10
    # the observations are the model plus independent Gaussian noise, exactly what the fit's
    # covariance assumes: its standard deviations are the true ones, and 4 of them is a miss
    # once in 16 000 (the start was 0.02 and 0.5 px off, 7 and 30 standard deviations)
    assert abs(fit.camera.xi - camera.xi) < 4 * fit.std["xi"]
    assert abs(fit.camera.u0 - camera.u0) < 4 * fit.std["u0"]
    # no vignetting and the start blur true: the lens estimates stay at them
    assert np.all(np.abs(fit.vignetting) < 4 * np.array(fit.vignetting_std))
    assert all(abs(fit.blur_px[k] - 1.0) < 4 * fit.blur_std_px[k] for k in fit.blur_px)


LENS = (-0.2, 0.02)  # the must-show dataset's vignetting: V = 0.6 at 95 degrees
BLURS = (0.6, 0.9, 1.3, 0.8)


def test_residual_jacobian_of_the_lens_terms_matches_central_differences():
    camera, poses, views, _ = _synthetic_case(0.8, 0.0, lens=LENS, blur=BLURS, n_views=4)
    view, pose = views[1], poses[1]
    photo = np.array([0.55, 0.02, 0.01, -0.01, 0.0, 0.02, 0.03, np.log(0.7)])
    unknowns = np.concatenate([camera.params(), LENS])

    def residual(u: np.ndarray, p: np.ndarray) -> np.ndarray:
        return evaluate(view, u[:10], pose[:3, :3], pose[:3, 3], p, False, u[10:])[0]

    r, mask, j_global, j_block = evaluate(view, unknowns[:10], pose[:3, :3], pose[:3, 3],
                                          photo, True, LENS)
    assert j_global.shape[1] == 12 and j_block.shape[1] == 14
    for k in (10, 11):  # a1, a2: linear in the residual, so central differences are exact
        numeric = _central(lambda u: residual(u, photo), unknowns, k, 1e-6)
        assert np.max(np.abs(numeric - j_global[:, k])[mask]) < 1e-6 * np.max(np.abs(numeric))
    for k in (6, 12, 13):  # the shading's constant, the offset, ln sigma
        numeric = _central(lambda p: residual(unknowns, p), photo, k - 6, 1e-6)
        scale = max(1e-3, np.max(np.abs(numeric[mask])))
        # the closed-form albedo is smooth in sigma: central differences to ~1e-9 relative
        assert np.max(np.abs(numeric - j_block[:, k])[mask]) < 1e-5 * scale, k


def _lens_fit(fit_vignetting: bool, seed: int = 0):
    camera, poses, views, settings = _synthetic_case(0.5, 0.002, seed=seed, lens=LENS,
                                                     blur=BLURS, n_views=4)
    settings = dataclasses.replace(settings, fit_vignetting=fit_vignetting)
    start = camera.with_params({"xi": camera.xi + 0.02, "u0": camera.u0 + 0.5})
    return camera, solve(views, start, poses, settings)


def test_recovers_vignetting_and_each_views_blur_on_a_small_synthetic_case():
    camera, fit = _lens_fit(True)
    assert fit.converged
    # as above: model plus independent noise, so 4 of the fit's own standard deviations
    for k, a in enumerate(LENS):
        assert abs(fit.vignetting[k] - a) < 4 * fit.vignetting_std[k], (k, fit.vignetting)
    for k, sigma in enumerate(BLURS):  # started at 0.5 px in every view
        assert abs(fit.blur_px[f"v{k}"] - sigma) < 4 * fit.blur_std_px[f"v{k}"], fit.blur_px
    assert abs(fit.camera.xi - camera.xi) < 4 * fit.std["xi"]


def test_ignoring_the_vignetting_leaves_a_residual_above_the_noise():
    """The same vignetted observations with the vignetting fixed at 0: the shading fields
    cannot take a radial fall-off over the image, so the residual stays above the noise (the
    fitted case reaches it) and the estimate is not the lens's."""
    _, fitted = _lens_fit(True)
    _, ignored = _lens_fit(False)
    assert ignored.vignetting == [0.0, 0.0]
    noise = 0.002
    # the RMS of n independent N(0, noise) values has the relative standard deviation
    # 1 / sqrt(2 n): within 4 of them the fit explains everything but the noise
    bound = noise * (1 + 4 / np.sqrt(2 * fitted.pixels_curve[-1]))
    assert fitted.rms_curve[-1] < bound
    assert ignored.rms_curve[-1] > bound  # measured 1.055 noise against a bound of 1.04


@pytest.mark.slow
def test_refines_a_rendered_dataset_beyond_its_corner_start(calib8_dataset):
    """8 views rendered by Mitsuba (8 spp, sharp board, sRGB with sensor noise): started from
    omnisynth's corner calibration, the photometric fit maps pixels to rays better (on the
    full dataset: 0.111 -> 0.026 px mean)."""
    from omnisynth.validate.calibrators import registry as backends
    from omnisynth.validate.calibrators.base import CalibrationInput
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.detection.observe import observe
    from omnisynth.validate.metrics.compare import projection_difference

    dataset = load_dataset(calib8_dataset)
    views, _ = observe(dataset, "classic")
    # through the registry, as validate, benchmark and motion run it: its start runs first
    results = backends.run_all(["omnisynth-photometric"], CalibrationInput(
        views, 640, 480, dataset=dataset, options={"photometric_step": 2}))
    assert list(results) == ["omnisynth", "omnisynth-photometric"]
    start, result = results["omnisynth"], results["omnisynth-photometric"]
    assert result.status == "ok", result.reason
    before = projection_difference(start.camera, dataset.camera)["mean"]
    after = projection_difference(result.camera, dataset.camera)["mean"]
    assert after < 0.5 * before, (before, after)
    assert result.details["photometric"]["iterations"] <= 20


@pytest.fixture(scope="module")
def vignetted_dataset(tmp_path_factory, calib_spec, mitsuba_llvm):
    """The calibration spec's first 8 views at 8 spp (as calib8_dataset), rendered through a
    lens with the vignetting LENS and a Gaussian PSF of 0.6 px, the board alone under the
    spec's sky and light: the photometric model knows no object in front of the board, and in
    the furnished room the easel's tray lies on the last row in some views (there the blur
    read 0.66-0.84 px against 0.666)."""
    import dataclasses as dc

    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.lens import Lens
    from tests.conftest import with_render

    spec = dc.replace(calib_spec, scene=dc.replace(calib_spec.scene, room=None),
                      camera_lens=Lens(vignetting="polynomial",
                                       vignetting_coefficients=LENS, psf_sigma=(0.6,)))
    spec = with_render(spec, spp=8)
    out = tmp_path_factory.mktemp("vignetted")
    write_dataset(spec, out, frame_limit=8)
    return out


@pytest.mark.slow
def test_recovers_a_rendered_lens_vignetting_and_blur(vignetted_dataset):
    """Mitsuba's render of a vignetted, blurred lens: the photometric fit's vignetting and
    blur against dataset.json's truth."""
    from omnisynth.validate.calibrators import registry as backends
    from omnisynth.validate.calibrators.base import CalibrationInput
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.detection.observe import observe

    dataset = load_dataset(vignetted_dataset)
    views, _ = observe(dataset, "classic")
    results = backends.run_all(["omnisynth-photometric"], CalibrationInput(
        views, 640, 480, dataset=dataset, options={"photometric_step": 2}))
    result = results["omnisynth-photometric"]
    assert result.status == "ok", result.reason
    lens = result.details["photometric"]["lens"]
    truth = lens["truth"]
    assert truth["vignetting_coefficients"] == list(LENS)
    a, std = np.array(lens["vignetting_coefficients"]), np.array(lens["vignetting_std"])
    # the covariance is a lower bound here (the model's own errors at edges are not
    # independent): 6 of its standard deviations, which on the 25-view 640x480 dataset held
    # the error to 0.1 (a1) and 2.3 (a2) of them
    assert np.all(np.abs(a - LENS) < 6 * std), (a, std)
    # the expected blur sqrt(1/12 + 0.6^2) = 0.666 px in every view; the Gaussian model of
    # the box footprint leaves 0.02 px (the 25-view dataset: 0.022 px RMS, the unblurred one
    # +0.02 px above 1/sqrt(12)), 0.06 px allows the PSF's field dependence that the
    # per-view sigma averages (none here) and 8 spp's noise
    blur = lens["blur_px"]
    expected = truth["blur_px"]
    assert all(abs(expected[k] - 0.666) < 1e-3 for k in blur)
    assert all(abs(blur[k] - expected[k]) < 0.06 for k in blur), blur


def test_report_puts_the_lens_estimates_beside_the_truth():
    from omnisynth.validate.calibrators.photometric.report import lens_summary

    lens = {"vignetting_coefficients": [-0.19, 0.03], "vignetting_std": [0.01, 0.002],
            "blur_px": {"a": 0.7, "b": 0.5}, "blur_fitted": True,
            "truth": {"vignetting_coefficients": [-0.2, 0.02],
                      "blur_px": {"a": 0.6, "b": 0.5}}}
    out = lens_summary(lens)
    assert out["vignetting_truth"] == [-0.2, 0.02] and out["vignetting"] == [-0.19, 0.03]
    assert out["blur_rms_difference_px"] == pytest.approx(np.sqrt(0.1**2 / 2))
    assert lens_summary(None) is None
