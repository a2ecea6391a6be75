"""OpenCV's fisheye model as calibrator: ``opencv-fisheye`` (``cv2.fisheye.calibrate``).

cv2.fisheye is the Kannala-Brandt equidistant polynomial (our ``kb4``,
:class:`~omnisynth.render.cameras.KannalaBrandtCamera`)::

    theta = atan(r / z)   (OpenCV: of x / z, y / z, so a point behind the camera, z < 0, is
                           mirrored through the centre: the model ends at 90 degrees)
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)
    u = fx theta_d x / r + cx,   v = fy theta_d y / r + cy

so corners beyond 90 degrees off-axis cannot be fitted. Flags: CALIB_RECOMPUTE_EXTRINSIC,
CALIB_FIX_SKEW (OpenCV 5.1 ``modules/calib/src/fisheye.cpp``, ``cv::fisheye::calibrate``;
since OpenCV 5.0 the fisheye flags are the unified cv::CALIB_* values and CALIB_FIX_INTRINSIC
is refused).

Every solve starts from the documented start, and from OpenCV's own where that one gives no
accepted solve (:func:`_calibrate`):

* the documented start (:func:`documented_start`): CALIB_USE_INTRINSIC_GUESS with
  fx = fy = max(W, H) / pi, (cx, cy) = (W / 2 - 0.5, H / 2 - 0.5), D = 0: the start that
  ``cv::fisheye::calibrate`` itself sets without a guess in OpenCV's source
  (opencv/opencv ``modules/calib/src/fisheye.cpp``, read at commits 0fbd58be and fb0f5a5c:
  ``finalParam.Init(Vec2d(max(image_size.width, image_size.height) / CV_PI, ...),
  Vec2d(image_size.width / 2.0 - 0.5, image_size.height / 2.0 - 0.5))``). An equidistant lens
  of that focal length maps 90 degrees to max(W, H) / 2 pixels: a fisheye's image circle;
* OpenCV 5.1's own start (no guess), which its docstring gives as fx = fy = max(W, H) / 2
  (measured: a guess of max(W, H) / 2 and the centre above reproduces its solves bit for bit):
  the focal length of a 90-degree lens, twice too long for a 180-200 degree one. On BoofCV's
  200-degree chessboard photographs (640 x 720, 25 boards found by sb) it fails on 24 views
  by themselves (OpenCV raises "Too few image points can be undistorted", or the solve ends
  with f < 0 or an RMS of 6-305 px), and the view search below accepted 3 of the 25 from it;
  from the documented start it accepts the 23 whose corners stay below 90 degrees. It is
  kept as the fallback: on that set and on the rendered paper's lens it never gave an
  accepted solve of lower RMS than the documented start (0 of 83 solves), so running it
  always would double the time for nothing.

OpenCV 5.1 gives no view index when a view breaks its initialisation or its solve (an
assertion: "validImagePoints.rows ... minimumHomographyPoints", or a failed rowRange), so the
views it accepts are found by trying them one at a time, nearest the image centre first (the
largest distance of a view's corners from ((W - 1) / 2, (H - 1) / 2), which needs no
calibration): a view is kept when the calibration of the kept views with it succeeds (from
either start) with finite parameters, positive focal lengths and an RMS of at most 1 px, and
lifts no corner of those views to 90 degrees or beyond (which cv2.fisheye would mirror: a solve
that accepts one has folded the lens to fit it). A rejected view is reported as *rejected at
initialisation* where it also fails by itself from both starts (OpenCV raises), else as
*rejected in the solve*. A view is not rejected for failing alone: one view does not
determine the intrinsics, and on BoofCV's set a view that fails alone calibrates with the
others.

The result lists every rejected view (on the paper's lens, those whose corners pass 90
degrees). The recovered camera is a ``kb4`` model whose projection difference is judged like
every other calibrator's; beyond 90 degrees, where cv2.fisheye itself would mirror a point,
our ``kb4`` evaluates the same polynomial with atan2 (as basalt's kb4 does), so the
difference there measures how well the polynomial fitted below 90 degrees extrapolates.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from omnisynth.core.geometry import pose_matrix
from omnisynth.render.cameras import KannalaBrandtCamera
from omnisynth.validate.calibrators.base import CalibrationInput, Calibrator
from omnisynth.validate.records import CalibrationResult, View

FLAGS = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)
MAX_RMS_PX = 1.0
"""Largest reprojection RMS of an accepted solve (pixels): the corner detectors here err by
0.1-0.5 px (DESIGN.md, "Targets"), so a solve above 1 px did not fit its views (measured: the
views OpenCV accepts on a 220-degree lens fold it to 5 px, k1 = 4124)."""


def documented_start(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(K, D) of the start ``cv::fisheye::calibrate`` sets in OpenCV's source (module
    docstring): fx = fy = max(W, H) / pi, (cx, cy) = (W / 2 - 0.5, H / 2 - 0.5), no skew,
    D = 0."""
    f = max(width, height) / np.pi
    k = np.array([[f, 0.0, width / 2.0 - 0.5], [0.0, f, height / 2.0 - 0.5], [0.0, 0.0, 1.0]])
    return k, np.zeros((4, 1))


def _solve(obj: list[np.ndarray], img: list[np.ndarray], width: int, height: int,
           start: tuple[np.ndarray, np.ndarray] | None) -> tuple | None:
    """One cv2.fisheye.calibrate from ``start`` (K, D; None: OpenCV's own), or None where
    OpenCV raises."""
    flags, k, d = FLAGS, None, None
    if start is not None:
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
        k, d = start[0].copy(), start[1].copy()
    try:
        return cv2.fisheye.calibrate(obj, img, (width, height), k, d, flags=flags,
                                     criteria=CRITERIA)
    except cv2.error:
        return None


def _calibrate(views: list[View], width: int, height: int,
               accept: Callable[[tuple], bool] | None = None) -> tuple | None:
    """(rms, K, D, rvecs, tvecs) of cv2.fisheye.calibrate on ``views`` from the documented
    start, else from OpenCV's own (module docstring): the first that succeeds and passes
    ``accept``; None where neither does."""
    obj = [v.object_points.reshape(-1, 1, 3).astype(np.float64) for v in views]
    img = [v.image_points.reshape(-1, 1, 2).astype(np.float64) for v in views]
    for start in (documented_start(width, height), None):
        solve = _solve(obj, img, width, height, start)
        if solve is not None and (accept is None or accept(solve)):
            return solve
    return None


def _camera(solve: tuple, width: int, height: int) -> KannalaBrandtCamera:
    """The ``kb4`` camera of a solve's K and D."""
    _, k, d, _, _ = solve
    return KannalaBrandtCamera(width, height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]),
                               float(k[1, 2]), *np.ravel(d).tolist())


def _usable(solve: tuple) -> bool:
    """A usable camera (finite, focal lengths > 0: a point beyond 90 degrees can drive fy
    negative without an error) that fits its views (RMS at most :data:`MAX_RMS_PX`)."""
    rms, k, d, _, _ = solve
    values = np.concatenate([np.ravel(k), np.ravel(d), [rms]])
    return bool(np.all(np.isfinite(values)) and k[0, 0] > 0 and k[1, 1] > 0
                and rms <= MAX_RMS_PX)


def _past_90_degrees(camera: KannalaBrandtCamera, view: View) -> bool:
    """True where ``camera`` lifts a corner of ``view`` to 90 degrees off-axis or beyond
    (z <= 0, or not liftable): cv2.fisheye cannot model such a corner (it mirrors it), so a
    solve that accepts it has folded the lens to fit."""
    rays, valid = camera.unproject(view.image_points)
    return bool(not valid.all() or np.any(rays[:, 2] <= 0.0))


def _extent(view: View, width: int, height: int) -> float:
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    return float(np.max(np.linalg.norm(view.image_points - centre, axis=1)))


def opencv_fisheye(given: CalibrationInput) -> CalibrationResult:
    """cv2.fisheye.calibrate on the views it accepts (see the module docstring)."""
    views, width, height, loss = given.views, given.width, given.height, given.loss
    name = "opencv-fisheye"
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)  # a result independent of the machine, as for cv2.omnidir
    try:
        kept: list[View] = []
        final = None  # the solve of the views kept so far
        rejected: list[View] = []
        for view in sorted(views, key=lambda v: _extent(v, width, height)):
            trial = [*kept, view]
            solve = _calibrate(trial, width, height, accept=lambda s, trial=trial: (
                _usable(s) and not any(_past_90_degrees(_camera(s, width, height), v)
                                       for v in trial)))
            if solve is not None:
                kept.append(view)
                final = solve
            else:
                rejected.append(view)
        # one view alone is only asked to succeed: its intrinsics are not determined
        failing_alone = {v.id for v in rejected if _calibrate([v], width, height) is None}
        at_init = [v.id for v in rejected if v.id in failing_alone]
        in_solve = [v.id for v in rejected if v.id not in failing_alone]
        if len(kept) < 3:
            return CalibrationResult(
                name=name, status="failed", dropped_views=at_init + in_solve,
                reason=f"cv2.fisheye.calibrate accepted {len(kept)} of {len(views)} views "
                       f"({len(at_init)} rejected at initialisation, {len(in_solve)} in the "
                       "solve); at least 3 needed")
    finally:
        cv2.setNumThreads(threads)
    rms, _, _, rvecs, tvecs = final
    camera = _camera(final, width, height)
    poses = {v.id: pose_matrix(np.ravel(r), np.ravel(t))
             for v, r, t in zip(kept, rvecs, tvecs, strict=True)}
    notes = []
    if at_init:
        notes.append(f"cv2.fisheye.calibrate rejected view(s) {', '.join(at_init)} at "
                     "initialisation (each fails on its own and with the accepted views)")
    if in_solve:
        notes.append(f"cv2.fisheye.calibrate rejected view(s) {', '.join(in_solve)} in the "
                     "solve (adding each to the accepted views breaks it)")
    if loss != "linear":
        notes.append(f"cv2.fisheye.calibrate has no robust loss; --loss {loss} was not applied")
    return CalibrationResult(name=name, status="ok", camera=camera, poses=poses,
                             rms_px=float(rms), dropped_views=at_init + in_solve, notes=notes)


CALIBRATORS = (
    Calibrator("opencv-fisheye", "cv2.fisheye.calibrate (Kannala-Brandt) on the views it "
               "accepts", opencv_fisheye),
)
