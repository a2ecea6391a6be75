"""The C2 pose spline (render/spline.py): analytic derivatives against central differences of
the pose, continuity across knots, integer-nanosecond times, least-squares fits to poses and
to waypoints, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.render.poses import look_at
from omnisynth.render.spec import read_toml
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import LookAt, Waypoint
from omnisynth.render.spline import (
    NS_PER_S,
    PoseSpline,
    fit_poses,
    fit_waypoints,
    pose_residuals,
    so3_exp,
    so3_log,
    waypoint_poses,
)
from tests.conftest import SCENES

START_NS = 1_700_000_000_000_000_000
"""A Unix time in ns (2023): float seconds there keep only ~0.2 us."""


def rich_spline(seconds: float = 31.0, knot_ns: int = 200_000_000,
                start_ns: int = START_NS) -> PoseSpline:
    """Control points on sums of sines, every axis moving and turning (speeds up to ~1.5 m/s,
    accelerations ~3 m/s^2, rates up to ~0.8 rad/s)."""
    n = round(seconds * NS_PER_S / knot_ns) + 3
    t = (np.arange(n) - 1) * knot_ns / NS_PER_S
    positions = np.stack([1.5 * np.sin(0.7 * t) + 0.3 * np.sin(2.3 * t),
                          np.cos(0.5 * t) + 0.2 * np.sin(3.1 * t),
                          0.4 * np.sin(1.3 * t + 0.5)], axis=1)
    rvecs = np.stack([0.6 * np.sin(0.5 * t) + 0.2 * np.sin(2.1 * t),
                      0.5 * np.sin(0.9 * t + 1.0),
                      1.2 * np.sin(0.3 * t + 2.0) + 0.1 * np.sin(2.7 * t)], axis=1)
    return PoseSpline(start_ns, knot_ns, positions, so3_exp(rvecs))


def inner_times(spline: PoseSpline, count: int, margin: float, seed: int = 0) -> np.ndarray:
    """``count`` random integer times, each at u in [margin, 1 - margin] of its segment (so a
    difference of up to margin x knot stays inside one segment)."""
    rng = np.random.default_rng(seed)
    segment = rng.integers(0, spline.segments_count, count)
    u = rng.uniform(margin, 1 - margin, count)
    return spline.start_ns + segment * spline.knot_ns + np.round(u * spline.knot_ns).astype(
        np.int64)


def second_order(difference, analytic: np.ndarray, h_ns: int) -> None:
    """``difference(h)`` approximates ``analytic`` to O(h^2) (central differences): halving h
    divides the largest error by 4 (accepted in [3.8, 4.2]; an error of first order, or a wrong
    formula's constant one, gives 2 or 1), and at h / 2 it is below 1e-6 of the quantity's
    scale (measured 7e-8 to 2.4e-7). Rounding, about 4 eps |x| / h^2 in a second difference
    (2e-9 m/s^2 at h / 2 = 1 ms for |x| ~ 2 m), is held to a few percent of those errors by
    the callers' h."""
    e1 = np.abs(difference(h_ns) - analytic).max()
    e2 = np.abs(difference(h_ns // 2) - analytic).max()
    scale = np.abs(analytic).max()
    assert 3.8 < e1 / e2 < 4.2, (e1, e2)
    assert e2 < 1e-6 * scale, (e2, scale)


def test_so3_exp_and_log_invert_each_other_from_tiny_angles_to_almost_pi():
    rng = np.random.default_rng(3)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([1e-12, 1e-6, 1e-4 * (1 - 1e-9), 0.5, 3.0, np.pi - 1e-6])
    r = axes * angles[:, None]
    rot = so3_exp(r)
    np.testing.assert_allclose(np.einsum("nki,nkj->nij", rot, rot), np.broadcast_to(
        np.eye(3), rot.shape), atol=1e-15)
    # relative to the angle: the Taylor branches keep every digit of tiny angles
    err = np.linalg.norm(so3_log(rot) - r, axis=1) / angles
    assert err[:5].max() < 1e-12
    assert err[5] < 1e-9  # near pi the axis's sign is ill-conditioned (1e-16 / sin(angle))


def test_velocity_and_acceleration_are_the_derivatives_of_the_position():
    spline = rich_spline()
    t = inner_times(spline, 300, margin=0.05)
    state = spline.evaluate(t)

    def velocity(h: int) -> np.ndarray:
        return (spline.poses(t + h)[:, :3, 3] - spline.poses(t - h)[:, :3, 3]) / (2 * h / 1e9)

    second_order(velocity, state.velocity, 1_000_000)
    # the position is a cubic within a segment: its second difference is exact but for
    # rounding, 4 eps |p| / h^2 = 4 * 2.2e-16 * 2 m / (1e-3 s)^2 = 1.8e-9 m/s^2
    h = 1_000_000
    p = [spline.poses(t + k * h)[:, :3, 3] for k in (-1, 0, 1)]
    np.testing.assert_allclose((p[0] - 2 * p[1] + p[2]) / (h / 1e9) ** 2, state.acceleration,
                               rtol=0, atol=2e-9)


def test_angular_velocity_and_acceleration_are_the_derivatives_of_the_rotation():
    spline = rich_spline()
    t = inner_times(spline, 300, margin=0.05)
    state = spline.evaluate(t)

    def rotations(times: np.ndarray) -> np.ndarray:
        return spline.poses(times)[:, :3, :3]

    def transpose(r: np.ndarray) -> np.ndarray:
        return np.transpose(r, (0, 2, 1))

    def omega_body(h: int) -> np.ndarray:  # Log(R(t-h)^T R(t+h)) / 2h
        return so3_log(transpose(rotations(t - h)) @ rotations(t + h)) / (2 * h / 1e9)

    def omega_world(h: int) -> np.ndarray:  # Log(R(t+h) R(t-h)^T) / 2h
        return so3_log(rotations(t + h) @ transpose(rotations(t - h))) / (2 * h / 1e9)

    def alpha_world(h: int) -> np.ndarray:  # world increments after minus before, / h^2
        r0 = rotations(t)
        return (so3_log(rotations(t + h) @ transpose(r0))
                - so3_log(r0 @ transpose(rotations(t - h)))) / (h / 1e9) ** 2

    def alpha_body(h: int) -> np.ndarray:  # body increments, carried to t's body frame
        r0 = rotations(t)
        after = so3_log(transpose(r0) @ rotations(t + h))
        before = so3_log(transpose(rotations(t - h)) @ r0)
        return (after - before) / (h / 1e9) ** 2

    second_order(omega_body, state.omega_body, 1_000_000)
    second_order(omega_world, state.omega_world, 1_000_000)
    second_order(alpha_world, state.alpha_world, 1_000_000)
    second_order(alpha_body, state.alpha_body, 1_000_000)
    np.testing.assert_allclose(np.einsum("mij,mj->mi", state.rotation, state.omega_body),
                               state.omega_world, atol=1e-15)


def test_pose_velocity_and_acceleration_are_continuous_across_knots():
    spline = rich_spline()
    inner = np.arange(1, spline.segments_count)  # knot k: end of segment k-1, start of k
    left = spline.evaluate_segments(inner - 1, np.ones(len(inner)))
    right = spline.evaluate_segments(inner, np.zeros(len(inner)))
    for name in ("rotation", "position", "velocity", "acceleration", "omega_body",
                 "omega_world", "alpha_body", "alpha_world"):
        a, b = getattr(left, name), getattr(right, name)
        scale = np.abs(a).max()
        assert np.abs(a - b).max() <= 1e-9 * scale, name
    # the limits are the same values the time interface gives at the knots
    at_knots = spline.evaluate(spline.start_ns + inner * spline.knot_ns)
    np.testing.assert_allclose(at_knots.acceleration, right.acceleration, rtol=0, atol=1e-12)
    # the jerk, though, jumps at the knots (the spline is C2, not C3): within a segment the
    # acceleration is linear, so one-sided differences give each side's jerk exactly
    h = 1_000_000
    knot = spline.start_ns + inner * spline.knot_ns
    a = [spline.evaluate(knot + k * h).acceleration for k in (-1, 0, 1)]
    jump = ((a[2] - a[1]) - (a[1] - a[0])) / (h / 1e9)
    assert np.abs(jump).max() > 0.1  # m/s^3 (measured ~1)


def test_evaluate_and_poses_agree():
    spline = rich_spline()
    t = inner_times(spline, 500, margin=0.0)
    state = spline.evaluate(t)
    poses = spline.poses(t)
    # quaternion recursion (evaluate) against matrix products (poses): rounding only
    np.testing.assert_allclose(state.rotation, poses[:, :3, :3], atol=1e-14)
    np.testing.assert_allclose(state.position, poses[:, :3, 3], atol=1e-14)
    np.testing.assert_allclose(state.poses(), poses, atol=1e-14)


def test_times_are_integer_nanoseconds_relative_to_the_start():
    late = rich_spline(seconds=2.0)
    early = rich_spline(seconds=2.0, start_ns=0)
    offsets = np.array([0, 1, 123_456_789, 1_999_999_999, 2_000_000_000])
    a, b = late.evaluate(late.start_ns + offsets), early.evaluate(offsets)
    for name in ("rotation", "position", "velocity", "acceleration", "omega_body",
                 "alpha_body"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert late.end_ns == START_NS + 2 * NS_PER_S
    with pytest.raises(SpecError, match="integer nanoseconds"):
        late.evaluate(np.array([1.7e18]))
    with pytest.raises(SpecError, match=r"must lie in \[1700000000000000000, "):
        late.evaluate([late.end_ns + 1])


def test_a_fit_to_the_splines_own_poses_gives_it_back():
    truth = rich_spline(seconds=6.0)
    stamps = np.arange(truth.start_ns, truth.end_ns + 1, 25_000_000)  # 40 Hz, 8 a knot
    fitted = fit_poses(stamps, truth.poses(stamps), truth.knot_ns)
    assert fitted.start_ns == truth.start_ns and fitted.end_ns == truth.end_ns
    # POSITION_SMOOTHING (1e-9 on second differences of ~0.1 m) moves the points by ~1e-9 m
    np.testing.assert_allclose(fitted.positions, truth.positions, rtol=0, atol=1e-7)
    rot_err = np.linalg.norm(so3_log(np.einsum("nki,nkj->nij", truth.rotations,
                                                fitted.rotations)), axis=1)
    assert rot_err.max() < 1e-10  # Gauss-Newton to convergence from nearby starts
    dp, dr = pose_residuals(fitted, stamps, truth.poses(stamps))
    assert dp.max() < 1e-7 and dr.max() < 1e-10


def room_waypoints() -> list[Waypoint]:
    """scenes/room_sequence.toml's waypoints (a 10 s loop, y down, up = -y by default)."""
    raw = read_toml(SCENES / "room_sequence.toml")["views"]["waypoints"]
    return [Waypoint(time=w["time"], view=LookAt(
        origin=np.array(w["origin"], dtype=float), target=np.array(w["target"], dtype=float),
        up=np.array(w.get("up", [0.0, -1.0, 0.0]), dtype=float))) for w in raw]


def test_a_fit_to_waypoints_passes_near_them_and_their_interpolation():
    waypoints = room_waypoints()
    spline = fit_waypoints(waypoints, 50_000_000)
    stamps = np.array([round(w.time * NS_PER_S) for w in waypoints])
    dp, dr = pose_residuals(spline, stamps, [look_at(w.view) for w in waypoints])
    # measured 2e-11 m and 4e-8 rad: the waypoints fall on knots here and the C1
    # interpolation's acceleration jumps are small; bounds with a margin of ~100
    assert dp.max() < 1e-6 and dr.max() < 1e-5
    dense_t, dense = waypoint_poses(waypoints, 10_000_000)
    dp, dr = pose_residuals(spline, dense_t, dense)
    # measured 0.067 mm and 0.0021 degrees between the waypoints (the C2 smoothing of the
    # interpolation's acceleration jumps at 50 ms knots); bounds with a margin of 3
    assert dp.max() < 2e-4 and np.degrees(dr.max()) < 0.0065


@pytest.mark.parametrize(("call", "message"), [
    (lambda: PoseSpline(0, 10, np.zeros((3, 3)), np.tile(np.eye(3), (3, 1, 1))),
     "spline.positions: must be (N, 3) with N >= 4 control points"),
    (lambda: PoseSpline(0, 0, np.zeros((4, 3)), np.tile(np.eye(3), (4, 1, 1))),
     "spline.knot_ns: must be an integer number of nanoseconds > 0, got 0"),
    (lambda: PoseSpline(0, 10, np.zeros((4, 3)), np.tile(2 * np.eye(3), (4, 1, 1))),
     "spline.rotations: must be rotation matrices"),
    (lambda: fit_poses([0], np.eye(4)[None], 10), "poses: at least 2 poses are needed"),
    (lambda: fit_poses([0, 5, 5], np.tile(np.eye(4), (3, 1, 1)), 10),
     "poses: timestamps must increase strictly; pose 2 at 5 ns follows 5 ns"),
    (lambda: fit_poses([0.0, 1.0], np.tile(np.eye(4), (2, 1, 1)), 10),
     "poses: timestamps must be a list of integer nanoseconds"),
    (lambda: fit_poses([0, 10], np.tile(np.eye(4), (2, 1, 1)), -1),
     "knot_ns: must be an integer number of nanoseconds > 0, got -1"),
    (lambda: fit_waypoints(room_waypoints()[:1], 10**8), "waypoints: at least 2 are needed"),
    (lambda: fit_waypoints(room_waypoints()[1::-1], 10**8),
     "waypoints[1].time: must be greater than waypoints[0].time = 1.25 s, got 0 s"),
])
def test_bad_inputs_name_the_field_and_the_range(call, message):
    with pytest.raises(SpecError) as err:
        call()
    assert str(err.value).startswith(message)
