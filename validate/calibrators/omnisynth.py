"""omnisynth's own calibrators, on our solver (:mod:`omnisynth.validate.solver.calibration`).

==================  ===========================================================================
``omnisynth``       skew and distortion fixed at 0; the standard deviation of xi comes from
                    the Jacobian
``omnisynth-free``  every parameter free; starts from the global minimum of the xi profile
                    (reprojection RMS against xi, the rest re-fitted; xi 0.5 to 5 by 0.25,
                    bisected near its minimum and where it crosses the 95 % bound), computed
                    for both parameter sets and reported
==================  ===========================================================================

Both report the projection uncertainty of the solution
(:func:`omnisynth.validate.solver.uncertainty.solver_uncertainty`).
"""

from __future__ import annotations

import numpy as np

from omnisynth.validate.calibrators.base import CalibrationInput, Calibrator, too_few_views
from omnisynth.validate.records import CalibrationResult
from omnisynth.validate.solver.calibration import (
    PRESETS,
    Profile,
    Solution,
    admit_views,
    calibrate,
    refine,
    refine_profile,
    xi_profile,
)
from omnisynth.validate.solver.uncertainty import solver_uncertainty

PROFILE_XIS = np.round(np.arange(0.5, 5.0001, 0.25), 4)
FLAT_PROFILE_WIDTH = 0.2
"""A 95 % profile interval of xi wider than this (or touching the profile's ends) is too flat
to trust xi; the calibration is then judged by its projection difference."""


def _from_solution(name: str, sol: Solution) -> CalibrationResult:
    notes = []
    if sol.reinitialised:
        notes.append(f"view(s) {', '.join(sol.reinitialised)} converged to a wrong pose and "
                     "were re-initialised from the plane-to-ray homography")
    if sol.rejected:
        notes.append(f"view(s) {', '.join(sol.rejected)} stayed inconsistent and were rejected")
    return CalibrationResult(name=name, status="ok", camera=sol.camera, poses=sol.poses,
                             rms_px=sol.rms_px, std=sol.std, dropped_views=list(sol.rejected),
                             reinitialised_views=list(sol.reinitialised), notes=notes,
                             uncertainty=solver_uncertainty(sol))


def _profile_interval(result: CalibrationResult, profile: Profile, n_residuals: int) -> None:
    """The 95 % xi interval of the profile with the final solution added as its minimum."""
    profile = profile.with_point(result.camera.xi, result.rms_px, None)
    lo, hi = profile.interval(n_residuals)
    result.xi_interval = (lo, hi)
    at_end = lo <= profile.xi[0] or hi >= profile.xi[-1]
    result.xi_trusted = bool(hi - lo <= FLAT_PROFILE_WIDTH and not at_end)
    if not result.xi_trusted:
        result.notes.append(
            f"the xi profile is too flat to trust xi: every xi in [{lo:.2f}, {hi:.2f}] fits "
            "within the 95 % likelihood bound; judge this calibration by its projection "
            "difference over the image, not by xi")


def omnisynth_fixed(given: CalibrationInput) -> CalibrationResult:
    """Our solver with skew and distortion fixed at 0."""
    views = given.views
    if (failed := too_few_views("omnisynth", views)) is not None:
        return failed
    sol = calibrate(views, given.width, given.height, PRESETS["fixed-distortion"], given.loss,
                    given.loss_scale)
    return _from_solution("omnisynth", sol)


def omnisynth_free(given: CalibrationInput) -> CalibrationResult:
    """All parameters free, started from the global minimum of the xi profile."""
    views, loss, f_scale = given.views, given.loss, given.loss_scale
    if (failed := too_few_views("omnisynth-free", views)) is not None:
        return failed
    fixed = calibrate(views, given.width, given.height, PRESETS["fixed-distortion"])
    used = [v for v in views if v.id in fixed.poses]
    n_residuals = 2 * sum(len(v.object_points) for v in used)
    free_profile = refine_profile(used, xi_profile(used, fixed, PROFILE_XIS, PRESETS["all-free"]),
                                  PRESETS["all-free"], n_residuals)
    fixed_profile = xi_profile(used, fixed, PROFILE_XIS, PRESETS["fixed-distortion"])
    best = free_profile.solutions[free_profile.best()]
    if best is None:
        return CalibrationResult(name="omnisynth-free", status="failed",
                                 reason="the xi profile could not be computed")
    sol = admit_views(views, refine(used, best.camera, best.poses, PRESETS["all-free"], loss,
                                    f_scale), PRESETS["all-free"], loss, f_scale)
    result = _from_solution("omnisynth-free", sol)
    result.dropped_views = list(sol.rejected)
    result.profiles = {"all-free": free_profile, "fixed-distortion": fixed_profile}
    result.notes.append(f"started from the profile's global minimum at xi = "
                        f"{free_profile.xi[free_profile.best()]:.2f}")
    _profile_interval(result, free_profile, n_residuals)
    return result


CALIBRATORS = (
    Calibrator("omnisynth", "our solver, skew and distortion fixed at 0", omnisynth_fixed),
    Calibrator("omnisynth-free", "our solver, every parameter free, started from the global "
               "minimum of the xi profile", omnisynth_free),
)
