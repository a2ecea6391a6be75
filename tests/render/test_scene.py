"""render/scene.py's time: a frame's pose table (what the sensor interpolates) against the
trajectory's spline, and the rolling-shutter truth's fixed point."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.render.scene import (
    build_frames,
    camera_poses,
    pose_table,
    pose_table_times,
    table_poses,
    timing_ns,
)
from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_types import CameraTiming
from tests.render.test_frame_renderer import moving_spec


def rim_pixel_error(spec, exact: np.ndarray, interpolated: np.ndarray, depth: float = 0.3
                    ) -> float:
    """Largest pixel distance, over the image circle's outermost valid pixels, between a
    point at ``depth`` m on each pixel's ray seen by the exact pose and by the interpolated
    one (both (M, 4, 4) T_world_cam, one a time), the worst of the M times."""
    camera = spec.camera
    grid = np.stack(np.meshgrid(np.arange(camera.width), np.arange(camera.height)), -1)
    rays, ok = camera.unproject(grid.reshape(-1, 2).astype(float))
    angle = np.arccos(np.clip(rays[:, 2], -1, 1))
    rim = ok & (angle >= np.quantile(angle[ok], 0.95))
    points = rays[rim] * depth
    worst = 0.0
    for a, b in zip(exact, interpolated, strict=True):
        world = points @ a[:3, :3].T + a[:3, 3]
        inv = np.linalg.inv(b)
        uv, good = camera.project(world @ inv[:3, :3].T + inv[:3, 3])
        worst = max(worst, float(np.abs(uv[good] - grid.reshape(-1, 2)[rim][good]).max()))
    return worst


@pytest.mark.parametrize("timing", [
    CameraTiming(exposure=0.01),
    CameraTiming(exposure=0.002, shutter="rolling", line_delay=3e-5),
])
def test_the_pose_table_interpolates_the_spline_to_1e_4_px_at_the_rim(timing):
    spec = parse_spec(moving_spec())
    spline = spec.views.spline
    stamp = 100_000_000
    table = pose_table(spline, np.eye(4), timing, spec.camera.height, stamp)
    first, step, count = pose_table_times(timing, spec.camera.height, stamp)
    rng = np.random.default_rng(1)
    t = rng.integers(first, first + (count - 1) * step, 200)
    interpolated = table_poses(table, (t - first) / step)
    exact = camera_poses(spline, np.eye(4), t)
    error = rim_pixel_error(spec, exact, interpolated)
    print(f"pose table step {step} ns: rim error {error:.2e} px")
    assert error < 1e-4  # the bound; the lerp/nlerp error is O(step^2)
    # a table 20 times coarser is worse, so the measure can see an interpolation error
    coarse = pose_table(spline, np.eye(4), CameraTiming(exposure=0.02), spec.camera.height,
                        stamp)
    coarse = type(coarse)(coarse.first_ns, coarse.step_ns * 20, coarse.positions[::20],
                          coarse.quaternions[::20], 0.0, 0.0)
    t = rng.integers(coarse.first_ns, coarse.first_ns + coarse.step_ns * 9, 50)
    assert rim_pixel_error(spec, camera_poses(spline, np.eye(4), t),
                           table_poses(coarse, (t - coarse.first_ns) / coarse.step_ns)) > error


def test_rows_of_an_instant_rolling_shutter_are_table_samples():
    spec = parse_spec(moving_spec())
    timing = CameraTiming(shutter="rolling", line_delay=4e-5)
    table = pose_table(spec.views.spline, np.eye(4), timing, spec.camera.height, 50_000_000)
    assert table.row_step == 1.0 and table.exposure_steps == 0.0
    rows = np.arange(spec.camera.height)
    exact = camera_poses(spec.views.spline, np.eye(4), 50_000_000 + rows * 40_000)
    assert np.abs(table_poses(table, rows.astype(float)) - exact).max() < 1e-12


def test_the_rolling_truth_is_the_fixed_point_and_carries_each_corners_time():
    spec = parse_spec(moving_spec({"shutter": "rolling", "line_delay": 1e-4}))
    frame = build_frames(spec)[1]
    truth = frame.targets[0]
    ok = truth.corners_valid
    assert ok.sum() >= 15
    _, _, delay = timing_ns(frame.timing)
    v = truth.corners_px[ok, 1]
    assert np.allclose(truth.corner_times_ns[ok], v * delay)
    t = frame.time_ns + np.round(v * delay).astype(np.int64)
    poses = np.linalg.inv(camera_poses(spec.views.spline, np.eye(4), t))
    world = (spec.targets[0].T_world_target[:3, :3] @ truth.object_points[ok].T).T \
        + spec.targets[0].T_world_target[:3, 3]
    cam = np.einsum("nij,nj->ni", poses[:, :3, :3], world) + poses[:, :3, 3]
    uv, _ = spec.camera.project(cam)
    assert np.abs(uv - truth.corners_px[ok]).max() < 1e-5  # the fixed point's residual
    assert np.isnan(truth.corner_times_ns[~ok]).all()
    assert build_frames(parse_spec(moving_spec()))[1].targets[0].corner_times_ns is None
