"""OpenCV's ``cv2.omnidir.calibrate`` as calibrator.

==========================  ===================================================================
``opencv-omnidir``          every parameter free
``opencv-omnidir-fixed``    CALIB_FIX_SKEW and CALIB_FIX_K1, K2, P1, P2 (distortion and skew
                            fixed at 0)
==========================  ===================================================================

It runs on one thread: its result depends on the thread count (docs/DESIGN.md).
"""

from __future__ import annotations

import cv2
import numpy as np

from omnisynth.core.geometry import pose_matrix
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.validate.calibrators.base import CalibrationInput, Calibrator, too_few_views
from omnisynth.validate.records import CalibrationResult, View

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


def opencv_all_free(given: CalibrationInput) -> CalibrationResult:
    """cv2.omnidir.calibrate, every parameter free."""
    return _opencv("opencv-omnidir", 0, given.views, given.width, given.height, given.loss)


def opencv_fixed(given: CalibrationInput) -> CalibrationResult:
    """cv2.omnidir.calibrate with distortion and skew fixed at 0."""
    return _opencv("opencv-omnidir-fixed", _FIXED_FLAGS, given.views, given.width,
                   given.height, given.loss)


CALIBRATORS = (
    Calibrator("opencv-omnidir", "cv2.omnidir.calibrate, every parameter free",
               opencv_all_free),
    Calibrator("opencv-omnidir-fixed", "cv2.omnidir.calibrate, distortion and skew fixed at 0",
               opencv_fixed),
)
