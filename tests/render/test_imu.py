"""The IMU simulator (render/imu.py): the truth against differences of the IMU's own pose, a
noise-free IMU integrated back into its trajectory, Kalibr's discretisation of the noise,
seeds, timestamps and bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omnisynth.render.imu import (
    STANDARD_GRAVITY,
    ImuNoise,
    imu_kinematics,
    sample_times,
    simulate_imu,
)
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spline import PoseSpline, so3_exp, so3_log
from tests.render.test_spline import inner_times, rich_spline, second_order

G = np.array([0.0, 0.0, -STANDARD_GRAVITY])


def rig() -> np.ndarray:
    """T_body_imu: the IMU 23 cm from the body origin, turned about every axis."""
    t = np.eye(4)
    t[:3, :3] = so3_exp(np.array([0.3, -0.2, 0.5]))
    t[:3, 3] = [0.1, -0.05, 0.2]
    return t


def static_spline(seconds: float, rotation: np.ndarray) -> PoseSpline:
    """A body at rest at (1, 2, 3) m, turned by ``rotation``, for ``seconds`` (1 s knots)."""
    n = math.ceil(seconds) + 3
    return PoseSpline(0, 1_000_000_000, np.tile([1.0, 2.0, 3.0], (n, 1)),
                      np.tile(rotation, (n, 1, 1)))


def test_an_imu_at_rest_reads_minus_gravity_in_its_frame_and_no_rotation():
    body = so3_exp(np.array([0.4, 1.1, -0.3]))
    imu = simulate_imu(static_spline(2.0, body), 100.0, T_body_imu=rig())
    r_world_imu = body @ rig()[:3, :3]
    np.testing.assert_allclose(imu.accel_true, np.tile(-r_world_imu.T @ G, (len(imu.accel), 1)),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(imu.accel_true, axis=1), STANDARD_GRAVITY)
    assert np.abs(imu.gyro_true).max() < 1e-15
    # z up and level: +g along the IMU's z
    level = simulate_imu(static_spline(1.0, np.eye(3)), 10.0)
    np.testing.assert_allclose(level.accel_true, np.tile([0, 0, STANDARD_GRAVITY], (11, 1)))


def test_the_truth_is_the_derivative_of_the_imus_own_pose_lever_arm_included():
    spline = rich_spline(seconds=6.0)
    t = inner_times(spline, 200, margin=0.05)
    truth = imu_kinematics(spline, t, rig())

    def imu_pose(times: np.ndarray) -> np.ndarray:  # T_world_imu = T_world_body T_body_imu
        return spline.poses(times) @ rig()

    np.testing.assert_allclose(imu_pose(t)[:, :3, 3], truth.position, atol=1e-14)
    np.testing.assert_allclose(imu_pose(t)[:, :3, :3], truth.rotation, atol=1e-14)
    r_iw = np.transpose(truth.rotation, (0, 2, 1))

    def force(h: int) -> np.ndarray:  # R_world_imu^T (p_imu'' - g) by a second difference
        p = [imu_pose(t + k * h)[:, :3, 3] for k in (-1, 0, 1)]
        accel = (p[0] - 2 * p[1] + p[2]) / (h / 1e9) ** 2
        return np.einsum("mij,mj->mi", r_iw, accel - G)

    def omega(h: int) -> np.ndarray:  # Log(R(t-h)^T R(t+h)) / 2h in the IMU frame
        before = np.transpose(imu_pose(t - h)[:, :3, :3], (0, 2, 1))
        return so3_log(before @ imu_pose(t + h)[:, :3, :3]) / (2 * h / 1e9)

    def velocity(h: int) -> np.ndarray:
        return (imu_pose(t + h)[:, :3, 3] - imu_pose(t - h)[:, :3, 3]) / (2 * h / 1e9)

    second_order(force, truth.specific_force, 2_000_000)
    second_order(omega, truth.omega, 1_000_000)
    second_order(velocity, truth.velocity, 1_000_000)


def _dexp_inverse(theta: np.ndarray, w: np.ndarray) -> np.ndarray:
    """d(theta)/dt for R = R_k Exp(theta), dR/dt = R [w]x, to third order (enough for RK4):
    w + theta x w / 2 + theta x (theta x w) / 12."""
    c = np.cross(theta, w)
    return w + 0.5 * c + np.cross(theta, c) / 12.0


def integrate_rk4(gyro: np.ndarray, accel: np.ndarray, gyro_mid: np.ndarray,
                  accel_mid: np.ndarray, dt: float, rotation: np.ndarray,
                  velocity: np.ndarray, position: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_world_imu, v, p) after integrating dR/dt = R [w]x, dv/dt = R f + g, dp/dt = v over
    the samples, by Runge-Kutta-Munthe-Kaas of order 4 (RK4 in the exponential coordinates
    theta of R = R_k Exp(theta) at each step, with the samples at the step's ends and
    ``*_mid`` at its middle)."""
    r, v, p = rotation, velocity, position
    for k in range(len(gyro) - 1):
        w0, wm, w1 = gyro[k], gyro_mid[k], gyro[k + 1]
        f0, fm, f1 = accel[k], accel_mid[k], accel[k + 1]
        th1, a1, p1 = w0, r @ f0 + G, v
        th = 0.5 * dt * th1
        th2, a2, p2 = _dexp_inverse(th, wm), r @ so3_exp(th) @ fm + G, v + 0.5 * dt * a1
        th = 0.5 * dt * th2
        th3, a3, p3 = _dexp_inverse(th, wm), r @ so3_exp(th) @ fm + G, v + 0.5 * dt * a2
        th = dt * th3
        th4, a4, p4 = _dexp_inverse(th, w1), r @ so3_exp(th) @ f1 + G, v + dt * a3
        p = p + dt / 6 * (p1 + 2 * p2 + 2 * p3 + p4)
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        r = r @ so3_exp(dt / 6 * (th1 + 2 * th2 + 2 * th3 + th4))
    return r, v, p


def midpoints(x: np.ndarray) -> np.ndarray:
    """Values (K-1, 3) halfway between samples (K, 3): the cubic through the four nearest
    samples, (-x[k-1] + 9 x[k] + 9 x[k+1] - x[k+2]) / 16 (one-sided at the ends)."""
    m = np.empty((len(x) - 1, 3))
    m[1:-1] = (-x[:-3] + 9 * x[1:-2] + 9 * x[2:-1] - x[3:]) / 16
    m[0] = (5 * x[0] + 15 * x[1] - 5 * x[2] + x[3]) / 16
    m[-1] = (5 * x[-1] + 15 * x[-2] - 5 * x[-3] + x[-4]) / 16
    return m


def test_the_noise_free_imu_integrates_back_into_its_trajectory():
    spline = rich_spline(seconds=31.0)
    rate, seconds = 200.0, 30.0
    imu = simulate_imu(spline, rate, duration_s=seconds, T_body_imu=rig())
    assert np.ptp(imu.accel_true, axis=0).min() > 2.0  # every axis excited (m/s^2)
    assert np.ptp(imu.gyro_true, axis=0).min() > 0.5  # (rad/s)
    t = imu.timestamps_ns
    assert len(t) == 6001 and t[-1] - t[0] == 30 * 10**9
    start = imu_kinematics(spline, t[:1], rig())
    end = spline.poses(t[-1:])[0] @ rig()  # the truth from the pose alone

    def drift(result: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[float, float]:
        r, _, p = result
        return (float(np.linalg.norm(p - end[:3, 3])),
                float(np.degrees(np.linalg.norm(so3_log(end[:3, :3].T @ r)))))

    state = (start.rotation[0], start.velocity[0], start.position[0])
    # at the IMU's rate, midpoints interpolated from its own samples (cubic, O(dt^4)):
    # measured 0.41 mm and 5e-9 degrees over 30 s, the interpolation across the knots'
    # jerk jumps being the limit; targets 1 mm and 0.01 degrees
    p_err, r_err = drift(integrate_rk4(imu.gyro, imu.accel, midpoints(imu.gyro),
                                       midpoints(imu.accel), 1 / rate, *state))
    assert p_err < 1e-3 and r_err < 0.01, (p_err, r_err)
    # an IMU at twice the rate gives the midpoints exactly: RK4's O(dt^4) alone remains,
    # measured 8e-9 m and 3e-10 degrees (bounds 100 times those)
    fine = simulate_imu(spline, 2 * rate, duration_s=seconds, T_body_imu=rig())
    p_err, r_err = drift(integrate_rk4(fine.gyro[::2], fine.accel[::2], fine.gyro[1::2],
                                       fine.accel[1::2], 1 / rate, *state))
    assert p_err < 1e-6 and r_err < 3e-8, (p_err, r_err)


NOISE = ImuNoise(accelerometer_noise_density=2.0e-3, accelerometer_random_walk=3.0e-3,
                 gyroscope_noise_density=1.7e-4, gyroscope_random_walk=1.9e-5)
"""EuRoC's ADIS16448 in Kalibr's imu.yaml (the values Kalibr's own example uses)."""


def test_noise_is_discretised_as_kalibr_does():
    rate = 200.0
    dt = 1 / rate
    spline = static_spline(600.0, np.eye(3))
    imu = simulate_imu(spline, rate, noise=NOISE, accel_bias0=[0.1, -0.2, 0.3],
                       gyro_bias0=[0.01, 0.0, -0.01], seed=7)
    k = len(imu.timestamps_ns)
    assert k == 120_001
    np.testing.assert_array_equal(imu.accel_bias[0], [0.1, -0.2, 0.3])
    np.testing.assert_array_equal(imu.gyro_bias[0], [0.01, 0.0, -0.01])
    # a sample standard deviation of n normal draws has relative standard error 1/sqrt(2n):
    # 0.12 % for the 360003 white draws, 1 % allowed (8 standard errors)
    for measured, truth, bias, density in (
            (imu.accel, imu.accel_true, imu.accel_bias, NOISE.accelerometer_noise_density),
            (imu.gyro, imu.gyro_true, imu.gyro_bias, NOISE.gyroscope_noise_density)):
        white = measured - truth - bias
        assert abs(white.std() / (density / math.sqrt(dt)) - 1) < 0.01
        # independent from one sample to the next: lag-1 correlation within 5 / sqrt(3n)
        lag = np.mean(white[1:] * white[:-1]) / white.var()
        assert abs(lag) < 5 / math.sqrt(white.size)
    for bias, walk in ((imu.accel_bias, NOISE.accelerometer_random_walk),
                       (imu.gyro_bias, NOISE.gyroscope_random_walk)):
        steps = np.diff(bias, axis=0)
        assert abs(steps.std() / (walk * math.sqrt(dt)) - 1) < 0.01


def test_the_seed_decides_the_noise_and_no_noise_is_the_truth():
    spline = rich_spline(seconds=2.0)
    a = simulate_imu(spline, 100.0, noise=NOISE, seed=3)
    b = simulate_imu(spline, 100.0, noise=NOISE, seed=3)
    c = simulate_imu(spline, 100.0, noise=NOISE, seed=4)
    np.testing.assert_array_equal(a.accel, b.accel)
    np.testing.assert_array_equal(a.gyro_bias, b.gyro_bias)
    assert np.abs(a.accel - c.accel).min() > 0
    clean = simulate_imu(spline, 100.0)
    np.testing.assert_array_equal(clean.accel, clean.accel_true)
    np.testing.assert_array_equal(clean.gyro, clean.gyro_true)
    np.testing.assert_array_equal(clean.accel_true, a.accel_true)


def test_stamps_follow_the_frames_rounding_rule():
    spline = rich_spline(seconds=2.0)
    t = sample_times(spline, 30.0)
    expected = [spline.start_ns + round(k * 1e9 / 30.0) for k in range(61)]
    assert t.tolist() == expected  # render/trajectory.py's frame stamps
    assert sample_times(spline, 200.0, 1.0).tolist() == [
        spline.start_ns + 5_000_000 * k for k in range(201)]


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(rate_hz=0.0), "imu.rate_hz: must be a number in (0, 1e+06] Hz, got 0.0"),
    (dict(rate_hz=-200.0), "imu.rate_hz: must be a number in (0, 1e+06] Hz"),
    (dict(rate_hz=float("nan")), "imu.rate_hz: must be a number in (0, 1e+06] Hz"),
    (dict(duration_s=3.0), "imu.duration_s: must be a number in (0, 2] s (the spline's length)"),
    (dict(duration_s=0.0), "imu.duration_s: must be a number in (0, 2] s"),
    (dict(accel_bias0=[0.0, 0.0]), "imu.accel_bias0: must be 3 finite numbers"),
    (dict(gyro_bias0=[0.0, np.inf, 0.0]), "imu.gyro_bias0: must be 3 finite numbers"),
    (dict(seed=-1), "imu.seed: must be an integer >= 0, got -1"),
    (dict(T_body_imu=2 * np.eye(4)), "imu.T_body_imu: must be rigid"),
    (dict(gravity=[0.0, 9.8]), "imu.gravity: must be 3 finite numbers"),
])
def test_bad_inputs_name_the_field_and_the_range(kwargs, message):
    args = dict(rate_hz=200.0) | kwargs
    with pytest.raises(SpecError) as err:
        simulate_imu(rich_spline(seconds=2.0), **args)
    assert str(err.value).startswith(message)


@pytest.mark.parametrize("name", ["accelerometer_noise_density", "accelerometer_random_walk",
                                  "gyroscope_noise_density", "gyroscope_random_walk"])
def test_negative_noise_is_refused_by_name(name):
    with pytest.raises(SpecError) as err:
        ImuNoise(**{name: -1e-3})
    assert str(err.value).startswith(f"imu.{name}: must be a number in [0, 1000]")
