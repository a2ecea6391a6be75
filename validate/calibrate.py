"""Calibration back ends behind one interface, kept in a registry by name.

==========================  =================================================================
name                        what it runs
==========================  =================================================================
``omnisynth``               our solver (validate.solver), skew and distortion fixed at 0;
                            the standard deviation of xi comes from the Jacobian
``omnisynth-free``          our solver, every parameter free; starts from the global minimum
                            of the xi profile (reprojection RMS against xi, the rest re-fitted;
                            xi 0.5 to 5 by 0.25, bisected near its minimum and where it crosses
                            the 95 % bound), computed for both parameter sets and reported
``opencv-omnidir``          ``cv2.omnidir.calibrate``, every parameter free
``opencv-omnidir-fixed``    ``cv2.omnidir.calibrate`` with CALIB_FIX_SKEW and CALIB_FIX_K1, K2,
                            P1, P2 (distortion and skew fixed at 0)
==========================  =================================================================

A back end takes the observed views and the image size and returns a
:class:`CalibrationResult`; a failure is a result with ``status = "failed"`` and the reason,
never an exception.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from omnisynth.geometry import pose_matrix
from omnisynth.render.cameras import CameraModelBase, UnifiedCamera
from omnisynth.validate.projection_uncertainty import solver_uncertainty
from omnisynth.validate.solver import (
    PRESETS,
    Profile,
    Solution,
    View,
    admit_views,
    calibrate,
    refine,
    refine_profile,
    xi_profile,
)
from omnisynth.validate.uncertainty import UncertaintyMap

PROFILE_XIS = np.round(np.arange(0.5, 5.0001, 0.25), 4)
FLAT_PROFILE_WIDTH = 0.2
"""A 95 % profile interval of xi wider than this (or touching the profile's ends) is too flat
to trust xi; the calibration is then judged by its projection difference."""


@dataclass
class CalibrationResult:
    name: str
    status: str  # "ok" or "failed"
    reason: str | None = None
    camera: CameraModelBase | None = None  # UnifiedCamera for ours and OpenCV's omnidir
    poses: dict[str, np.ndarray] = field(default_factory=dict)  # view id -> T_cam_target
    rms_px: float | None = None
    std: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    dropped_views: list[str] = field(default_factory=list)
    reinitialised_views: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    profiles: dict[str, Profile] = field(default_factory=dict)
    xi_interval: tuple[float, float] | None = None
    xi_trusted: bool | None = None
    uncertainty: UncertaintyMap | None = None  # predicted projection covariance over the image
    details: dict[str, Any] = field(default_factory=dict)  # extra report.json fields, by key


Backend = Callable[..., CalibrationResult]
"""backend(views, width, height, loss=..., f_scale=...) -> CalibrationResult."""
LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")
_REGISTRY: dict[str, Backend] = {}


def register(name: str) -> Callable[[Backend], Backend]:
    def wrap(fn: Backend) -> Backend:
        _REGISTRY[name] = fn
        return fn

    return wrap


def names() -> list[str]:
    return list(_REGISTRY)


def run(name: str, views: list[View], width: int, height: int, loss: str = "linear",
        f_scale: float = 1.0) -> CalibrationResult:
    """Run a registered back end, timing it and turning any exception into a failure.

    ``loss`` / ``f_scale`` (pixels): the robust loss of our solver (scipy's names); OpenCV's
    back ends have none and say so in their notes when another loss is asked for.
    """
    if name not in _REGISTRY:
        raise KeyError(f"--calibrator: unknown {name!r}; known: {', '.join(_REGISTRY)}")
    if loss not in LOSSES:
        raise ValueError(f"--loss: must be one of {', '.join(LOSSES)}, got {loss!r}")
    start = time.perf_counter()
    try:
        result = _REGISTRY[name](views, width, height, loss=loss, f_scale=f_scale)
    except (RuntimeError, ValueError, np.linalg.LinAlgError, cv2.error) as err:
        result = CalibrationResult(name=name, status="failed", reason=f"{type(err).__name__}: "
                                   f"{str(err).strip().splitlines()[-1]}")
    result.seconds = time.perf_counter() - start
    return result


def too_few_views(name: str, views: list[View]) -> CalibrationResult | None:
    """The failed result of a calibrator given fewer than 3 views, else None."""
    if len(views) < 3:
        return CalibrationResult(name=name, status="failed",
                                 reason=f"only {len(views)} usable view(s); at least 3 needed")
    return None


# ---------------------------------------------------------------------------------------------
# omnisynth
# ---------------------------------------------------------------------------------------------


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


@register("omnisynth")
def omnisynth_fixed(views: list[View], width: int, height: int, loss: str = "linear",
                    f_scale: float = 1.0) -> CalibrationResult:
    if (failed := too_few_views("omnisynth", views)) is not None:
        return failed
    sol = calibrate(views, width, height, PRESETS["fixed-distortion"], loss, f_scale)
    return _from_solution("omnisynth", sol)


@register("omnisynth-free")
def omnisynth_free(views: list[View], width: int, height: int, loss: str = "linear",
                   f_scale: float = 1.0) -> CalibrationResult:
    """All parameters free, started from the global minimum of the xi profile."""
    if (failed := too_few_views("omnisynth-free", views)) is not None:
        return failed
    fixed = calibrate(views, width, height, PRESETS["fixed-distortion"])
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


# ---------------------------------------------------------------------------------------------
# OpenCV
# ---------------------------------------------------------------------------------------------

_FIXED_FLAGS = (cv2.omnidir.CALIB_FIX_SKEW | cv2.omnidir.CALIB_FIX_K1 | cv2.omnidir.CALIB_FIX_K2
                | cv2.omnidir.CALIB_FIX_P1 | cv2.omnidir.CALIB_FIX_P2)


def _opencv(name: str, flags: int, views: list[View], width: int, height: int,
            loss: str = "linear") -> CalibrationResult:
    if (failed := too_few_views(name, views)) is not None:
        return failed
    obj = [v.object_points.reshape(-1, 1, 3).astype(np.float64) for v in views]
    img = [v.image_points.reshape(-1, 1, 2).astype(np.float64) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-12)
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # its result depends on the thread count (DESIGN.md §3)
    try:
        rms, k, xi, d, rvecs, tvecs, idx = cv2.omnidir.calibrate(
            obj, img, (width, height), np.eye(3), np.array([[1.0]]), np.zeros((1, 4)), flags,
            criteria)
    except cv2.error as err:
        return CalibrationResult(
            name=name, status="failed",
            reason="cv2.omnidir.calibrate failed; it reports a failed initialisation (every "
                   "view's initial error above its hard-coded limit, or too few views left) "
                   f"as an assertion: {str(err).strip().splitlines()[-1]}")
    finally:
        cv2.setNumThreads(threads)
    used = [int(i) for i in np.ravel(idx)] if idx is not None else list(range(len(views)))
    camera = UnifiedCamera.from_opencv(k, d, float(np.ravel(xi)[0]), width, height)
    poses = {views[i].id: pose_matrix(np.ravel(rvecs[n]), np.ravel(tvecs[n]))
             for n, i in enumerate(used)}
    dropped = [v.id for k_, v in enumerate(views) if k_ not in used]
    notes = [f"OpenCV dropped view(s) {', '.join(dropped)} at initialisation"] if dropped else []
    if loss != "linear":
        notes.append(f"cv2.omnidir.calibrate has no robust loss; --loss {loss} was not applied")
    return CalibrationResult(name=name, status="ok", camera=camera, poses=poses,
                             rms_px=float(rms), dropped_views=dropped, notes=notes)


@register("opencv-omnidir")
def opencv_all_free(views: list[View], width: int, height: int, loss: str = "linear",
                    f_scale: float = 1.0) -> CalibrationResult:
    return _opencv("opencv-omnidir", 0, views, width, height, loss)


@register("opencv-omnidir-fixed")
def opencv_fixed(views: list[View], width: int, height: int, loss: str = "linear",
                 f_scale: float = 1.0) -> CalibrationResult:
    return _opencv("opencv-omnidir-fixed", _FIXED_FLAGS, views, width, height, loss)


# Back ends in modules of their own register themselves on import (kept last: they import
# this module's register and CalibrationResult).
from omnisynth.validate import (  # noqa: E402
    calibrators_mrcal,  # noqa: F401
    calibrators_opencv_fisheye,  # noqa: F401
)
