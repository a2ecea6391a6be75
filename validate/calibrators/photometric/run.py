"""``omnisynth-photometric`` on a dataset: the images and the camera response read from the
folder, the start taken from a corner-based calibrator's result, the fit of
:mod:`omnisynth.validate.calibrators.photometric.fit`, and the calibrator's entry for the
registry.

The start's free parameter groups are kept: started from ``omnisynth`` (distortion and skew
fixed at 0) the photometric fit keeps them fixed; from ``omnisynth-free`` every parameter is
free.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from PIL import Image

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
                    corners: list[View] | None = None) -> CalibrationResult:
    """The photometric refinement of ``start`` on ``dataset``'s images, coarse to fine over
    :func:`blur_levels`; failures are failed results (never exceptions), as for every
    calibrator. ``corners``: the observed corners, whose reprojection RMS under the refined
    calibration is reported as its ``rms_px`` (the photometric fit does not use them)."""
    t0 = time.perf_counter()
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
    try:
        schedule = blur_levels(blur_px)
        for level, blur in enumerate(schedule):
            last = level == len(schedule) - 1
            settings = PhotometricSettings(
                fixed_groups=STARTS[start.name], blur_sigma_px=blur, pixel_step=pixel_step,
                max_iterations=(max_iterations - done) if last else min(
                    COARSE_ITERATIONS, max_iterations))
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
        "photometric_terms": final.photometric}
    return result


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
    settings ``photometric_blur_px`` and ``photometric_step`` of ``given.options``."""
    start = given.starts[start_of(given.options)]
    return run_photometric(given.dataset, start,
                           given.options.get("photometric_blur_px", DEFAULT_BLUR_PX),
                           given.options.get("photometric_step", DEFAULT_STEP),
                           progress=given.progress, corners=given.views)


def start_of(options: Mapping[str, Any]) -> str:
    """The calibrator the fit starts from: ``photometric_start``, by default
    :data:`DEFAULT_START`."""
    return options.get("photometric_start", DEFAULT_START)
