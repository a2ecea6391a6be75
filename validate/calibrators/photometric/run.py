"""``omnisynth-photometric`` on a dataset: the images and the camera response read from the
folder, the start taken from a corner-based calibrator's result, the fit of
:mod:`omnisynth.validate.calibrators.photometric.fit`, and the calibrator's entry for the
registry.

The start's free parameter groups are kept: started from ``omnisynth`` (distortion and skew
fixed at 0) the photometric fit keeps them fixed; from ``omnisynth-free`` every parameter is
free.

The lens: the vignetting coefficients (:data:`DEFAULT_VIGNETTING_TERMS` of the renderer's
polynomial, from 0) are fitted at every level, and the final level fits each view's image blur
sigma_v (from ``blur_px``) where the boards are checkerboards; the options
``photometric_fit_vignetting`` and ``photometric_fit_blur`` (False: fixed at 0 and at
``blur_px``) and ``photometric_vignetting_terms`` change that. The result's details give the
estimates beside the dataset's lens truth where dataset.json records one (:func:`lens_truth`:
read for the report only, never by the fit).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from PIL import Image

from omnisynth.render.lens import MAX_POLYNOMIAL_TERMS
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.calibrators.photometric.fit import (
    Observation,
    PhotometricSettings,
    linear_image,
    prepare_views,
    solve,
)
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.records import CalibrationResult, View
from omnisynth.validate.solver.calibration import PRESETS, project_params

NAME = "omnisynth-photometric"
STARTS = {"omnisynth": PRESETS["fixed-distortion"], "omnisynth-free": PRESETS["all-free"]}
"""Calibrators the photometric fit may start from, and the parameter groups it then fixes."""
DEFAULT_START = "omnisynth"


DEFAULT_BLUR_PX = 0.35
"""The final level's board blur: close to the observed edge's own width (the pixel's box
footprint has a standard deviation of 1/sqrt(12) = 0.29 px). Measured on the default
calibration dataset: 0.35 px recovered xi to 3.5e-4 and the projection to 0.017 px mean,
0.5 px to 1.6e-3 / 0.033 px, 1 px to 1.6e-3 / 0.065 px (docs/DESIGN.md)."""
COARSE_FACTOR = 4.0
"""The first level blurs COARSE_FACTOR times more (at least 1.5 px): a basin of a few pixels
for a start that is a pixel off, at the price of a biased edge model that the fine level
then removes."""
COARSE_ITERATIONS = 3
DEFAULT_VIGNETTING_TERMS = 2
"""a1 theta^2 + a2 theta^4: two terms give a fisheye's relative illumination over its field to
about 1 % (a lens design program's fit uses 3 to 5 over a rectilinear one's steeper fall-off);
each more is one more unknown the views' shading fields must be told apart from."""
PIXEL_BOX_VARIANCE = 1.0 / 12.0
"""The pixel's box footprint (Mitsuba's box filter): a variance of 1/12 px^2 per axis."""
DEFAULT_STEP = 2
"""Every second pixel in x and y: a quarter of the pixels and of the time an iteration (0.5 s
against 2-4 s on the default calibration dataset, docs/DESIGN.md has both results)."""


def blur_levels(final_px: float) -> tuple[float, ...]:
    """The blur schedule, coarse to fine, pixels."""
    coarse = max(COARSE_FACTOR * final_px, 1.5)
    return (coarse, final_px) if coarse > final_px else (final_px,)


def run_photometric(dataset: Dataset, start: CalibrationResult,
                    blur_px: float = DEFAULT_BLUR_PX, pixel_step: int = DEFAULT_STEP,
                    max_iterations: int = 20,
                    progress: Callable[[int, float, int, float], None] | None = None,
                    corners: list[View] | None = None, fit_vignetting: bool = True,
                    fit_blur: bool = True,
                    vignetting_terms: int = DEFAULT_VIGNETTING_TERMS) -> CalibrationResult:
    """The photometric refinement of ``start`` on ``dataset``'s images, coarse to fine over
    :func:`blur_levels` (the coarse level's blur fixed, the last one's fitted where
    ``fit_blur``; the vignetting fitted at every level where ``fit_vignetting``); failures are
    failed results (never exceptions), as for every calibrator. ``corners``: the observed
    corners, whose reprojection RMS under the refined calibration is reported as its
    ``rms_px`` (the photometric fit does not use them)."""
    t0 = time.perf_counter()
    problem = _option_problem(fit_vignetting, fit_blur, vignetting_terms)
    if problem:
        return CalibrationResult(name=NAME, status="failed", reason=problem)
    if start.status != "ok" or start.camera is None:
        return CalibrationResult(name=NAME, status="failed",
                                 reason=f"its start {start.name} failed: {start.reason}")
    if start.name not in STARTS:
        return CalibrationResult(name=NAME, status="failed",
                                 reason=f"cannot start from {start.name}; starts: "
                                        f"{', '.join(STARTS)}")
    response = dataset.raw.get("response", {})
    images: dict = {}
    targets = {}
    for tv in dataset.views:
        if tv.view_id not in start.poses or tv.target is None:
            continue
        if tv.image not in images:
            images[tv.image] = linear_image(np.asarray(Image.open(tv.image)), response)
        targets[tv.view_id] = tv
    camera, poses = start.camera, dict(start.poses)
    levels, fits, done = [], [], 0
    lens: tuple[float, ...] = ()
    try:
        schedule = blur_levels(blur_px)
        for level, blur in enumerate(schedule):
            last = level == len(schedule) - 1
            settings = PhotometricSettings(
                fixed_groups=STARTS[start.name], blur_sigma_px=blur, pixel_step=pixel_step,
                max_iterations=(max_iterations - done) if last else min(
                    COARSE_ITERATIONS, max_iterations),
                vignetting_terms=vignetting_terms, vignetting=lens,
                fit_vignetting=fit_vignetting, fit_blur=fit_blur and last)
            observations = [Observation(vid, tv.target_id, tv.target, *images[tv.image],
                                        poses[vid]) for vid, tv in targets.items()]
            views, sigma = prepare_views(observations, camera, settings)
            if len(views) < 2:
                raise ValueError(f"only {len(views)} view(s) with enough board pixels")

            def step(k: int, rms: float, n: int, s: float, offset: int = done) -> None:
                if progress:
                    progress(offset + k, rms, n, s)

            fit = solve(views, camera, [poses[v.id] for v in views], settings, step)
            camera, done = fit.camera, done + fit.iterations
            lens = tuple(fit.vignetting)
            poses.update(fit.poses)
            fits.append(fit)
            levels.append({"blur_sigma_px": blur, "blur_sigma_m": sigma,
                           "iterations": fit.iterations, "converged": fit.converged,
                           "rms_curve": fit.rms_curve, "pixels_curve": fit.pixels_curve,
                           "seconds_per_iteration": fit.seconds, "views": len(views)})
    except (ValueError, np.linalg.LinAlgError) as err:
        return CalibrationResult(name=NAME, status="failed", reason=f"{err}")
    seconds = [s for f in fits for s in f.seconds]
    per_iter = float(np.mean(seconds)) if seconds else 0.0
    result = CalibrationResult(name=NAME, status="ok", camera=camera,
                               poses={k: poses[k] for k in fits[-1].poses},
                               seconds=time.perf_counter() - t0,
                               rms_px=_corner_rms(camera, fits[-1].poses, corners or []),
                               std=fits[-1].std)
    final = fits[-1]
    result.notes.append(
        f"started from {start.name}; {done} iteration(s) of {per_iter:.1f} s on about "
        f"{final.pixels_curve[-1]} pixels of {len(final.poses)} views, board blur "
        + " then ".join(f"{lv['blur_sigma_px']:g} px" for lv in levels)
        + f"; residual RMS {fits[0].rms_curve[0]:.4f} -> {final.rms_curve[-1]:.4f} "
        "(linear radiance)" + ("" if final.converged else "; stopped at the iteration limit"))
    result.details["photometric"] = {
        "start": start.name, "iterations": done, "converged": final.converged,
        "pixel_step": pixel_step, "levels": levels,
        "photometric_terms": final.photometric,
        "lens": lens_entry(final, fit_vignetting, fit_blur and bool(final.blur_std_px),
                           lens_truth(dataset.raw, targets.keys()))}
    return result


def _option_problem(fit_vignetting: Any, fit_blur: Any, terms: Any) -> str | None:
    """One line naming the bad option and its range, None when all are good."""
    for name, value in (("photometric_fit_vignetting", fit_vignetting),
                        ("photometric_fit_blur", fit_blur)):
        if not isinstance(value, bool):
            return f"{name}: must be true or false, got {value!r}"
    if isinstance(terms, bool) or not isinstance(terms, int) or \
            not 0 <= terms <= MAX_POLYNOMIAL_TERMS:
        return (f"photometric_vignetting_terms: must be an integer 0 to "
                f"{MAX_POLYNOMIAL_TERMS}, got {terms!r}")
    return None


def expected_blur_px(blur: Mapping[str, Any]) -> float | None:
    """The image blur sigma (pixels) a frame record's ``blur`` entry predicts at its board:
    sqrt(1/12 + psf_sigma^2 + (coc_radius / 2)^2), the box footprint's, the PSF's and the
    defocus disc's variances added (a disc of radius c has the per-axis variance c^2 / 4)."""
    try:
        psf, coc = float(blur.get("psf_sigma_px", 0.0)), float(blur.get("coc_radius_px", 0.0))
    except (TypeError, ValueError, AttributeError):
        return None
    if not (math.isfinite(psf) and math.isfinite(coc)):
        return None
    return math.sqrt(PIXEL_BOX_VARIANCE + psf * psf + 0.25 * coc * coc)


def lens_truth(raw: Mapping[str, Any], view_ids: Any) -> dict[str, Any] | None:
    """The dataset's lens truth for the report: the camera record's ``lens`` (vignetting mode
    and coefficients) and, per view, the blur its frame record predicts
    (:func:`expected_blur_px`; the box footprint alone, 1/sqrt(12) px, for a lens without
    aperture or PSF); None where the dataset records no camera."""
    camera = raw.get("camera") if isinstance(raw, Mapping) else None
    if not isinstance(camera, Mapping):
        return None
    lens = camera.get("lens") if isinstance(camera.get("lens"), Mapping) else {}
    mode = lens.get("vignetting", "none")
    out: dict[str, Any] = {"vignetting": mode,
                           "vignetting_coefficients": list(lens.get(
                               "vignetting_coefficients", [])) if mode == "polynomial" else []}
    box = math.sqrt(PIXEL_BOX_VARIANCE)
    records = {}
    for frame in raw.get("frames", []) if isinstance(raw.get("frames"), list) else []:
        for target in frame.get("targets", []) if isinstance(frame, Mapping) else []:
            if isinstance(target, Mapping):
                records[f"{frame.get('id')}/{target.get('id')}"] = target.get("blur")
    wanted = list(view_ids)
    out["blur_px"] = {v: (expected_blur_px(records[v]) if isinstance(records.get(v), Mapping)
                          else box) for v in wanted}
    return out


def lens_entry(fit: Any, fit_vignetting: bool, fitted_blur: bool,
               truth: dict[str, Any] | None) -> dict[str, Any]:
    """The details' ``lens``: the vignetting coefficients and each view's blur sigma (pixels)
    with their standard deviations, whether each was fitted, and the truth (None without)."""
    return {"vignetting_coefficients": fit.vignetting,
            "vignetting_std": fit.vignetting_std, "vignetting_fitted": fit_vignetting,
            "blur_px": fit.blur_px, "blur_std_px": fit.blur_std_px,
            "blur_fitted": fitted_blur, "truth": truth}


def _corner_rms(camera: object, poses: dict[str, np.ndarray], corners: list[View]
                ) -> float | None:
    """RMS (pixels) of the observed corners' reprojection errors under camera and poses."""
    errors = [project_params(camera.params(), v.object_points @ poses[v.id][:3, :3].T
                             + poses[v.id][:3, 3]) - v.image_points
              for v in corners if v.id in poses]
    if not errors:
        return None
    return float(np.sqrt(np.mean(np.sum(np.concatenate(errors) ** 2, axis=1))))


def calibrate(given: CalibrationInput) -> CalibrationResult:
    """The calibrator's entry: :func:`run_photometric` from the start's result, with the
    settings ``photometric_blur_px``, ``photometric_step``, ``photometric_fit_vignetting``,
    ``photometric_fit_blur`` and ``photometric_vignetting_terms`` of ``given.options``."""
    start = given.starts[start_of(given.options)]
    options = given.options
    return run_photometric(given.dataset, start,
                           options.get("photometric_blur_px", DEFAULT_BLUR_PX),
                           options.get("photometric_step", DEFAULT_STEP),
                           progress=given.progress, corners=given.views,
                           fit_vignetting=options.get("photometric_fit_vignetting", True),
                           fit_blur=options.get("photometric_fit_blur", True),
                           vignetting_terms=options.get("photometric_vignetting_terms",
                                                        DEFAULT_VIGNETTING_TERMS))


def start_of(options: Mapping[str, Any]) -> str:
    """The calibrator the fit starts from: ``photometric_start``, by default
    :data:`DEFAULT_START`."""
    return options.get("photometric_start", DEFAULT_START)
