"""Camera trajectories for sequences: TUM files and waypoints interpolated at a frame rate.

**TUM** (the TUM RGB-D benchmark's format, also written by ORB-SLAM, evo and most VO tools):
one pose per line, ``timestamp tx ty tz qx qy qz qw``, separated by spaces; ``#`` starts a
comment. It is the camera's pose in the world, T_world_cam: t = (tx, ty, tz) in metres is the
optical centre, q = (qx, qy, qz, qw) the rotation (Hamilton) taking camera axes to world axes;
the camera frame is the optical one (x right, y down, z forward: OpenCV's, the TUM
benchmark's). Timestamps are seconds, read as decimals and converted to integer nanoseconds
exactly (round half to even at 1 ns), and must increase strictly. Quaternions must have a norm
within ``QUATERNION_NORM_TOL`` of 1 (a file in another order, w first, usually does not) and
are normalised.

**Waypoints**: look-at poses (origin, target, up) at times t_0 < t_1 < ... seconds, sampled at
``rate_hz`` from t_0: frame k is at t_k = t_0 + k / rate_hz for every t_k <= t_last, stamped
round(t_0 1e9) + round(k 1e9 / rate_hz) ns. Origin, target and up are each interpolated by a
cubic Hermite spline with Catmull-Rom tangents for uneven times,

    m_i = (p_{i+1} - p_{i-1}) / (t_{i+1} - t_{i-1}),  m_0 and m_n one-sided,
    p(t) = h00(s) p_i + h10(s) h m_i + h01(s) p_{i+1} + h11(s) h m_{i+1},
    h = t_{i+1} - t_i, s = (t - t_i) / h, h00 = 2s^3 - 3s^2 + 1, h10 = s^3 - 2s^2 + s,
    h01 = -2s^3 + 3s^2, h11 = s^3 - s^2,

which passes through every waypoint with continuous velocity (C1); the frame is then the
look-at of the interpolated origin, target and up (render/poses.py: look_at), so the
orientation is as smooth as the three curves.
"""

from __future__ import annotations

import math
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation

import numpy as np

from omnisynth.core.geometry import quaternion_to_rotation, rigid, rotation_to_quaternion
from omnisynth.core.reporting import shown
from omnisynth.render.poses import look_at
from omnisynth.render.spec_fields import COORDINATE_LIMIT, LoopProgress, SpecError
from omnisynth.render.spec_types import LookAt, Waypoint

MAX_FRAMES = 1_000_000
"""Most frames a trajectory may have (a million frames at 640x480 is about 5 TB)."""
QUATERNION_NORM_TOL = 1e-2
"""How far from 1 a TUM quaternion's norm may be: files print 4 to 9 digits (norms within
1e-4 of 1); a norm further off is another convention or a broken line."""


MAX_STAMP_S = 1e10
"""Latest TUM timestamp, seconds (the year 2286 as Unix time; 1e19 ns fits an int64's 9.2e18
only just not, so stamps past 2**63 ns are refused again where they are written)."""
MAX_STAMP_DIGITS = 64
"""Longest TUM timestamp, characters: a stamp in ns with every digit is 20."""


def seconds_to_ns(text: str) -> int:
    """A decimal number of seconds in [0, MAX_STAMP_S] as integer nanoseconds, exactly (half
    to even); ValueError for anything else.

    The range is checked on the text's float value first: the exact value of ``1e999990``
    is an integer of a million digits (a hang) and ``1e10000000`` overflows Decimal's
    context, so neither is ever built."""
    if len(text) > MAX_STAMP_DIGITS:
        raise ValueError(f"more than {MAX_STAMP_DIGITS} characters")
    seconds = float(text)  # ValueError when not a number
    if not (math.isfinite(seconds) and 0.0 <= seconds <= MAX_STAMP_S):
        raise ValueError("out of range")
    try:
        value = Decimal(text) * 1_000_000_000
    except InvalidOperation:
        raise ValueError("not a decimal number") from None
    if not value.is_finite() or not 0 <= value <= Decimal(int(MAX_STAMP_S)) * 10**9:
        raise ValueError("out of range")
    return int(value.to_integral_value(rounding=ROUND_HALF_EVEN))


def read_tum(text: str, where: str) -> tuple[tuple[int, ...], tuple[np.ndarray, ...]]:
    """(timestamps in ns, T_world_cam 4x4) of a TUM trajectory's text (see the module);
    SpecError naming ``where`` and the line for anything else."""
    stamps: list[int] = []
    poses: list[np.ndarray] = []
    lines = text.splitlines()
    progress = LoopProgress("tum", f"reading {where}", len(lines), "line")
    for number, line in enumerate(lines, start=1):
        progress.update(number - 1)
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        at = f"{where} line {number}"
        fields = body.replace(",", " ").split()
        if len(fields) != 8:
            raise SpecError(f"{at}: must be 'timestamp tx ty tz qx qy qz qw' (8 numbers), got "
                         f"{len(fields)} field(s)")
        try:
            values = [float(v) for v in fields]
        except ValueError:
            raise SpecError(f"{at}: not numbers: {shown(body, 60)}") from None
        if not all(math.isfinite(v) and abs(v) <= COORDINATE_LIMIT for v in values[1:]):
            raise SpecError(f"{at}: coordinates must be finite and within 1e6 m")
        values = values[1:]
        try:
            stamp = seconds_to_ns(fields[0])
        except ValueError:
            raise SpecError(f"{at}: timestamp must be a number of seconds in [0, "
                            f"{MAX_STAMP_S:g}], got {shown(fields[0], 40)}") from None
        if stamps and stamp <= stamps[-1]:
            raise SpecError(f"{at}: timestamps must increase strictly, {shown(fields[0], 40)} "
                            f"s follows {stamps[-1] / 1e9:.9f} s")
        q = np.array([values[6], *values[3:6]])  # (w, x, y, z)
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOL:
            raise SpecError(f"{at}: the quaternion (qx qy qz qw) has norm {norm:.4g}, must be 1 "
                         f"within {QUATERNION_NORM_TOL:g} (is the order w first?)")
        stamps.append(stamp)
        poses.append(rigid(quaternion_to_rotation(q), np.array(values[:3])))
        if len(stamps) > MAX_FRAMES:
            raise SpecError(f"{where}: more than {MAX_FRAMES} poses")
    progress.update(len(lines))
    progress.close()
    if not stamps:
        raise SpecError(f"{where}: no poses (lines 'timestamp tx ty tz qx qy qz qw')")
    return tuple(stamps), tuple(poses)


def write_tum(stamps_ns: list[int], poses: list[np.ndarray]) -> str:
    """TUM text of T_world_cam poses (seconds with 9 decimals, every digit of the floats)."""
    lines = ["# timestamp tx ty tz qx qy qz qw (T_world_cam, OpenCV camera axes)"]
    for t, pose in zip(stamps_ns, poses, strict=True):
        w, x, y, z = rotation_to_quaternion(pose[:3, :3])
        values = [*pose[:3, 3], x, y, z, w]
        lines.append(f"{t // 10**9}.{t % 10**9:09d} " + " ".join(repr(float(v))
                                                                for v in values))
    return "\n".join(lines) + "\n"


def hermite(times: np.ndarray, points: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cubic Hermite spline with Catmull-Rom tangents through ``points`` (N, 3) at ``times``
    (N,), evaluated at ``t`` (M,) within [times[0], times[-1]] (formulas in the module)."""
    n = len(times)
    tangents = np.empty_like(points)
    tangents[0] = (points[1] - points[0]) / (times[1] - times[0])
    tangents[-1] = (points[-1] - points[-2]) / (times[-1] - times[-2])
    if n > 2:
        tangents[1:-1] = ((points[2:] - points[:-2])
                          / (times[2:] - times[:-2])[:, None])
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 2)
    h = times[i + 1] - times[i]
    s = ((t - times[i]) / h)[:, None]
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    return (h00 * points[i] + h10 * h[:, None] * tangents[i] + h01 * points[i + 1]
            + h11 * h[:, None] * tangents[i + 1])


def interpolate(waypoints: list[Waypoint], rate_hz: float
                ) -> tuple[tuple[int, ...], tuple[np.ndarray, ...]]:
    """(timestamps in ns, T_world_cam) of the frames at ``rate_hz`` along the waypoints."""
    times = np.array([w.time for w in waypoints])
    count = math.floor((times[-1] - times[0]) * rate_hz + 1e-9) + 1
    k = np.arange(count)
    t = np.minimum(times[0] + k / rate_hz, times[-1])
    curves = [hermite(times, np.array([getattr(w.view, name) for w in waypoints]), t)
              for name in ("origin", "target", "up")]
    poses = []
    progress = LoopProgress("waypoints", "interpolating views.waypoints", count, "frame")
    for j in range(count):
        progress.update(j)
        origin, target, up = (c[j] for c in curves)
        forward = target - origin
        if np.linalg.norm(forward) < 1e-9 or np.linalg.norm(np.cross(forward, up)) < 1e-9:
            raise SpecError(f"views.waypoints: at {t[j]:.6g} s the interpolated origin, target "
                         "and up do not define a frame (move the waypoints' targets or up)")
        poses.append(look_at(LookAt(origin=origin, target=target, up=up)))
    progress.update(count)
    progress.close()
    start = round(times[0] * 1e9)
    stamps = tuple(start + round(int(j) * 1e9 / rate_hz) for j in k)
    return stamps, tuple(poses)
