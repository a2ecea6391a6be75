"""Which target corners another object hides: one shadow ray per corner, Mitsuba's ray test.

The cameras are central, so a corner is seen only if the segment from the camera's centre
(at the corner's own time, for a rolling shutter) to the corner crosses no surface first.
The test runs in Mitsuba's ``scalar_rgb`` variant whatever variant renders, so the truth is
the same on every machine (render and verify alike); the variant set before is restored
(where none was, scalar_rgb stays set: Mitsuba cannot unset one).
Mitsuba is imported only inside :func:`blocked_segments`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

OCCLUSION_VARIANT = "scalar_rgb"
SEGMENT_MARGIN = 1e-4
"""A hit counts when it is nearer than (1 - SEGMENT_MARGIN) of the segment's length. The
corner lies on its own board's surface, which the ray reaches at t = length: Mitsuba's
float32 hit distance is good to a few 1e-7 relative, so 1e-4 (0.05 mm at 0.5 m) leaves the
board itself out with a margin of 100 and still counts anything in front of the print."""


def blocked_segments(build_scene: Callable[[], dict], origins: np.ndarray,
                     ends: np.ndarray) -> np.ndarray:
    """(N,) bool: does the segment origins[i] -> ends[i] (world, metres) hit a surface of the
    scene ``build_scene()`` returns (a Mitsuba scene dict, built under OCCLUSION_VARIANT) before
    (1 - SEGMENT_MARGIN) of its length? Segments of zero length are not blocked."""
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    ends = np.asarray(ends, dtype=np.float64).reshape(-1, 3)
    out = np.zeros(len(origins), dtype=bool)
    if not len(origins):
        return out
    import mitsuba as mi

    if mi.variant() is None:  # none to restore (Mitsuba cannot unset one): keep ours set
        mi.set_variant(OCCLUSION_VARIANT)
    with mi.util.scoped_set_variant(OCCLUSION_VARIANT):
        scene = mi.load_dict(build_scene())
        delta = ends - origins
        length = np.linalg.norm(delta, axis=1)
        for i in np.flatnonzero(length > 0):
            ray = mi.Ray3f(mi.Point3f(*origins[i]), mi.Vector3f(*(delta[i] / length[i])))
            ray.maxt = float(length[i] * (1.0 - SEGMENT_MARGIN))
            out[i] = bool(scene.ray_test(ray))
    return out
