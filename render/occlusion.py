"""Which target corners another object hides: one shadow ray per corner, Mitsuba's ray test.

The cameras are central, so a corner is seen only if the segment from the camera's centre
(at the corner's own time, for a rolling shutter) to the corner crosses no surface first.
The test runs in Mitsuba's ``llvm_ad_rgb`` variant (the CPU's, which every install has)
whatever variant renders, so render and verify compute one truth; all of a call's rays are
traced as one vectorised ``ray_test``. The variant set before is restored (where none was,
llvm_ad_rgb stays set: Mitsuba cannot unset one). It used ``scalar_rgb`` with one Python
call per ray: each switch from a render's llvm variant to scalar and back re-decorates
Mitsuba's own ``@dr.syntax`` functions (7 a truth computation), and after about 140 in one
process Dr.Jit printed a RuntimeWarning to stderr (the bad-input tests, a benchmark suite).
A corner whose segment grazes an occluder's edge to within float32's error could in
principle be decided differently by another CPU's ray tracer; no margin can exclude that
measure-zero case, and ``verify`` would name such a frame.
Mitsuba is imported only inside :func:`blocked_segments`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

OCCLUSION_VARIANT = "llvm_ad_rgb"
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
        unit, length, t_max = _allowed_t(origins, ends)
        idx = np.flatnonzero(length > 0)
        if not len(idx):
            return out
        ray = mi.Ray3f(mi.Point3f(*(origins[idx].T.astype(np.float32))),
                       mi.Vector3f(*(unit[idx].T.astype(np.float32))))
        ray.maxt = mi.Float(t_max[idx].astype(np.float32))
        out[idx] = np.asarray(scene.ray_test(ray), dtype=bool)
    return out


def _allowed_t(origins: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                               np.ndarray]:
    """Unit directions (N, 3), lengths (N,) and the farthest hit distance counted (N,):
    (1 - SEGMENT_MARGIN) of each length: what Mitsuba's test and the closed forms share."""
    delta = ends - origins
    length = np.linalg.norm(delta, axis=1)
    unit = np.divide(delta, length[:, None], out=np.zeros_like(delta), where=length[:, None] > 0)
    return unit, length, length * (1.0 - SEGMENT_MARGIN)


def blocked_by_spheres(origins: np.ndarray, ends: np.ndarray, centres: np.ndarray,
                       radii: np.ndarray) -> np.ndarray:
    """(N,) bool: does the segment origins[i] -> ends[i] (m) cross the surface of any sphere
    (centres (M, 3), radii (M,), m) before the counted distance? With unit direction d and
    b = d.(o - c), q = |o - c|^2 - r^2, the surface lies at t = -b -+ sqrt(b^2 - q); a crossing
    in [0, t_max] blocks (a segment wholly inside a sphere crosses none), as Mitsuba's ray test
    of a sphere shape decides."""
    origins = np.asarray(origins, float).reshape(-1, 3)
    ends = np.asarray(ends, float).reshape(-1, 3)
    unit, length, t_max = _allowed_t(origins, ends)
    out = np.zeros(len(origins), dtype=bool)
    for centre, radius in zip(np.asarray(centres, float).reshape(-1, 3),
                              np.asarray(radii, float).reshape(-1), strict=True):
        rel = origins - centre
        b = np.einsum("ij,ij->i", unit, rel)
        disc = b * b - (np.einsum("ij,ij->i", rel, rel) - radius * radius)
        root = np.sqrt(np.maximum(disc, 0.0))
        for t in (-b - root, -b + root):
            out |= (disc >= 0) & (length > 0) & (t >= 0) & (t <= t_max)
    return out


def blocked_by_box_walls(origins: np.ndarray, ends: np.ndarray, centre: np.ndarray,
                         size: np.ndarray) -> np.ndarray:
    """(N,) bool: does the segment cross a wall of the axis-aligned box (centre, size, m)
    before the counted distance? Slabs: the segment meets the box's surface where it enters
    (t_in, the largest of the per-axis near distances) and leaves (t_out, the smallest far
    one), when t_in <= t_out; either crossing in [0, t_max] blocks. From inside a room to a
    board inside it there is none."""
    origins = np.asarray(origins, float).reshape(-1, 3)
    ends = np.asarray(ends, float).reshape(-1, 3)
    unit, length, t_max = _allowed_t(origins, ends)
    lo = np.asarray(centre, float) - np.asarray(size, float) / 2
    hi = np.asarray(centre, float) + np.asarray(size, float) / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_lo, t_hi = (lo - origins) / unit, (hi - origins) / unit
    parallel = unit == 0  # a wall parallel to the segment: inside its slab or never
    inside = (origins >= lo) & (origins <= hi)
    near = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(t_lo, t_hi))
    far = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(t_lo, t_hi))
    t_in, t_out = near.max(axis=1), far.min(axis=1)
    meets = (t_in <= t_out) & (length > 0)
    return meets & (((t_in >= 0) & (t_in <= t_max)) | ((t_out >= 0) & (t_out <= t_max)))
