"""What a recovered camera of any model reports: its parameters and its errors against the
truth (of any model: the unified one for most datasets, a rig's cameras any).

A calibrator's camera is a :class:`~omnisynth.render.cameras.UnifiedCamera` (ours,
cv2.omnidir), another registry model (``kb4`` from cv2.fisheye, ``pinhole_radtan8`` from
mrcal's OPENCV8) or a :class:`~omnisynth.validate.models.mrcal_bridge.MrcalCamera` (mrcal's splined
model); all have ``project`` and ``unproject``. Parameters mean different things in different
models, so only these are compared across models:

* the image of the optical axis, c = project((0, 0, 1)) against the truth's (u0, v0) (errors
  ``u0``, ``v0`` in pixels; for a unified camera c = (u0, v0) exactly);
* the slope at the centre, f_c = (u(delta) - u(0)) / delta along +x and likewise along +y
  for a ray delta = :data:`SLOPE_STEP_RAD` off the axis, in pixels per radian (the truth's is
  fu / (1 + xi)); ``centre_slope_relative`` = (f_c - f_c,true) / f_c,true, mean of x and y;
* xi, fu, fv, s and D only between unified cameras (:func:`omnisynth.validate.metrics.compare.
  parameter_errors`), since only the unified model has xi.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from omnisynth.render.cameras import CameraModelBase, UnifiedCamera
from omnisynth.validate.metrics.compare import parameter_errors as unified_errors
from omnisynth.validate.models.mrcal_bridge import MrcalCamera

SLOPE_STEP_RAD = 1e-3
"""Off-axis angle of the rays that measure the slope at the centre (a central difference
would need the ray on the other side; the one-sided error is O(delta^2 r''') < 1e-4 px/rad
for the lenses here)."""


def has_xi(camera: object) -> bool:
    """True for the unified (Mei) model, the only one whose xi compares with the truth's."""
    return isinstance(camera, UnifiedCamera)


def camera_fields(camera: object) -> dict[str, Any]:
    """The parameters report.json lists: a unified camera's xi, fu, fv, u0, v0, s and D
    (as before), another registry model's parameters by name, an mrcal model's lens model
    name, its core fx, fy, cx, cy and the number of intrinsics; each with ``model``."""
    if isinstance(camera, UnifiedCamera):
        return {"model": camera.MODEL, "xi": camera.xi, "fu": camera.fu, "fv": camera.fv,
                "u0": camera.u0, "v0": camera.v0, "s": camera.s, "D": camera.D.tolist()}
    if isinstance(camera, MrcalCamera):
        return {"model": camera.MODEL, "lensmodel": camera.lensmodel, **camera.core,
                "intrinsics_count": len(camera.intrinsics)}
    if isinstance(camera, CameraModelBase):
        return {"model": camera.MODEL,
                **{name: float(getattr(camera, name)) for name in camera.PARAMETER_NAMES}}
    raise TypeError(f"not a camera model: {type(camera).__name__}")


def centre_and_slope(camera: object) -> tuple[np.ndarray, np.ndarray]:
    """(image of the optical axis (2,), slope at the centre along x and y (2,) px/rad)."""
    d = SLOPE_STEP_RAD
    rays = np.array([[0.0, 0.0, 1.0], [np.sin(d), 0.0, np.cos(d)], [0.0, np.sin(d), np.cos(d)]])
    uv, valid = camera.project(rays)
    if not np.all(valid):
        return np.full(2, np.nan), np.full(2, np.nan)
    return uv[0], np.array([uv[1, 0] - uv[0, 0], uv[2, 1] - uv[0, 1]]) / d


def parameter_errors(camera: object, truth: object) -> dict[str, float]:
    """Errors against the truth (see the module docstring): every unified parameter between
    unified cameras, and for every model (the truth's too: a rig's cameras may be of any
    model) ``u0``, ``v0`` (pixels) and ``centre_slope_relative``."""
    both_unified = has_xi(camera) and has_xi(truth)
    out: dict[str, float] = unified_errors(camera, truth) if both_unified else {}
    centre, slope = centre_and_slope(camera)
    true_centre, true_slope = centre_and_slope(truth)
    if not both_unified:
        out["u0"] = float(centre[0] - true_centre[0])
        out["v0"] = float(centre[1] - true_centre[1])
    out["centre_slope_relative"] = float(np.mean((slope - true_slope) / true_slope))
    return out


def project_points(camera: object, points: list[np.ndarray]) -> list[np.ndarray]:
    """Each array of camera-frame points (N_k, 3) projected, in one ``project`` call (an
    mrcal model's runs the helper once)."""
    if not points:
        return []
    uv, _ = camera.project(np.concatenate(points))
    return np.split(uv, np.cumsum([len(p) for p in points])[:-1])
