"""Where the posters' corners come from at every control step: trackers behind one protocol.

* :class:`SimulatedTracker` (default): the exact projections of the posters' known corners
  (:func:`omnisynth.render.scene.target_truth`, 2 px inside the image) plus Gaussian noise of
  ``navigation.point_noise_px``: seen by a level camera 0.4 m above the floor, a poster 1-2 m
  ahead is squeezed to a few pixels vertically, and OpenCV finds only the nearest one;
* :class:`DetectingTracker` (``--tracker detected``): OpenCV's detector on every rendered view
  (``scenes/navigation_wall.toml`` is the scene it follows).

Corners are keyed by (poster id, corner index), so a key image and a view match by key.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from omnisynth.core.geometry import invert, transform_points
from omnisynth.navigation.spec import NavigationSpec
from omnisynth.render.poses import checker_outline
from omnisynth.render.scene import target_truth
from omnisynth.validate.detection.checkerboard import order_against_truth
from omnisynth.validate.detection.registry import find_corners

Corners = dict[tuple[str, int], np.ndarray]
"""(poster id, corner index) -> pixel (2,)."""


class Tracker(Protocol):
    """What the control loop asks of a tracker."""

    def corners(self, t_world_cam: np.ndarray, gray: np.ndarray | None = None) -> Corners:
        """The posters' corners seen by a camera at ``t_world_cam`` (in ``gray`` if given)."""
        ...


class SimulatedTracker:
    """Corners of the posters as a tracker gives them: the ground truth of
    :func:`~omnisynth.render.scene.target_truth` (valid, facing the camera, ``MARGIN_PX``
    inside the image) plus N(0, point_noise_px^2) per coordinate."""

    MARGIN_PX = 2.0

    def __init__(self, spec: NavigationSpec, rng: np.random.Generator) -> None:
        self.camera = spec.dataset.camera
        self.targets = spec.dataset.targets
        self.noise = spec.point_noise_px
        self.rng = rng

    def corners(self, t_world_cam: np.ndarray, gray: np.ndarray | None = None) -> Corners:
        """The posters' corners seen from ``t_world_cam`` (``gray`` is not looked at)."""
        t_cam_world = invert(t_world_cam)
        out = {}
        for placed in self.targets:
            truth = target_truth(self.camera, placed, t_cam_world, margin_px=self.MARGIN_PX)
            noisy = truth.corners_px + self.rng.normal(0.0, self.noise, truth.corners_px.shape)
            out.update({(truth.id, k): noisy[k] for k in np.flatnonzero(truth.corners_valid)})
        return out


class DetectingTracker:
    """Corners found by OpenCV in rendered views (validate.detection, classic detector with our
    rectified refinement), one poster at a time in a window around where it projects; the
    grid's order is resolved against that projection, as everywhere in omnisynth. A poster whose
    squares are not all inside the image, or span fewer than ``min_size_px``, is not tried."""

    def __init__(self, spec: NavigationSpec, render_gray: Callable[[np.ndarray], np.ndarray],
                 min_size_px: float = 40.0, margin_px: int = 6) -> None:
        self.camera = spec.dataset.camera
        self.targets = spec.dataset.targets
        self.render_gray = render_gray
        self.min_size = min_size_px
        self.margin = margin_px

    def corners(self, t_world_cam: np.ndarray, gray: np.ndarray | None = None) -> Corners:
        """The posters' corners detected in ``gray`` (rendered from ``t_world_cam`` if None)."""

        gray = self.render_gray(t_world_cam) if gray is None else gray
        t_cam_world = invert(t_world_cam)
        out = {}
        for placed in self.targets:
            board = placed.board
            t_cam_target = t_cam_world @ placed.T_world_target
            if invert(t_cam_target)[2, 3] >= 0:
                continue
            outline, ok = self.camera.project(transform_points(t_cam_target,
                                                               checker_outline(board)))
            if not (ok.all() and self.camera.in_image(outline, 3.0).all()):
                continue
            lo, hi = outline.min(axis=0), outline.max(axis=0)
            if min(hi - lo) < 0.25 * self.min_size or max(hi - lo) < self.min_size:
                continue
            x0, y0 = (int(max(v - self.margin, 0)) for v in lo)
            x1 = int(min(hi[0] + self.margin, gray.shape[1] - 1))
            y1 = int(min(hi[1] + self.margin, gray.shape[0] - 1))
            cols, rows = board.inner_corners
            found = find_corners(np.ascontiguousarray(gray[y0:y1 + 1, x0:x1 + 1]), cols, rows,
                                 "classic", drop_inconsistent=True)
            if found is None:
                continue
            predicted, _ = self.camera.project(transform_points(t_cam_target,
                                                                board.object_points()))
            ordered = order_against_truth(found + np.array([x0, y0]), predicted, cols, rows)
            out.update({(board.id, k): ordered[k] for k in range(len(ordered))
                        if np.isfinite(ordered[k]).all()})
        return out


