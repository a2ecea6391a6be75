"""A frame's layers from render/frame_renderer.py with a camera's time (render/spec_cameras.py):
a rolling shutter's geometry layers hold each row at its row's time, so the EXR positions
reprojected at their row's time agree with the truth corners (the fixed point of
render/scene.py: rolling_target_truth); a default-timing frame renders as before."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from omnisynth.render.scene import build_frames, camera_poses, timing_ns
from omnisynth.render.spec import parse_spec

CAMERA = {"width": 96, "height": 72, "fu": 130.0, "fv": 130.0, "xi": 2.9, "u0": 47.5,
          "v0": 35.5}
"""A 96 x 72 omnidir camera (the shipped ORIFL190's field of view on a tiny sensor)."""


def moving_spec(camera_extra: dict | None = None) -> dict:
    """Three frames at 10 Hz sweeping 0.6 m past a board 0.7 m away while turning (about
    3 m/s and 0.5 rad/s: some 500 px/s at the board), a bspline trajectory."""
    waypoints = [{"time": 0.1 * k, "origin": [-0.3 + 0.3 * k, 0.05 * (k % 2), -0.7],
                  "target": [0.05 * k, 0.0, 0.0]} for k in range(3)]
    return {"name": "moving", "seed": 3, "render": {"spp": 1},
            "camera": {**CAMERA, **(camera_extra or {})},
            "targets": [{"id": "board", "inner_corners": [6, 5], "square_size": 0.05}],
            "views": {"mode": "trajectory", "rate_hz": 10.0, "interpolation": "bspline",
                      "waypoints": waypoints}}


def exr_corners(layers: dict, truth: object, T_target_world: np.ndarray) -> np.ndarray:
    """Each valid corner's pixel as the EXR sees it: the board points of the EXR's positions
    at the 4 pixel centres around the truth's pixel, and the point of the bilinear map
    between them that is the corner (Newton on the 2 x 2 cell). NaN where a neighbour
    misses the board or lies outside the image."""
    position = np.stack([layers[f"position.{a}"] for a in "XYZ"], axis=-1).astype(np.float64)
    board = position @ T_target_world[:3, :3].T + T_target_world[:3, 3]
    height, width = position.shape[:2]
    out = np.full((len(truth.corners_px), 2), np.nan)
    for k in np.flatnonzero(truth.corners_valid):
        u, v = truth.corners_px[k]
        x0, y0 = int(np.floor(u)), int(np.floor(v))
        if not (0 <= x0 < width - 1 and 0 <= y0 < height - 1):
            continue
        cell = board[y0:y0 + 2, x0:x0 + 2, :2]  # [row][column]
        if np.abs(board[y0:y0 + 2, x0:x0 + 2, 2]).max() > 1e-4:  # not all on the board
            continue
        target = truth.object_points[k, :2]
        a = np.array([u - x0, v - y0])
        for _ in range(20):
            f = ((1 - a[0]) * (1 - a[1]) * cell[0, 0] + a[0] * (1 - a[1]) * cell[0, 1]
                 + (1 - a[0]) * a[1] * cell[1, 0] + a[0] * a[1] * cell[1, 1])
            da = (1 - a[1]) * (cell[0, 1] - cell[0, 0]) + a[1] * (cell[1, 1] - cell[1, 0])
            db = (1 - a[0]) * (cell[1, 0] - cell[0, 0]) + a[0] * (cell[1, 1] - cell[0, 1])
            a = a - np.linalg.solve(np.stack([da, db], axis=1), f - target)
        out[k] = [x0 + a[0], y0 + a[1]]
    return out


@pytest.fixture(scope="module")
def rolling() -> tuple:
    """The moving spec with a 100 us rolling shutter, its frames and frame 1's layers."""
    from omnisynth.render.frame_renderer import FrameRenderer

    spec = parse_spec(moving_spec({"shutter": "rolling", "line_delay": 100e-6}))
    frames = build_frames(spec)
    layers = FrameRenderer(spec).render(frames[1])
    return spec, frames, layers


def test_rolling_truth_corners_are_where_the_exr_sees_them(rolling):
    spec, frames, layers = rolling
    frame = frames[1]
    truth = frame.targets[0]
    placed = spec.targets[0]
    seen = exr_corners(layers, truth, np.linalg.inv(placed.T_world_target))
    ok = np.isfinite(seen[:, 0])
    assert ok.sum() >= 15
    error = np.linalg.norm(seen[ok] - truth.corners_px[ok], axis=1)
    # 0.01 px: the bound; what is left is the bilinear cell's curvature (about 1e-3
    # px on this lens) and float32 positions (1e-7 m = 2e-5 px at 0.7 m)
    print("rs truth vs exr max px", error.max())
    assert error.max() < 0.01, error.max()
    # the global truth (every corner at t_frame) is off by the rows' motion: the test sees it
    global_uv, _ = spec.camera.project(
        (frame.T_cam_world @ np.c_[(placed.T_world_target @ np.c_[
            truth.object_points, np.ones(len(ok))].T).T[:, :3], np.ones(len(ok))].T).T[:, :3])
    assert np.linalg.norm(seen[ok] - global_uv[ok], axis=1).max() > 0.1


def test_the_exr_rows_are_at_their_rows_time(rolling):
    """Every hit reprojects to its own pixel centre through the pose at its row's time."""
    spec, frames, layers = rolling
    frame = frames[1]
    _, _, delay = timing_ns(frame.timing)
    height, width = spec.camera.height, spec.camera.width
    rows = np.arange(height)
    poses = np.linalg.inv(camera_poses(spec.views.spline, np.eye(4),
                                       frame.time_ns + rows * delay))
    position = np.stack([layers[f"position.{a}"] for a in "XYZ"], -1).astype(np.float64)
    cam = np.einsum("rij,rcj->rci", poses[:, :3, :3], position) + poses[:, None, :3, 3]
    hit = layers["distance"] > 0
    uv, ok = spec.camera.project(cam[hit])
    grid = np.stack(np.meshgrid(np.arange(width), rows), -1)[hit]
    # float32 positions (about 1e-7 m at 1 m: 1e-3 px at most near the rim's 0.05 m depth)
    assert np.abs(uv[ok] - grid[ok]).max() < 0.01
    t_frame = np.linalg.inv(camera_poses(spec.views.spline, np.eye(4),
                                         np.array([frame.time_ns]))[0])
    uv0, ok0 = spec.camera.project(position[hit] @ t_frame[:3, :3].T + t_frame[:3, 3])
    assert np.abs(uv0[ok0] - grid[ok0]).max() > 0.1  # one pose for all rows would not do


def test_a_default_timing_renders_as_before():
    """Writing the defaults (global, exposure 0, offset 0) changes no pixel of any layer."""
    from omnisynth.render.frame_renderer import FrameRenderer

    plain = parse_spec(moving_spec())
    explicit = parse_spec(moving_spec({"shutter": "global", "exposure": 0.0,
                                       "time_offset": 0.0}))
    a = FrameRenderer(plain).render(build_frames(plain)[0])
    b = FrameRenderer(explicit).render(build_frames(explicit)[0])
    assert all(np.array_equal(a[k], b[k]) for k in ("R", "G", "B", "distance", "position.X"))


def test_a_time_offset_renders_the_pose_at_the_shifted_time():
    from omnisynth.render.frame_renderer import FrameRenderer

    shifted = parse_spec(moving_spec({"time_offset": 0.02}))
    frame = build_frames(shifted)[1]
    assert frame.time_ns == frame.timestamp_ns + 20_000_000
    expected = camera_poses(shifted.views.spline, np.eye(4), np.array([frame.time_ns]))[0]
    assert np.allclose(frame.T_world_cam, expected, atol=1e-12)
    plain = parse_spec(copy.deepcopy(moving_spec()))
    layers = FrameRenderer(shifted).render(frame)
    unshifted = FrameRenderer(plain).render(build_frames(plain)[1])
    assert not np.array_equal(layers["distance"], unshifted["distance"])
