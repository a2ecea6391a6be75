"""Allan deviation of the simulated IMU at rest: are Kalibr's four noise parameters recovered?

A static IMU (render/imu.py along a constant render/spline.py pose, z up, level) is simulated
for ``--hours`` (default 2) at ``--rate`` Hz (default 200) with EuRoC's ADIS16448 values from
Kalibr's imu.yaml (``--scale`` multiplies all four), for ``--seeds`` seeds from ``--seed``
(default 0, one seed). For each axis of the accelerometer and the gyroscope the overlapping
Allan variance is computed from the integrated signal theta (cumulative sum times dt; K
samples, so K + 1 phase points):

    AVAR(tau = m dt) = sum_k (theta[k+2m] - 2 theta[k+m] + theta[k])^2 / (2 tau^2 (K + 1 - 2m))

at about 10 cluster sizes m a decade, tau up to a tenth of the record. Readings, side by side:

- **EDF fit** (the reading the targets are judged on): the Allan variance model of IEEE Std
  952-1997 (annex C) AVAR(tau) = N^2 / tau + K^2 tau / 3 (+ 2 ln 2 / pi B^2 with
  ``--bias-instability``, absent from this simulation) fitted over every tau by weighted
  linear least squares, each point weighted by the inverse of its own sampling variance
  var(AVAR(tau)) = 2 AVAR(tau)^2 / edf(tau). edf is the overlapping Allan variance's
  equivalent degrees of freedom (Howe, Allan & Barnes 1981; NIST SP 1065 table 5) for white
  FM (white rate noise N: AVAR ~ 1 / tau) and random-walk FM (bias random walk K: AVAR ~ tau),
  mixed by the two terms' shares of the model (:func:`mixed_edf`). The weights come from the
  *model*, iterated to convergence, not from the noisy estimate itself: a point that
  fluctuates low would otherwise weigh more and pull the fit down.
- **old fit** (this bench's reading before): the same two-term fit weighted once by the
  estimate itself, var ~ (AVAR sqrt(m / K))^2 (shown so the two can be compared).
- **slope points** (allan_variance_ros's reading, after MathWorks' "Inertial Sensor Noise
  Analysis Using Allan Variance"): the line of slope -1/2 through the point where the log-log
  slope is closest to -1/2 (tau < 1 s), read at tau = 1 s; the line of slope +1/2 through the
  point where it is closest to +1/2, read at tau = 3 s. One point each, so noisier.
- **Whittle** (not an Allan reading: a reference for what the record itself holds): the
  maximum of the Whittle likelihood of the first differences d[k] = y[k] - y[k-1] (tapered at
  the ends), whose spectrum is exactly S(w) = K^2 dt + 2 (N^2 / dt) (1 - cos w) (the random
  walk's step plus differenced white noise). The same likelihood's Fisher information at the
  set values gives the Cramer-Rao 1-sigma of K and N for this record length (printed as
  "CRLB"): no unbiased estimator from this record does better on average, so an Allan
  reading's spread can be judged against it (for the gyroscope's K it is about
  sqrt(2 / (pi T f_c)), f_c = K / (2 pi N): 5 % at 2 h, 2.5 % at 8 h).

Printed: per seed a row per sensor with each reading's worst relative error over the three
axes (targets: density within 5 %, random walk within 15 %), then each method's RMS error
over all seeds and axes against the CRLB, the number of independent clusters T / tau at the
taus where K is read (the slope point's tau, and the crossover sqrt(3) N / K above which the
random walk dominates), and a log-log plot of the first seed's deviations with the fit saved
to ``--plot`` (default /tmp/allan.png). Not a test: run it by hand,
``.venv/bin/python bench/imu_allan.py [--hours 2] [--rate 200] [--seed 0] [--seeds 1]
[--bias-instability] [--plot PATH]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from omnisynth.core.reporting import pyplot, save_figure
from omnisynth.render.imu import ImuNoise, simulate_imu
from omnisynth.render.spline import PoseSpline

EUROC = ImuNoise(accelerometer_noise_density=2.0e-3, accelerometer_random_walk=3.0e-3,
                 gyroscope_noise_density=1.6968e-4, gyroscope_random_walk=1.9393e-5)
"""EuRoC's ADIS16448 as Kalibr's imu.yaml gives it (m/s^2/sqrt(Hz), m/s^3/sqrt(Hz),
rad/s/sqrt(Hz), rad/s^2/sqrt(Hz))."""

BIAS_INSTABILITY = 2 * math.log(2) / math.pi
"""AVAR of a bias instability B is (2 ln 2 / pi) B^2, flat in tau (IEEE Std 952, C.1.3)."""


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


def edf_white_fm(m: np.ndarray, points: int) -> np.ndarray:
    """Equivalent degrees of freedom of the overlapping AVAR at cluster size m for white FM
    (white rate noise), ``points`` phase points (samples + 1): NIST SP 1065 table 5,
    [3 (P - 1) / (2 m) - 2 (P - 2) / P] 4 m^2 / (4 m^2 + 5)."""
    p = float(points)
    m = m.astype(np.float64)
    return (3 * (p - 1) / (2 * m) - 2 * (p - 2) / p) * 4 * m * m / (4 * m * m + 5)


def edf_random_walk_fm(m: np.ndarray, points: int) -> np.ndarray:
    """The same for random-walk FM (a bias random walk): (P - 2) / m ((P - 1)^2 - 3 m (P - 1)
    + 4 m^2) / (P - 3)^2 (NIST SP 1065 table 5)."""
    p = float(points)
    m = m.astype(np.float64)
    return (p - 2) / m * ((p - 1) ** 2 - 3 * m * (p - 1) + 4 * m * m) / (p - 3) ** 2


def mixed_edf(m: np.ndarray, points: int, white: np.ndarray, walk: np.ndarray) -> np.ndarray:
    """edf of an AVAR made of a white-FM part ``white`` (N^2 / tau) and a random-walk part
    ``walk`` (K^2 tau / 3) of independent processes: the estimate is A_W + A_R + 2 C (C the
    cross term), var = 2 A_W^2 / e_W + 2 A_R^2 / e_R + 4 var(C), with var(C) taken as
    A_W A_R / sqrt(e_W e_R) (the geometric mean of the two, an approximation: exact when the
    two edfs agree); returned as the edf with var = 2 (A_W + A_R)^2 / edf."""
    e_w, e_r = edf_white_fm(m, points), edf_random_walk_fm(m, points)
    var = (white * white / e_w + walk * walk / e_r + 2 * white * walk / np.sqrt(e_w * e_r))
    return (white + walk) ** 2 / var


def fit_edf(tau: np.ndarray, adev: np.ndarray, m: np.ndarray, points: int,
            bias_instability: bool = False, iterations: int = 50
            ) -> tuple[float, float, float]:
    """(N, K, B) of AVAR = N^2 / tau + K^2 tau / 3 (+ 2 ln 2 / pi B^2) by weighted linear
    least squares in (N^2, K^2[, B^2]), weights 1 / var(AVAR(tau)) = edf / (2 model^2) with
    the model's own current values (:func:`mixed_edf`), started from the estimate's and
    iterated until the coefficients change by less than 1e-12 relative; a negative
    coefficient is set to 0 and the others refitted (B is 0 without ``bias_instability``)."""
    avar = adev * adev
    columns = [1 / tau, tau / 3] + ([np.full_like(tau, BIAS_INSTABILITY)]
                                     if bias_instability else [])
    design = np.stack(columns, axis=1)
    sigma = avar * np.sqrt(2 / edf_white_fm(m, points))  # start: the estimate's own scale
    coef = np.zeros(design.shape[1])
    for _ in range(iterations):
        keep = np.ones(design.shape[1], bool)
        while True:
            a = design[:, keep] / sigma[:, None]
            sol, *_ = np.linalg.lstsq(a, avar / sigma, rcond=None)
            if (sol >= 0).all() or keep.sum() == 1:
                break
            keep[np.flatnonzero(keep)[np.argmin(sol)]] = False
        new = np.zeros(design.shape[1])
        new[keep] = np.maximum(sol, 0.0)
        white, walk = new[0] / tau, new[1] * tau / 3
        flat = new[2] * BIAS_INSTABILITY if bias_instability else 0.0
        model = white + walk + flat
        # the flat term counted with the random walk's edf (flicker FM's lies between them)
        sigma = model * np.sqrt(2 / mixed_edf(m, points, white, walk + flat))
        done = np.allclose(new, coef, rtol=1e-12, atol=0.0)
        coef = new
        if done:
            break
    b = math.sqrt(coef[2]) if bias_instability else 0.0
    return math.sqrt(coef[0]), math.sqrt(coef[1]), b


def fit_two_terms(tau: np.ndarray, adev: np.ndarray, m: np.ndarray, samples: int
                  ) -> tuple[float, float]:
    """(N, K) of AVAR = N^2 / tau + K^2 tau / 3, weighted least squares with each point's
    sigma = AVAR sqrt(m / samples) from the estimate itself, once (the old reading)."""
    avar = adev * adev
    sigma = avar * np.sqrt(m / samples)
    design = np.stack([1 / tau, tau / 3], axis=1) / sigma[:, None]
    coef, *_ = np.linalg.lstsq(design, avar / sigma, rcond=None)
    return math.sqrt(max(coef[0], 0.0)), math.sqrt(max(coef[1], 0.0))


def slope_points(tau: np.ndarray, adev: np.ndarray) -> tuple[float, float, float]:
    """(N, K, tau s at which K's line is anchored) by allan_variance_ros's one-point lines
    (module)."""
    lt, la = np.log10(tau), np.log10(adev)
    slope = np.diff(la) / np.diff(lt)
    mid_t, mid_a = (lt[1:] + lt[:-1]) / 2, (la[1:] + la[:-1]) / 2
    white = np.flatnonzero(mid_t < 0)
    i = white[np.argmin(np.abs(slope[white] + 0.5))]
    n = 10 ** (mid_a[i] + 0.5 * mid_t[i])  # slope -1/2 line at tau = 1: log tau = 0
    j = int(np.argmin(np.abs(slope - 0.5)))
    k = 10 ** (mid_a[j] - 0.5 * mid_t[j] + 0.5 * math.log10(3.0))
    return float(n), float(k), float(10 ** mid_t[j])


def taper(n: int, share: float = 0.1) -> np.ndarray:
    """A split cosine bell: 1 in the middle, a half cosine over ``share`` of n at each end
    (without it the differenced white noise's two end terms, variance 2 N^2 / dt / n, leak
    into the lowest ordinates, which hold the random walk, and swamp it there)."""
    h = np.ones(n)
    m = max(1, int(share * n))
    ramp = 0.5 * (1 - np.cos(np.pi * (np.arange(m) + 0.5) / m))
    h[:m], h[n - m:] = ramp, ramp[::-1]
    return h


def difference_spectrum(n: int, dt: float, density: float, walk: float
                        ) -> tuple[np.ndarray, float, float]:
    """(c_j, q, r) of the first differences' spectrum S_j = q + r c_j at w_j = 2 pi j / n,
    0 < j < n / 2: c_j = 4 sin^2(w_j / 2) = 2 (1 - cos w_j), q = K^2 dt (the random walk's
    step), r = N^2 / dt (the white noise's variance)."""
    j = np.arange(1, (n - 1) // 2 + 1)
    return 4 * np.sin(np.pi * j / n) ** 2, walk * walk * dt, density * density / dt


def whittle(y: np.ndarray, dt: float) -> tuple[float, float]:
    """(N, K) maximising the Whittle likelihood of d = diff(y) (tapered, :func:`taper`):
    periodogram I_j = |FFT(h d)_j|^2 / sum h^2, spectrum S_j = q + r c_j
    (:func:`difference_spectrum`); minimise sum log S_j + I_j / S_j by Fisher scoring in (log
    q, log r): gradient sum g_j (1 - I_j / S_j), information sum g_j g_j^T, g_j = (q, r c_j) /
    S_j."""
    d = np.diff(y)
    n = len(d)
    h = taper(n)
    spectrum = np.fft.rfft(h * (d - d.mean()))
    c, _, _ = difference_spectrum(n, dt, 0.0, 0.0)
    periodogram = np.abs(spectrum[1:len(c) + 1]) ** 2 / np.dot(h, h)
    r = float(np.mean(periodogram[c > 3.5]) / 4)  # start: r from the high frequencies
    low = c < c[min(len(c) - 1, 50)]
    q = max(float(np.mean(periodogram[low])), 1e-9 * r)
    x = np.log([q, r])
    for _ in range(200):
        q, r = np.exp(x)
        s = q + r * c
        g = np.stack([q / s, r * c / s])
        step = np.linalg.solve(g @ g.T, (g * (1 - periodogram / s)).sum(axis=1))
        x = x - np.clip(step, -1.0, 1.0)  # at most a factor e a step
        if np.abs(step).max() < 1e-10:
            break
    q, r = np.exp(x)
    return math.sqrt(r * dt), math.sqrt(q / dt)


def cramer_rao(n: int, dt: float, density: float, walk: float) -> tuple[float, float]:
    """Relative 1-sigma bounds (N, K) of any unbiased estimator from n samples with the set
    values, from the Whittle (asymptotic) Fisher information F = sum_j g_j g_j^T of
    :func:`whittle` at the set q, r: sigma(log K) = sqrt((F^-1)_qq) / 2 (K = sqrt(q / dt)),
    sigma(log N) = sqrt((F^-1)_rr) / 2."""
    c, q, r = difference_spectrum(n - 1, dt, density, walk)
    s = q + r * c
    g = np.stack([q / s, r * c / s])
    cov = np.linalg.inv(g @ g.T)
    return math.sqrt(cov[1, 1]) / 2, math.sqrt(cov[0, 0]) / 2


SENSORS = ("accel", "gyro")


def analyse(imu: object, noise: ImuNoise, dt: float, bias_instability: bool
            ) -> dict[str, list[dict[str, float]]]:
    """Per sensor, per axis: each reading's N and K relative errors, the slope point's tau,
    the CRLB sigmas (module)."""
    out: dict[str, list[dict[str, float]]] = {}
    for sensor, data, density, walk in (
            ("accel", imu.accel, noise.accelerometer_noise_density,
             noise.accelerometer_random_walk),
            ("gyro", imu.gyro, noise.gyroscope_noise_density, noise.gyroscope_random_walk)):
        rows = []
        for axis in range(3):
            y = data[:, axis]
            tau, adev, m = allan_deviation(y, dt)
            n_edf, k_edf, b_edf = fit_edf(tau, adev, m, len(y) + 1, bias_instability)
            n_old, k_old = fit_two_terms(tau, adev, m, len(y))
            n_pt, k_pt, tau_pt = slope_points(tau, adev)
            n_w, k_w = whittle(y, dt)
            sn, sk = cramer_rao(len(y), dt, density, walk)
            rows.append({"N_edf": n_edf / density - 1, "K_edf": k_edf / walk - 1,
                         "B_edf": b_edf, "N_old": n_old / density - 1,
                         "K_old": k_old / walk - 1, "N_pt": n_pt / density - 1,
                         "K_pt": k_pt / walk - 1, "tau_pt": tau_pt,
                         "N_wh": n_w / density - 1, "K_wh": k_w / walk - 1,
                         "crlb_N": sn, "crlb_K": sk,
                         "curve": (tau, adev, n_edf, k_edf, b_edf)})
        out[sensor] = rows
    return out


def plot(results: dict[str, list[dict]], noise: ImuNoise, path: Path, title: str) -> None:
    """The first seed's Allan deviations, the set asymptotes and the EDF fit, per sensor."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, sensor, density, walk, unit in (
            (axes[0], "accel", noise.accelerometer_noise_density,
             noise.accelerometer_random_walk, "m/s^2"),
            (axes[1], "gyro", noise.gyroscope_noise_density, noise.gyroscope_random_walk,
             "rad/s")):
        for axis, row in zip("xyz", results[sensor], strict=True):
            tau, adev, n_fit, k_fit, b_fit = row["curve"]
            ax.loglog(tau, adev, label=axis, lw=1)
            if axis == "x":
                ax.loglog(tau, density / np.sqrt(tau), "k--", lw=0.8, label="set N / sqrt(tau)")
                ax.loglog(tau, walk * np.sqrt(tau / 3), "k:", lw=0.8,
                          label="set K sqrt(tau / 3)")
                ax.loglog(tau, np.sqrt(n_fit**2 / tau + k_fit**2 * tau / 3
                                       + BIAS_INSTABILITY * b_fit**2), color="0.5", lw=0.8,
                          label="EDF fit (x)")
        ax.set_xlabel("tau (s)")
        ax.set_ylabel(f"Allan deviation ({unit})")
        ax.set_title(f"{sensor} ({title}): N at tau = 1 s, K at tau = 3 s")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path)


def bounded(kind: type, low: float, high: float) -> Callable[[str], float]:
    """An argparse type: a ``kind`` number in [low, high], else argparse's one line naming
    the flag and the range."""
    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if not (low <= value <= high):
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}], got "
                                             f"{text}")
        return value
    return parse


def main() -> None:
    """Simulate, read, print the table and the summary, save the plot (module)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=bounded(float, 0.05, 24), default=2.0)
    parser.add_argument("--rate", type=bounded(float, 10, 2000), default=200.0)
    parser.add_argument("--seed", type=bounded(int, 0, 2**32 - 1), default=0)
    parser.add_argument("--seeds", type=bounded(int, 1, 1000), default=1)
    parser.add_argument("--scale", type=bounded(float, 1e-3, 1e3), default=1.0)
    parser.add_argument("--bias-instability", action="store_true",
                        help="fit the flat bias-instability term too")
    parser.add_argument("--plot", type=Path, default=Path("/tmp/allan.png"))
    args = parser.parse_args()

    seconds = args.hours * 3600
    n = math.ceil(seconds) + 3
    spline = PoseSpline(0, 1_000_000_000, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)))
    noise = ImuNoise(**{name: args.scale * getattr(EUROC, name) for name in (
        "accelerometer_noise_density", "accelerometer_random_walk", "gyroscope_noise_density",
        "gyroscope_random_walk")})
    dt = 1 / args.rate
    print(f"static IMU, {args.hours:g} h at {args.rate:g} Hz, EuRoC noise x {args.scale:g}, "
          f"seeds {args.seed}..{args.seed + args.seeds - 1}"
          f"{', bias-instability term fitted' if args.bias_instability else ''}")
    print("worst |error| over the 3 axes (targets: density 5 %, random walk 15 %)")
    print("| seed | sensor | N EDF fit | K EDF fit | K old fit | K slope pt (tau s) | N Whittle "
          "| K Whittle |")
    print("|---|---|---|---|---|---|---|---|")
    everything: dict[str, list[dict]] = {s: [] for s in SENSORS}
    for seed in range(args.seed, args.seed + args.seeds):
        start = time.perf_counter()
        imu = simulate_imu(spline, args.rate, duration_s=seconds, noise=noise, seed=seed)
        simulated = time.perf_counter() - start
        results = analyse(imu, noise, dt, args.bias_instability)
        if seed == args.seed:
            plot(results, noise, args.plot, f"{args.hours:g} h, seed {seed}")
        for sensor in SENSORS:
            rows = results[sensor]
            everything[sensor].extend(rows)
            def worst(key: str, rows: list[dict] = rows) -> str:
                """The value of ``key`` largest in magnitude over the axes, as a percentage."""
                value = max((row[key] for row in rows), key=abs)
                return f"{value:+.1%}"
            taus = "/".join(f"{r['tau_pt']:.0f}" for r in rows)
            print(f"| {seed} | {sensor} | {worst('N_edf')} | {worst('K_edf')} | "
                  f"{worst('K_old')} | {worst('K_pt')} ({taus}) | {worst('N_wh')} | "
                  f"{worst('K_wh')} |", flush=True)
        print(f"  (seed {seed}: {len(imu.timestamps_ns)} samples simulated in {simulated:.1f} "
              f"s, analysed in {time.perf_counter() - start - simulated:.1f} s)",
              file=sys.stderr)
    print()
    print(f"over {args.seeds} seed(s) x 3 axes: RMS and worst |relative error|, and the CRLB "
          "(1 sigma of an efficient estimator from this record)")
    print("| sensor | quantity | EDF fit RMS / worst | old fit RMS / worst | slope pt RMS / "
          "worst | Whittle RMS / worst | CRLB | T / tau_pt | T / tau_cross |")
    print("|---|---|---|---|---|---|---|---|---|")
    summary_worst = {"N": 0.0, "K": 0.0}
    for sensor, density, walk in (
            ("accel", noise.accelerometer_noise_density, noise.accelerometer_random_walk),
            ("gyro", noise.gyroscope_noise_density, noise.gyroscope_random_walk)):
        rows = everything[sensor]
        cross = math.sqrt(3) * density / walk  # N^2 / tau = K^2 tau / 3
        for q in ("N", "K"):
            cells = []
            for method in ("edf", "old", "pt", "wh"):
                e = np.array([r[f"{q}_{method}"] for r in rows])
                cells.append(f"{np.sqrt(np.mean(e * e)):.1%} / {np.abs(e).max():.1%}")
            crlb = float(np.mean([r[f"crlb_{q}"] for r in rows]))
            tau_pt = float(np.median([r["tau_pt"] for r in rows]))
            extra = (f"{seconds / tau_pt:.0f} (tau {tau_pt:.0f} s) | {seconds / cross:.0f} (tau "
                     f"{cross:.2f} s)") if q == "K" else "- | -"
            print(f"| {sensor} | {q} | {' | '.join(cells)} | {crlb:.1%} | {extra} |")
            summary_worst[q] = max(summary_worst[q],
                                   max(abs(r[f"{q}_edf"]) for r in rows))
    print(f"\nworst EDF-fit errors: density {summary_worst['N']:.1%} (target 5 %), random walk "
          f"{summary_worst['K']:.1%} (target 15 %); plot (seed {args.seed}): {args.plot}")


if __name__ == "__main__":
    main()
