"""Allan deviation of the simulated IMU at rest: are Kalibr's four noise parameters recovered?

A static IMU (render/imu.py along a constant render/spline.py pose, z up, level) is simulated
for ``--hours`` (default 2) at ``--rate`` Hz (default 200) with EuRoC's ADIS16448 values from
Kalibr's imu.yaml (``--scale`` multiplies all four). For each axis of the accelerometer and the
gyroscope the overlapping Allan variance is computed from the integrated signal theta (cumulative
sum times dt):

    AVAR(tau = m dt) = sum_k (theta[k+2m] - 2 theta[k+m] + theta[k])^2 / (2 tau^2 (K - 2m))

at about 10 cluster sizes m a decade, tau up to a tenth of the record. Two readings follow:

- **fit** (the two-term model that imu_utils fits, its other terms being absent here):
  AVAR(tau) = N^2 / tau + K^2 tau / 3 by weighted linear least squares in (N^2, K^2), each
  point weighted by its relative uncertainty ~ sqrt(m / samples). The model's asymptotes are
  the slope -1/2 line, which is N at tau = 1 s (the noise density), and the slope +1/2 line,
  which is K at tau = 3 s (the random walk).
- **slope points** (allan_variance_ros's reading, after MathWorks' "Inertial Sensor Noise
  Analysis Using Allan Variance"): the line of slope -1/2 through the point where the log-log
  slope is closest to -1/2 (tau < 1 s), read at tau = 1 s; the line of slope +1/2 through the
  point where it is closest to +1/2, read at tau = 3 s. One point each, so noisier.

Printed: set and recovered values with relative errors (targets: density within 5 %, random
walk within 15 %), the simulation's time, and a log-log plot of the deviations with the fitted
lines saved to ``--plot`` (default /tmp/allan.png). Not a test: run it by hand,
``.venv/bin/python bench/imu_allan.py [--hours 2] [--rate 200] [--seed 0] [--plot PATH]``.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from omnisynth.core.reporting import pyplot, save_figure
from omnisynth.render.imu import ImuNoise, simulate_imu
from omnisynth.render.spline import PoseSpline

EUROC = ImuNoise(accelerometer_noise_density=2.0e-3, accelerometer_random_walk=3.0e-3,
                 gyroscope_noise_density=1.6968e-4, gyroscope_random_walk=1.9393e-5)
"""EuRoC's ADIS16448 as Kalibr's imu.yaml gives it (m/s^2/sqrt(Hz), m/s^3/sqrt(Hz),
rad/s/sqrt(Hz), rad/s^2/sqrt(Hz))."""


def allan_deviation(y: np.ndarray, dt: float, per_decade: int = 10
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau s, overlapping Allan deviation, cluster sizes m) of samples y (K,) at dt, for m
    log-spaced from 1 to K / 10 (formula in the module); the mean is removed first (it
    cancels in the differences and only costs digits in theta)."""
    k = len(y)
    theta = np.concatenate([[0.0], np.cumsum(y - y.mean()) * dt])
    top = max(1, k // 10)
    m = np.unique(np.round(np.logspace(0, math.log10(top), per_decade * int(
        math.ceil(math.log10(top))) + 1)).astype(np.int64))
    avar = np.empty(len(m))
    for j, mm in enumerate(m):
        d = theta[2 * mm:] - 2 * theta[mm:-mm] + theta[:-2 * mm]
        tau = mm * dt
        avar[j] = np.dot(d, d) / (2 * tau * tau * len(d))
    return m * dt, np.sqrt(avar), m


def fit_two_terms(tau: np.ndarray, adev: np.ndarray, m: np.ndarray, samples: int
                  ) -> tuple[float, float]:
    """(N, K) of AVAR = N^2 / tau + K^2 tau / 3, weighted least squares (module)."""
    avar = adev * adev
    sigma = avar * np.sqrt(m / samples)
    design = np.stack([1 / tau, tau / 3], axis=1) / sigma[:, None]
    coef, *_ = np.linalg.lstsq(design, avar / sigma, rcond=None)
    return math.sqrt(max(coef[0], 0.0)), math.sqrt(max(coef[1], 0.0))


def slope_points(tau: np.ndarray, adev: np.ndarray) -> tuple[float, float]:
    """(N, K) by allan_variance_ros's one-point lines (module)."""
    lt, la = np.log10(tau), np.log10(adev)
    slope = np.diff(la) / np.diff(lt)
    mid_t, mid_a = (lt[1:] + lt[:-1]) / 2, (la[1:] + la[:-1]) / 2
    white = np.flatnonzero(mid_t < 0)
    i = white[np.argmin(np.abs(slope[white] + 0.5))]
    n = 10 ** (mid_a[i] + 0.5 * mid_t[i])  # slope -1/2 line at tau = 1: log tau = 0
    j = int(np.argmin(np.abs(slope - 0.5)))
    k = 10 ** (mid_a[j] - 0.5 * mid_t[j] + 0.5 * math.log10(3.0))
    return float(n), float(k)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument("--rate", type=float, default=200.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--plot", type=Path, default=Path("/tmp/allan.png"))
    args = parser.parse_args()

    seconds = args.hours * 3600
    n = math.ceil(seconds) + 3
    spline = PoseSpline(0, 1_000_000_000, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)))
    noise = ImuNoise(**{name: args.scale * getattr(EUROC, name) for name in (
        "accelerometer_noise_density", "accelerometer_random_walk", "gyroscope_noise_density",
        "gyroscope_random_walk")})
    start = time.perf_counter()
    imu = simulate_imu(spline, args.rate, duration_s=seconds, noise=noise, seed=args.seed)
    elapsed = time.perf_counter() - start
    samples = len(imu.timestamps_ns)
    print(f"{samples} samples ({args.hours:g} h at {args.rate:g} Hz, seed {args.seed}) "
          f"simulated in {elapsed:.2f} s")
    dt = 1 / args.rate
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    print("| sensor | axis | density set | fit | err | slope pt | err | random walk set | fit "
          "| err | slope pt | err |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    worst = {"density": 0.0, "walk": 0.0}
    for ax, (sensor, data, density, walk, unit) in zip(axes, (
            ("accel", imu.accel, noise.accelerometer_noise_density,
             noise.accelerometer_random_walk, "m/s^2"),
            ("gyro", imu.gyro, noise.gyroscope_noise_density, noise.gyroscope_random_walk,
             "rad/s")), strict=True):
        for axis, name in enumerate("xyz"):
            tau, adev, m = allan_deviation(data[:, axis], dt)
            n_fit, k_fit = fit_two_terms(tau, adev, m, samples)
            n_pt, k_pt = slope_points(tau, adev)
            errs = [n_fit / density - 1, n_pt / density - 1, k_fit / walk - 1, k_pt / walk - 1]
            worst["density"] = max(worst["density"], abs(errs[0]))
            worst["walk"] = max(worst["walk"], abs(errs[2]))
            print(f"| {sensor} | {name} | {density:.4g} | {n_fit:.4g} | {errs[0]:+.1%} | "
                  f"{n_pt:.4g} | {errs[1]:+.1%} | {walk:.4g} | {k_fit:.4g} | {errs[2]:+.1%} | "
                  f"{k_pt:.4g} | {errs[3]:+.1%} |")
            ax.loglog(tau, adev, label=f"{name}", lw=1)
            if axis == 0:
                ax.loglog(tau, density / np.sqrt(tau), "k--", lw=0.8, label="set N / sqrt(tau)")
                ax.loglog(tau, walk * np.sqrt(tau / 3), "k:", lw=0.8,
                          label="set K sqrt(tau / 3)")
                ax.loglog(tau, np.sqrt(n_fit**2 / tau + k_fit**2 * tau / 3), color="0.5",
                          lw=0.8, label="fit (x)")
        ax.set_xlabel("tau (s)")
        ax.set_ylabel(f"Allan deviation ({unit})")
        ax.set_title(f"{sensor}: N at tau = 1 s, K at tau = 3 s")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, args.plot)
    print(f"worst fit errors: density {worst['density']:.1%} (target 5 %), random walk "
          f"{worst['walk']:.1%} (target 15 %); plot: {args.plot}")


if __name__ == "__main__":
    main()
