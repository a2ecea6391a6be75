"""An IMU along a spline (render/spline.py), with Kalibr's noise model.

**Frames.** The spline is T_world_body; ``T_body_imu`` places the IMU on the body (rig): r =
its translation (the lever arm, metres, body frame), R_bi its rotation (IMU axes into body
axes). ``gravity`` g is the gravitational acceleration in world coordinates, pointing down:
the default (0, 0, -9.80665) m/s^2 is for a world with z up; this project's rooms have y down
(scenes/room_sequence.toml: ceiling at y = -1.5), for which g = (0, 9.80665, 0). An IMU at rest
therefore reads f = -R_imu_world g: +9.80665 m/s^2 along the IMU's up axis.

**Truth.** With the spline's R = R_world_body, p, v, a (world) and w, w' (body frame):

    R_world_imu = R R_bi,   p_imu = p + R r,   v_imu = v + R (w x r)
    a_imu = a + R (w' x r + w x (w x r))                   (the lever arm, world frame)
    f = R_world_imu^T (a_imu - g)                          (specific force, IMU frame, m/s^2)
    w_imu = R_bi^T w,   w'_imu = R_bi^T w'                 (IMU frame, rad/s, rad/s^2)

**Noise** (Kalibr's model, https://github.com/ethz-asl/kalibr/wiki/IMU-Noise-Model, per axis,
independent): the continuous-time white-noise density sigma (``*_noise_density``: m/s^2/sqrt(Hz)
accelerometer, rad/s/sqrt(Hz) gyroscope) and bias random walk sigma_b (``*_random_walk``:
m/s^3/sqrt(Hz), rad/s^2/sqrt(Hz)) are discretised at dt = 1 / rate_hz exactly as that page
does:

    y[k] = truth[k] + b[k] + sigma_d n[k],       sigma_d  = sigma / sqrt(dt),   n ~ N(0, 1)
    b[k] = b[k-1] + sigma_bd w[k],               sigma_bd = sigma_b sqrt(dt),   w ~ N(0, 1)

with b[0] the initial bias. The draws come from one numpy Generator(PCG64(seed)), in this
order: accelerometer n (K, 3), gyroscope n (K, 3), accelerometer w (K-1, 3), gyroscope w (K-1,
3); they are drawn whatever the noise values, so the same seed gives the same noise shape.

**Times**: sample k is at start + round(k 1e9 / rate_hz) ns (integers, render/trajectory.py's
rule for frames), for every such time within the duration and the spline.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spline import CHUNK, NS_PER_S, PoseSpline

STANDARD_GRAVITY = 9.80665
"""m/s^2 (the CGPM's standard value)."""
DEFAULT_GRAVITY = (0.0, 0.0, -STANDARD_GRAVITY)
"""g in a world with z up."""
MAX_RATE_HZ = 1e6
MAX_NOISE = 1e3
"""Largest noise density or random walk accepted (real IMUs are below 1)."""
MAX_BIAS = 1e3
"""Largest initial bias component accepted (m/s^2 or rad/s)."""
MAX_SAMPLES = 200_000_000
"""Most samples a simulation may have (about 30 GB of float64 outputs)."""


@dataclass(frozen=True)
class ImuNoise:
    """Kalibr's four continuous-time noise parameters (imu.yaml's names and units); 0 turns a
    term off. Each must be finite and in [0, MAX_NOISE]."""

    accelerometer_noise_density: float = 0.0  # m/s^2/sqrt(Hz)
    accelerometer_random_walk: float = 0.0  # m/s^3/sqrt(Hz)
    gyroscope_noise_density: float = 0.0  # rad/s/sqrt(Hz)
    gyroscope_random_walk: float = 0.0  # rad/s^2/sqrt(Hz)

    def __post_init__(self) -> None:
        units = {"accelerometer_noise_density": "m/s^2/sqrt(Hz)",
                 "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
                 "gyroscope_noise_density": "rad/s/sqrt(Hz)",
                 "gyroscope_random_walk": "rad/s^2/sqrt(Hz)"}
        for name, unit in units.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float | np.floating) \
                    or not math.isfinite(value) or not 0.0 <= value <= MAX_NOISE:
                raise SpecError(f"imu.{name}: must be a number in [0, {MAX_NOISE:g}] {unit}, "
                                f"got {value!r}")


@dataclass(frozen=True)
class ImuKinematics:
    """The IMU's own motion at M times (module docstring). World frame unless said."""

    rotation: np.ndarray  # (M, 3, 3) R_world_imu
    position: np.ndarray  # (M, 3) m
    velocity: np.ndarray  # (M, 3) m/s
    acceleration: np.ndarray  # (M, 3) m/s^2, the IMU's (lever arm included)
    specific_force: np.ndarray  # (M, 3) m/s^2, IMU frame: R_world_imu^T (a_imu - g)
    omega: np.ndarray  # (M, 3) rad/s, IMU frame
    alpha: np.ndarray  # (M, 3) rad/s^2, IMU frame


@dataclass(frozen=True)
class ImuSamples:
    """A simulated IMU: K samples at ``timestamps_ns``; every array (K, 3) in the IMU frame.
    ``accel`` = ``accel_true`` + ``accel_bias`` + white noise (m/s^2), ``gyro`` likewise
    (rad/s); the truth is the specific force and the angular velocity."""

    timestamps_ns: np.ndarray  # (K,) int64
    accel: np.ndarray
    gyro: np.ndarray
    accel_true: np.ndarray
    gyro_true: np.ndarray
    accel_bias: np.ndarray
    gyro_bias: np.ndarray
    rate_hz: float


def _vector(value: Sequence[float] | np.ndarray, where: str, limit: float) -> np.ndarray:
    """A finite 3-vector within +-limit; SpecError naming ``where``."""
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.abs(v).max() > limit:
        raise SpecError(f"{where}: must be 3 finite numbers within +-{limit:g}, got "
                        f"{np.asarray(value).tolist()!r}")
    return v


def _transform(value: np.ndarray | None) -> np.ndarray:
    """T_body_imu as a checked 4x4 rigid transform (identity when None)."""
    if value is None:
        return np.eye(4)
    t = np.asarray(value, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise SpecError("imu.T_body_imu: must be a finite 4x4 rigid transform")
    r = t[:3, :3]
    if (np.abs(r.T @ r - np.eye(3)).max() > 1e-6 or np.linalg.det(r) <= 0
            or np.abs(t[3] - [0, 0, 0, 1]).max() > 0):
        raise SpecError("imu.T_body_imu: must be rigid (rotation R^T R = I within 1e-6, det "
                        "+1, last row 0 0 0 1)")
    return t


def imu_kinematics(spline: PoseSpline, t_ns: np.ndarray | Sequence[int],
                   T_body_imu: np.ndarray | None = None,
                   gravity: Sequence[float] | np.ndarray = DEFAULT_GRAVITY) -> ImuKinematics:
    """The IMU's pose, velocity, acceleration, specific force and angular rates at integer
    times ``t_ns`` (formulas in the module)."""
    t_bi = _transform(T_body_imu)
    g = _vector(gravity, "imu.gravity", 1e3)
    index, u = spline.segments(t_ns)
    m = len(u)
    r_bi, lever = t_bi[:3, :3], t_bi[:3, 3]
    out = {name: np.empty((m, 3)) for name in (
        "position", "velocity", "acceleration", "specific_force", "omega", "alpha")}
    rotation = np.empty((m, 3, 3))
    for lo in range(0, m, CHUNK):  # chunks: the temporaries stay in cache
        sl = slice(lo, lo + CHUNK)
        s = spline.evaluate_segments(index[sl], u[sl])
        rot = s.rotation
        w_x_r = np.cross(s.omega_body, lever)
        tangential = np.cross(s.alpha_body, lever) + np.cross(s.omega_body, w_x_r)
        out["position"][sl] = s.position + rot @ lever
        out["velocity"][sl] = s.velocity + np.einsum("mij,mj->mi", rot, w_x_r)
        accel = s.acceleration + np.einsum("mij,mj->mi", rot, tangential)
        out["acceleration"][sl] = accel
        # f = R_bi^T R^T (a - g), w_imu = R_bi^T w, as rows: x^T R_bi
        out["specific_force"][sl] = np.einsum("mji,mj->mi", rot, accel - g) @ r_bi
        out["omega"][sl] = s.omega_body @ r_bi
        out["alpha"][sl] = s.alpha_body @ r_bi
        rotation[sl] = rot @ r_bi
    return ImuKinematics(rotation=rotation, **out)


def sample_times(spline: PoseSpline, rate_hz: float, duration_s: float | None = None
                 ) -> np.ndarray:
    """The IMU's stamps (K,) int64 ns: start + round(k 1e9 / rate_hz) for k = 0, 1, ... while
    within ``duration_s`` (default: the whole spline) and the spline."""
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float | np.floating) \
            or not math.isfinite(rate_hz) or not 0.0 < rate_hz <= MAX_RATE_HZ:
        raise SpecError(f"imu.rate_hz: must be a number in (0, {MAX_RATE_HZ:g}] Hz, got "
                        f"{rate_hz!r}")
    span_s = spline.duration_s
    if duration_s is None:
        duration_s = span_s
    elif (isinstance(duration_s, bool) or not isinstance(duration_s, int | float | np.floating)
          or not math.isfinite(duration_s) or not 0.0 < duration_s <= span_s * (1 + 1e-12)):
        raise SpecError(f"imu.duration_s: must be a number in (0, {span_s:.9g}] s (the "
                        f"spline's length), got {duration_s!r}")
    count = math.floor(min(duration_s, span_s) * rate_hz + 1e-9) + 1
    if count > MAX_SAMPLES:
        raise SpecError(f"imu: {count} samples (rate_hz x duration_s), at most {MAX_SAMPLES}")
    offsets = np.rint(np.arange(count, dtype=np.float64) * (NS_PER_S / rate_hz))
    offsets = offsets.astype(np.int64)
    offsets = offsets[offsets <= spline.end_ns - spline.start_ns]
    return spline.start_ns + offsets


def simulate_imu(spline: PoseSpline, rate_hz: float, *, duration_s: float | None = None,
                 T_body_imu: np.ndarray | None = None,
                 gravity: Sequence[float] | np.ndarray = DEFAULT_GRAVITY,
                 noise: ImuNoise | None = None,
                 accel_bias0: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
                 gyro_bias0: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
                 seed: int = 0) -> ImuSamples:
    """The IMU on ``T_body_imu`` along ``spline`` at ``rate_hz`` for ``duration_s`` (default the
    whole spline), with Kalibr's noise (module docstring); biases start at ``accel_bias0``
    (m/s^2) and ``gyro_bias0`` (rad/s). SpecError naming the field for a bad input."""
    noise = ImuNoise() if noise is None else noise
    if not isinstance(noise, ImuNoise):
        raise SpecError(f"imu.noise: must be an ImuNoise, got {type(noise).__name__}")
    ba0 = _vector(accel_bias0, "imu.accel_bias0", MAX_BIAS)
    bg0 = _vector(gyro_bias0, "imu.gyro_bias0", MAX_BIAS)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise SpecError(f"imu.seed: must be an integer >= 0, got {seed!r}")
    t_ns = sample_times(spline, rate_hz, duration_s)
    truth = imu_kinematics(spline, t_ns, T_body_imu, gravity)
    k = len(t_ns)
    dt = 1.0 / rate_hz
    rng = np.random.Generator(np.random.PCG64(int(seed)))
    accel_white = rng.standard_normal((k, 3))
    gyro_white = rng.standard_normal((k, 3))
    accel_steps = rng.standard_normal((k - 1, 3))
    gyro_steps = rng.standard_normal((k - 1, 3))

    def walk(start: np.ndarray, steps: np.ndarray, sigma_b: float) -> np.ndarray:
        """b[0] = start, b[k] = b[k-1] + sigma_b sqrt(dt) w[k]."""
        out = np.empty((k, 3))
        out[0] = start
        np.cumsum(steps * (sigma_b * math.sqrt(dt)), axis=0, out=out[1:])
        out[1:] += start
        return out

    accel_bias = walk(ba0, accel_steps, noise.accelerometer_random_walk)
    gyro_bias = walk(bg0, gyro_steps, noise.gyroscope_random_walk)
    accel = (truth.specific_force + accel_bias
             + accel_white * (noise.accelerometer_noise_density / math.sqrt(dt)))
    gyro = truth.omega + gyro_bias + gyro_white * (noise.gyroscope_noise_density / math.sqrt(dt))
    return ImuSamples(timestamps_ns=t_ns, accel=accel, gyro=gyro,
                      accel_true=truth.specific_force, gyro_true=truth.omega,
                      accel_bias=accel_bias, gyro_bias=gyro_bias, rate_hz=float(rate_hz))
