"""mrcal as calibrator: ``mrcal-opencv8`` (LENSMODEL_OPENCV8) and ``mrcal-splined``
(LENSMODEL_SPLINED_STEREOGRAPHIC, :data:`SPLINED_LENSMODEL`, 240 degrees across).

Each writes a ``corners.vnl`` of the observed corners and runs ``mrcal-calibrate-cameras`` on it
in Debian's Python (:mod:`omnisynth.validate.models.mrcal_bridge`, the helper
``mrcal_tool.py``), with ``--lensmodel``, ``--focal`` (:func:`focal_estimate`, from the
corners alone), ``--object-spacing``, ``--object-width-n``, ``--object-height-n`` and
``--imagersize``; everything else is mrcal's default (outlier rejection, regularisation, the
board-warp solve). mrcal reports the projection uncertainty, which fills
:attr:`CalibrationResult.uncertainty` (``mrcal.projection_uncertainty``, what='covariance',
rays at infinity, on a :data:`UNCERTAINTY_GRID_STEP_PX` pixel grid).

mrcal's calibration object is a regular W x H grid of one spacing (``mrcal.
ref_calibration_object``: point (i, j) at (j s, i s, 0)), so the views' object points must be
one (:func:`board_layout`): a checkerboard is, in its own frame; a ChArUco board's corners are
one, offset by a square; a Kalibr AprilGrid's corners are four interleaved grids of pitch
tag_size (1 + tag_spacing) (the tags' bottom-left, bottom-right, top-right and top-left
corners), so each AprilGrid view becomes four board observations with poses of their own,
which loses the constraint that they are one rigid sheet but uses every corner. A view's pose
is that of its first sub-grid mrcal kept, moved back to the target's frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from omnisynth.core.geometry import pose_matrix
from omnisynth.render.cameras import PinholeRadtan8Camera
from omnisynth.validate.calibrators.base import CalibrationInput, Calibrator, too_few_views
from omnisynth.validate.models.mrcal_bridge import (
    MrcalCamera,
    MrcalError,
    MrcalUnavailableError,
    call,
)
from omnisynth.validate.records import CalibrationResult, UncertaintyMap, View

SPLINED_LENSMODEL = "LENSMODEL_SPLINED_STEREOGRAPHIC_order=3_Nx=16_Ny=12_fov_x_deg=240"
"""mrcal's rich model (doc/lensmodels.org, "Splined stereographic lens model"): a cubic
B-spline correction on a 16 x 12 knot grid spanning 240 degrees horizontally, wide enough for
the 220-degree lens and for the 640-pixel width of the ORIFL190-3 images (220 degrees to the
image edge along +-x)."""
UNCERTAINTY_GRID_STEP_PX = 16
"""Spacing of the pixel grid of mrcal's uncertainty map (1200 pixels on 640 x 480, 0.4 s)."""
LATTICE_TOLERANCE_M = 1e-7
"""Object points closer than this (metres) are one grid line (targets are exact to 1e-12)."""
FOCAL_CANDIDATES = 64
"""Focal lengths tried by :func:`focal_estimate`, spaced geometrically in [0.05, 3] x width."""


@dataclass(frozen=True)
class BoardLayout:
    """The views' object points as mrcal boards: ``spacing`` (metres), ``width_n`` x
    ``height_n`` points, and the target-frame origins (x, y) of the sub-grids (one, or four
    for an AprilGrid); ``cell(points)`` gives each point's (sub-grid, row i, column j)."""

    spacing: float
    width_n: int
    height_n: int
    x_lines: tuple[np.ndarray, ...]
    y_lines: tuple[np.ndarray, ...]

    @property
    def origins(self) -> list[tuple[float, float]]:
        return [(float(xs[0]), float(ys[0])) for ys in self.y_lines for xs in self.x_lines]

    def cell(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sub = np.full(len(points), -1)
        rows = np.zeros(len(points), dtype=int)
        cols = np.zeros(len(points), dtype=int)
        for a, ys in enumerate(self.y_lines):
            for b, xs in enumerate(self.x_lines):
                dx = np.abs(points[:, 0, None] - xs[None, :])
                dy = np.abs(points[:, 1, None] - ys[None, :])
                hit = (dx.min(axis=1) < LATTICE_TOLERANCE_M) & (dy.min(axis=1)
                                                                 < LATTICE_TOLERANCE_M)
                sub[hit] = a * len(self.x_lines) + b
                rows[hit] = dy.argmin(axis=1)[hit]
                cols[hit] = dx.argmin(axis=1)[hit]
        return sub, rows, cols


def _lines(values: np.ndarray, axis: str) -> tuple[tuple[np.ndarray, ...], float]:
    """Split the distinct coordinates along one axis into 1 or 2 interleaved arithmetic
    sequences of one pitch; ValueError when they are neither."""
    distinct = np.unique(np.round(values / LATTICE_TOLERANCE_M)) * LATTICE_TOLERANCE_M
    if len(distinct) < 2:
        raise ValueError(f"mrcal needs a grid target: the object points have one {axis} value")
    steps = np.diff(distinct)
    if np.ptp(steps) < 10 * LATTICE_TOLERANCE_M:
        return (distinct,), float(steps.mean())
    classes = (distinct[0::2], distinct[1::2])
    if len(distinct) % 2 == 0 and all(
            len(c) > 1 and np.ptp(np.diff(c)) < 10 * LATTICE_TOLERANCE_M for c in classes):
        pitch = float(np.diff(classes[0]).mean())
        if abs(float(np.diff(classes[1]).mean()) - pitch) < 10 * LATTICE_TOLERANCE_M:
            return classes, pitch
    raise ValueError(f"mrcal needs a regular grid target: the object points' {axis} values "
                     f"are not evenly spaced (nor two interleaved grids of one pitch)")


def board_layout(views: list[View]) -> BoardLayout:
    """The board mrcal sees, from the union of the views' object points (every view shows one
    target, so together they name each grid line); ValueError naming what does not fit."""
    points = np.concatenate([v.object_points for v in views])
    if np.ptp(points[:, 2]) > LATTICE_TOLERANCE_M:
        raise ValueError("mrcal needs a planar target (object points with one z)")
    x_lines, px = _lines(points[:, 0], "x")
    y_lines, py = _lines(points[:, 1], "y")
    if abs(px - py) > 10 * LATTICE_TOLERANCE_M:
        raise ValueError(f"mrcal's board has one spacing; the target's grid pitch is {px:g} m "
                         f"along x and {py:g} m along y")
    if len({len(x) for x in x_lines}) != 1 or len({len(y) for y in y_lines}) != 1:
        raise ValueError("the target's interleaved grids differ in size; mrcal's observations "
                         "share one W x H")
    return BoardLayout(spacing=px, width_n=len(x_lines[0]), height_n=len(y_lines[0]),
                       x_lines=x_lines, y_lines=y_lines)


def focal_estimate(views: list[View], width: int, height: int) -> float:
    """A seed for ``--focal`` from the corners alone (pixels per radian at the centre).

    mrcal seeds with a stereographic model, r = 2 f tan(theta / 2) about c = ((W - 1) / 2,
    (H - 1) / 2). For each candidate f the corners are lifted with it and each view's plane
    fitted by the homography H between the board (X, Y, 1) and the rays (DLT on ray x H q =
    0); the f whose median per-view RMS angle between ray and H q, times f (pixels near the
    centre, so that a long focal length, whose rays all lie near the axis, gains nothing), is
    smallest is returned.
    """
    centre = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
    candidates = np.geomspace(0.05 * width, 3.0 * width, FOCAL_CANDIDATES)
    scores = []
    for f in candidates:
        per_view = []
        for view in views:
            if len(view.image_points) < 6:
                continue
            m = (view.image_points - centre) / f
            r = np.linalg.norm(m, axis=1)
            theta = 2.0 * np.arctan(r / 2.0)
            scale = np.where(r > 0, np.sin(theta) / np.where(r > 0, r, 1.0), 1.0)
            rays = np.column_stack([m * scale[:, None], np.cos(theta)])
            q = np.column_stack([view.object_points[:, :2], np.ones(len(rays))])
            per_view.append(f * _plane_fit_rms(q, rays))
        scores.append(np.median(per_view) if per_view else math.inf)
    return float(candidates[int(np.argmin(scores))])


def _plane_fit_rms(q: np.ndarray, rays: np.ndarray) -> float:
    """RMS angle (radians) between rays and H q for the DLT homography of the plane."""
    zeros = np.zeros_like(q)
    rows = np.concatenate([
        np.hstack([zeros, -rays[:, 2:3] * q, rays[:, 1:2] * q]),
        np.hstack([rays[:, 2:3] * q, zeros, -rays[:, 0:1] * q])])
    _, _, vt = np.linalg.svd(rows)
    h = vt[-1].reshape(3, 3)
    pred = q @ h.T
    pred /= np.linalg.norm(pred, axis=1, keepdims=True)
    if np.sum(np.einsum("ij,ij->i", pred, rays)) < 0:
        pred = -pred
    cos = np.clip(np.einsum("ij,ij->i", pred, rays), -1.0, 1.0)
    return float(np.sqrt(np.mean(np.arccos(cos) ** 2)))


def _observations(views: list[View], layout: BoardLayout
                  ) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """(Nobs, H, W, 2) pixels, NaN where missing, and (view id, sub-grid) per observation."""
    n_sub = len(layout.origins)
    grids, owners = [], []
    for view in views:
        sub, rows, cols = layout.cell(view.object_points)
        for k in range(n_sub):
            inside = sub == k
            if not inside.any():
                continue
            grid = np.full((layout.height_n, layout.width_n, 2), np.nan)
            grid[rows[inside], cols[inside]] = view.image_points[inside]
            grids.append(grid)
            owners.append((view.id, k))
    return np.array(grids), owners


def uncertainty_pixels(width: int, height: int, step: int = UNCERTAINTY_GRID_STEP_PX
                       ) -> np.ndarray:
    """Grid pixels (N, 2): every ``step`` pixels from step / 2, in OpenCV pixels."""
    us = np.arange(step / 2.0, width, step)
    vs = np.arange(step / 2.0, height, step)
    u, v = np.meshgrid(us, vs)
    return np.column_stack([u.ravel(), v.ravel()])


FOCAL_SEED_FACTORS = (1.0, 1.3, 1.7, 0.75)
"""Multiples of :func:`focal_estimate` tried as ``--focal`` until mrcal solves: a pinhole
model's focal length at the centre is not the stereographic one, and from a seed too short
mrcal can end in a failed factorisation or a wrong minimum (BoofCV's 200-degree photographs,
LENSMODEL_OPENCV8 with the corners of commit 561979d: an RMS of 218 px from the estimate,
152 px, 3.01 px from 1.3 x, solved from 1.7 x; which seed solves moves with the corners'
last hundredths of a pixel)."""
MIN_INLIER_CORNERS = 4
"""Fewest corners mrcal must keep in a view for its pose to count (a plane's pose needs 4): its
outlier rejection can reject a whole view that it posed wrongly, and keep the pose."""
MAX_SOLVED_RMS_PX = 3.0
"""mrcal's RMS over its inliers above which a solve is taken for a wrong minimum and the
next seed is tried (a calibration of detected corners reaches under 1 px)."""


def _mrcal(name: str, lensmodel: str, views: list[View], width: int, height: int,
           loss: str) -> CalibrationResult:
    if (failed := too_few_views(name, views)) is not None:
        return failed
    try:
        layout = board_layout(views)
    except ValueError as err:
        return CalibrationResult(name=name, status="failed", reason=str(err))
    grid, owners = _observations(views, layout)
    names = [f"obs{k:05d}.png" for k in range(len(owners))]
    estimate = focal_estimate(views, width, height)
    pixels = uncertainty_pixels(width, height)
    tried: list[str] = []
    reply = arrays = None
    for factor in FOCAL_SEED_FACTORS:
        focal = factor * estimate
        request = {"lensmodel": lensmodel, "focal": focal, "spacing": layout.spacing,
                   "width_n": layout.width_n, "height_n": layout.height_n, "width": width,
                   "height": height, "names": names, "glob": "obs*.png"}
        try:
            reply, arrays = call("calibrate", request, {"grid": grid,
                                                         "uncertainty_pixels": pixels})
        except MrcalUnavailableError as err:
            return CalibrationResult(name=name, status="failed", reason=str(err))
        except MrcalError as err:
            reply = None
            tried.append(f"--focal {focal:.1f}: {err}")
            continue
        if reply["rms_px"] is not None and reply["rms_px"] <= MAX_SOLVED_RMS_PX:
            break
        tried.append(f"--focal {focal:.1f}: a solve of RMS {reply['rms_px']:.3g} px")
        reply = None
    if reply is None:
        return CalibrationResult(name=name, status="failed",
                                 reason="mrcal failed from every focal seed: " + "; ".join(tried))
    intrinsics = reply["intrinsics"]
    if lensmodel == "LENSMODEL_OPENCV8":
        camera = PinholeRadtan8Camera(width, height, *intrinsics)
    else:
        camera = MrcalCamera(width, height, reply["lensmodel"], tuple(intrinsics),
                             reply["cameramodel"])
    poses = {}
    for file_name, (view_id, k) in zip(names, owners, strict=True):
        rt = reply["frames"].get(file_name)
        if rt is None or view_id in poses:
            continue
        ox, oy = layout.origins[k]
        shift = np.eye(4)
        shift[:2, 3] = (-ox, -oy)
        poses[view_id] = pose_matrix(np.array(rt[:3]), np.array(rt[3:])) @ shift
    dropped = [v.id for v in views if v.id not in poses]
    inliers = reply.get("inliers", {})
    kept: dict[str, int] = {}  # a view's corners mrcal kept, over its observations
    for file_name, (view_id, _) in zip(names, owners, strict=True):
        if file_name in inliers:
            kept[view_id] = kept.get(view_id, 0) + inliers[file_name]
    rejected = sorted(v for v, n in kept.items() if v in poses and n < MIN_INLIER_CORNERS)
    for view_id in rejected:  # its pose rests on no corner: not a pose
        del poses[view_id]
    covariance = arrays["covariance"]
    finite = np.all(np.isfinite(covariance.reshape(len(covariance), -1)), axis=1)
    notes = [f"first tried {t}" for t in tried]
    notes += [] if reply.get("seed", 0) == 0 else [
        f"mrcal's solve ended in a failed factorisation with numpy seeds 0 to "
        f"{reply['seed'] - 1}; seed {reply['seed']} solved (its initial distortions are drawn "
        f"at random)"]
    seed_text = "" if factor == 1.0 else f"{factor:g} x "
    notes += [f"--focal {focal:.1f} px ({seed_text}the stereographic seed estimated from the "
              f"corners); "
             f"{layout.width_n} x {layout.height_n} board, spacing {layout.spacing:g} m"]
    if len(layout.origins) > 1:
        notes.append(f"the target's corners are {len(layout.origins)} interleaved grids; each "
                     "view was given to mrcal as that many board observations with their own "
                     "poses")
    if reply.get("outliers"):
        notes.append(f"mrcal rejected {reply['outliers']} of {reply['points']} corners as "
                     "outliers")
    if dropped:
        notes.append(f"mrcal dropped view(s) {', '.join(dropped)} (3 or fewer corners)")
    if rejected:
        notes.append(f"mrcal's outlier rejection left view(s) {', '.join(rejected)} with "
                     f"fewer than {MIN_INLIER_CORNERS} corners: their poses are left out")
        dropped = dropped + rejected
    if loss != "linear":
        notes.append(f"mrcal-calibrate-cameras has its own outlier rejection; --loss {loss} "
                     "was not applied")
    return CalibrationResult(
        name=name, status="ok", camera=camera, poses=poses, rms_px=reply["rms_px"],
        dropped_views=dropped, notes=notes,
        uncertainty=UncertaintyMap(pixels=pixels[finite], covariance=covariance[finite],
                                   method="mrcal.projection_uncertainty (what='covariance', "
                                          "rays at infinity)",
                                   grid_step_px=UNCERTAINTY_GRID_STEP_PX))


def mrcal_opencv8(given: CalibrationInput) -> CalibrationResult:
    """mrcal with LENSMODEL_OPENCV8, a pinhole with OpenCV's rational distortion."""
    return _mrcal("mrcal-opencv8", "LENSMODEL_OPENCV8", given.views, given.width, given.height,
                  given.loss)


def mrcal_splined(given: CalibrationInput) -> CalibrationResult:
    """mrcal with :data:`SPLINED_LENSMODEL`."""
    return _mrcal("mrcal-splined", SPLINED_LENSMODEL, given.views, given.width, given.height,
                  given.loss)


CALIBRATORS = (
    Calibrator("mrcal-opencv8", "mrcal-calibrate-cameras, LENSMODEL_OPENCV8", mrcal_opencv8),
    Calibrator("mrcal-splined", "mrcal-calibrate-cameras, a splined stereographic model over "
               "240 degrees", mrcal_splined),
)
