"""Camera poses: look-at frames and seeded random views of a target.

All poses are 4x4 rigid transforms named by the way they map: ``T_cam_world`` takes world
points into the OpenCV camera frame (x right, y down, z forward), X_c = R X_w + t.
"""

from __future__ import annotations

import math

import numpy as np

from omnisynth.core.geometry import invert, rigid, rotation_about, transform_points
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.spec_fields import LoopProgress, SpecError
from omnisynth.render.spec_types import AroundTargetViews, LookAt, PlacedTarget
from omnisynth.render.targets import Target

MITSUBA_FROM_OPENCV = np.diag([-1.0, -1.0, 1.0, 1.0])
"""Flip between the OpenCV camera frame and Mitsuba's look_at frame (x left, y up)."""


def look_at(view: LookAt) -> np.ndarray:
    """T_world_cam of a camera at ``origin`` looking at ``target``; ``up`` appears up (-y)."""
    z = view.target - view.origin
    z = z / np.linalg.norm(z)
    y = -(view.up - np.dot(view.up, z) * z)
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return rigid(np.stack([x, y, z], axis=1), view.origin)


def mitsuba_to_world(T_world_cam: np.ndarray) -> np.ndarray:
    """The ``to_world`` of a Mitsuba sensor whose OpenCV camera pose is T_world_cam."""
    return T_world_cam @ MITSUBA_FROM_OPENCV


def checker_outline(board: Target, per_edge: int = 24) -> np.ndarray:
    """Points (M, 3) along the boundary of the pattern (without the border), target frame."""
    x0, x1, y0, y1 = board.pattern_bounds()
    s = np.linspace(0.0, 1.0, per_edge, endpoint=False)
    edges = [
        np.stack([x0 + s * (x1 - x0), np.full_like(s, y0)], axis=1),
        np.stack([np.full_like(s, x1), y0 + s * (y1 - y0)], axis=1),
        np.stack([x1 - s * (x1 - x0), np.full_like(s, y1)], axis=1),
        np.stack([np.full_like(s, x0), y1 - s * (y1 - y0)], axis=1),
    ]
    pts = np.concatenate(edges)
    return np.concatenate([pts, np.zeros((len(pts), 1))], axis=1)


def board_fully_visible(camera: UnifiedCamera, board: Target,
                        T_cam_target: np.ndarray, margin_px: float) -> bool:
    """True when every inner corner and the squares' outline project validly inside the image
    (``margin_px`` from its border) and the printed face looks towards the camera."""
    camera_in_target = invert(T_cam_target)[:3, 3]
    if camera_in_target @ board.face_normal() <= 0.0:  # behind the printed face
        return False
    pts = np.concatenate([board.object_points(), checker_outline(board)])
    uv, valid = camera.project(transform_points(T_cam_target, pts))
    return bool(np.all(valid & camera.in_image(uv, margin_px)))


def random_views(camera: UnifiedCamera, placed: PlacedTarget, views: AroundTargetViews,
                 rng: np.random.Generator) -> list[np.ndarray]:
    """``views.count`` seeded T_cam_target poses that see the whole board.

    Each view: the board centre at an off-axis angle theta (uniform in views.off_axis_deg)
    and azimuth phi (uniform) from the optical axis, at a distance uniform in views.distance;
    the board's face normal points back along the line of sight, tilted by an angle uniform
    in views.tilt_deg about a random axis, then rolled uniformly about its normal. Poses whose
    board is not fully visible (:func:`board_fully_visible`) are drawn again.
    """
    board = placed.board
    x0, x1, y0, y1 = board.bounds()
    centre_target = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    poses: list[np.ndarray] = []
    with LoopProgress("views", "placing views", views.count, "view") as progress:
        for attempt in range(1, views.max_attempts + 1):
            pose = _draw_view(board, centre_target, views, rng)
            if board_fully_visible(camera, board, pose, views.margin_px):
                poses.append(pose)
                if len(poses) == views.count:
                    progress.update(len(poses), f"{attempt} attempts")
                    return poses
            progress.update(len(poses), f"{attempt} attempts")
    raise SpecError(
        f"views: only {len(poses)} of {views.count} poses see the whole board "
        f"'{board.id}' after {views.max_attempts} attempts; allowed ranges to relax: "
        "views.distance (further away), views.off_axis_deg, views.tilt_deg, views.margin_px"
    )


def _draw_view(board: Target, centre_target: np.ndarray, views: AroundTargetViews,
               rng: np.random.Generator) -> np.ndarray:
    """One random T_cam_target of :func:`random_views` (its draws, in this order)."""
    theta = math.radians(rng.uniform(*views.off_axis_deg))
    phi = rng.uniform(0.0, 2 * math.pi)
    direction = np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                          math.cos(theta)])
    distance = rng.uniform(*views.distance)
    # target z axis (away from the camera, the face looks along -z) along the line of sight
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0, 1.0, 0])
    tilt_axis = np.cross(direction, helper)
    tilt_axis /= np.linalg.norm(tilt_axis)
    tilt_axis = rotation_about(direction, rng.uniform(0, 2 * math.pi)) @ tilt_axis
    z_t = rotation_about(tilt_axis, math.radians(rng.uniform(*views.tilt_deg))) @ direction
    x_t = np.cross(helper, z_t)
    x_t /= np.linalg.norm(x_t)
    x_t = rotation_about(z_t, rng.uniform(0, 2 * math.pi)) @ x_t
    y_t = np.cross(z_t, x_t)
    rotation = np.stack([x_t, y_t, z_t], axis=1)
    if board.face_normal()[2] > 0:  # a face towards +z (Kalibr's frame): turn over about x
        rotation = rotation @ np.diag([1.0, -1.0, -1.0])
    return rigid(rotation, distance * direction - rotation @ centre_target)
