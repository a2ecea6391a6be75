"""A C2 trajectory on R3 x SO(3): uniform cumulative cubic B-splines with analytic derivatives.

**Why this curve.** An IMU measures acceleration and angular velocity, so the trajectory it is
simulated along needs a continuous acceleration (C2) and derivatives that are exact, not
differenced. The uniform cumulative cubic B-spline gives both: it is C2 by construction (a
cubic B-spline is C^(k-1) with k = 3 its degree), every derivative has a closed form, and a
sample depends on only four control points, so evaluation is vectorised and fitting is a banded
least-squares problem. Position and rotation are two separate splines (the "split" R3 x SO(3)
representation basalt uses, rather than one spline on SE(3)): the position's derivatives are then
the world-frame velocity and acceleration directly, linear in the control points (the fit of
positions is linear least squares), and the rotation spline is Sommer et al.'s cumulative
B-spline on SO(3) (H. Sommer, J. R. Forbes, R. Siegwart, P. Furgale, "Continuous-time
estimation of attitude using B-splines on Lie groups", and C. Sommer, V. Usenko, D. Schubert,
N. Demmel, D. Cremers, "Efficient derivative computation for cumulative B-splines on Lie
groups", CVPR 2020), whose angular velocity and acceleration follow a three-step recursion.
An SE(3) spline would couple translation to rotation (screw motion between control poses),
which makes the world acceleration non-linear in the control points for no gain here.

**The curve does not pass through its data.** A B-spline approximates its control points;
:func:`fit_poses` fits them by least squares to poses at times, so the curve passes near those
poses (the residual is :func:`pose_residuals`; tests/render/test_spline.py measures it), never
exactly through them. :func:`fit_waypoints` fits the C1 look-at interpolation of
render/trajectory.py (which passes through its waypoints) sampled densely.

**Definition.** Control points C_j (positions, metres, world) and Q_j (rotations R_world_body),
j = 0 .. N-1, knot spacing dt = ``knot_ns`` ns, start t_0 = ``start_ns``. Segment i in
0 .. N-4 covers [t_0 + i dt, t_0 + (i+1) dt] and uses control points i .. i+3; u = (t - t_0 -
i dt) / dt in [0, 1]. The cumulative basis of the uniform cubic B-spline:

    l1(u) = (5 + 3u - 3u^2 + u^3) / 6,   l1' = (1 - u)^2 / 2,        l1'' = u - 1
    l2(u) = (1 + 3u + 3u^2 - 2u^3) / 6,  l2' = (1 + 2u - 2u^2) / 2,  l2'' = 1 - 2u
    l3(u) = u^3 / 6,                     l3' = u^2 / 2,              l3'' = u

(derivatives by u; by time divide by dt and dt^2.) With e_j = C_{i+j} - C_{i+j-1} and
d_j = Log(Q_{i+j-1}^T Q_{i+j}) (rotation vectors, radians), j = 1, 2, 3:

    p(t) = C_i + sum_j l_j e_j,   v = sum_j l_j' e_j / dt,   a = sum_j l_j'' e_j / dt^2
    R(t) = Q_i A_1 A_2 A_3,  A_j = Exp(l_j d_j)

and the body angular velocity w (R^T dR/dt = [w]x) and acceleration w' by the recursion
(w_0 = w'_0 = 0; the last step's are the curve's):

    w_j  = A_j^T w_{j-1} + (l_j' / dt) d_j
    w'_j = A_j^T w'_{j-1} + (l_j'' / dt^2) d_j + w_j x ((l_j' / dt) d_j)

World frame: w_world = R w, w'_world = R w' (d/dt (R w) = R (w x w) + R w' = R w').

**Times** are integer nanoseconds (numpy int64; a dataset's ``timestamp_ns``). The segment and
u come from the integer offset t - t_0 (``divmod`` by dt), so a two-hour sequence keeps its
nanoseconds (float seconds since 1970 would keep about 0.2 us). Units: metres, seconds,
radians; velocity m/s, acceleration m/s^2, angular velocity rad/s, angular acceleration
rad/s^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import LookAt, Waypoint

NS_PER_S = 1_000_000_000
CHUNK = 1 << 15
"""Samples evaluated at once (bounds the temporaries: about 10 MB of 3x3 matrices a chunk)."""
ORTHONORMAL_TOL = 1e-6
"""How far a control rotation's R^T R may be from I (float64 products of rotations stay
within 1e-15; 1e-6 admits matrices rebuilt from printed quaternions)."""
POSITION_SMOOTHING = 1e-9
"""Weight of the control points' second differences against the position residuals in
:func:`fit_poses` (both in metres): it fixes control points no pose constrains (poses sparser
than the knots) and moves a well-constrained fit by about 1e-9 of its curvature."""
ROTATION_DAMPING = 1e-9
"""Levenberg-Marquardt damping of the control rotations' updates in :func:`fit_poses`
(radians^2): keeps unconstrained control rotations where they started."""


# --------------------------------------------------------------------------- SO(3), vectorised


def so3_exp(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of rotation vectors r (..., 3), radians:
    R = I + A [r]x + B (r r^T - |r|^2 I), A = sin(a) / a, B = (1 - cos a) / a^2, a = |r|
    (Taylor series below a = 1e-4, exact to rounding there)."""
    r = np.asarray(r, dtype=np.float64)
    a2 = np.einsum("...i,...i->...", r, r)
    a = np.sqrt(a2)
    small = a < 1e-4
    safe = np.where(small, 1.0, a)
    big_a = np.where(small, 1.0 - a2 / 6.0 + a2 * a2 / 120.0, np.sin(safe) / safe)
    big_b = np.where(small, 0.5 - a2 / 24.0 + a2 * a2 / 720.0,
                     (1.0 - np.cos(safe)) / (safe * safe))
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    out = np.empty((*r.shape[:-1], 3, 3))
    bb = big_b[..., None, None] * (r[..., :, None] * r[..., None, :])
    out[...] = bb
    diag = 1.0 - big_b * a2
    out[..., 0, 0] += diag
    out[..., 1, 1] += diag
    out[..., 2, 2] += diag
    out[..., 0, 1] -= big_a * z
    out[..., 0, 2] += big_a * y
    out[..., 1, 0] += big_a * z
    out[..., 1, 2] -= big_a * x
    out[..., 2, 0] -= big_a * y
    out[..., 2, 1] += big_a * x
    return out


def so3_log(rotation: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3), angle in [0, pi], of rotation matrices (..., 3, 3).

    Through the unit quaternion (Shepperd: the largest of 1 + trace and 1 + 2 R_kk - trace picks
    the component computed first), then r = 2 atan2(|v|, w) v / |v| with w >= 0: exact to
    rounding for small angles, where 1 - cos loses digits."""
    m = np.asarray(rotation, dtype=np.float64)
    r00, r11, r22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = r00 + r11 + r22
    pick = np.argmax(np.stack([tr, r00, r11, r22]), axis=0)
    s = np.sqrt(np.maximum(np.stack([1 + tr, 1 + 2 * r00 - tr, 1 + 2 * r11 - tr,
                                     1 + 2 * r22 - tr]), 1e-300)) / 2
    a01, a10 = m[..., 0, 1], m[..., 1, 0]
    a02, a20 = m[..., 0, 2], m[..., 2, 0]
    a12, a21 = m[..., 1, 2], m[..., 2, 1]
    cand = np.stack([
        np.stack([s[0], (a21 - a12) / (4 * s[0]), (a02 - a20) / (4 * s[0]),
                  (a10 - a01) / (4 * s[0])]),
        np.stack([(a21 - a12) / (4 * s[1]), s[1], (a01 + a10) / (4 * s[1]),
                  (a02 + a20) / (4 * s[1])]),
        np.stack([(a02 - a20) / (4 * s[2]), (a01 + a10) / (4 * s[2]), s[2],
                  (a12 + a21) / (4 * s[2])]),
        np.stack([(a10 - a01) / (4 * s[3]), (a02 + a20) / (4 * s[3]),
                  (a12 + a21) / (4 * s[3]), s[3]]),
    ])  # (case, component, ...)
    q = np.take_along_axis(cand, pick[None, None], axis=0)[0]  # (4, ...)
    q = q * np.where(q[0] < 0, -1.0, 1.0)
    q = q / np.linalg.norm(q, axis=0)
    w, v = q[0], np.moveaxis(q[1:], 0, -1)
    n = np.linalg.norm(v, axis=-1)
    small = n < 1e-8
    factor = np.where(small, 2.0 / np.where(small, w, 1.0),
                      2.0 * np.arctan2(n, w) / np.where(small, 1.0, n))
    return v * factor[..., None]


Vec = tuple[np.ndarray, ...]
"""A vector or quaternion as one array per component (M,) each: (x, y, z) or (w, x, y, z)."""


def _qexp(v: Vec) -> Vec:
    """Unit quaternion (w, x, y, z) of the rotation vector v: (cos(a/2), sin(a/2) v / a),
    a = |v| (Taylor series below a = 1e-4)."""
    a2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    a = np.sqrt(a2)
    small = a < 1e-4
    safe = np.where(small, 1.0, a)
    s = np.where(small, 0.5 - a2 / 48.0, np.sin(safe / 2) / safe)
    w = np.where(small, 1.0 - a2 / 8.0, np.cos(safe / 2))
    return w, s * v[0], s * v[1], s * v[2]


def _qmul(p: Vec, q: Vec) -> Vec:
    """Hamilton product p q."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw)


def _cross(a: Vec, b: Vec) -> Vec:
    """a x b."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _add(a: Vec, b: Vec) -> Vec:
    """a + b."""
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


def _rotate(q: Vec, x: Vec) -> Vec:
    """R(q) x = x + 2 w (v x x) + 2 v x (v x x) for the unit quaternion q = (w, v)."""
    v = q[1:]
    t = _cross(v, x)
    t = (2 * t[0], 2 * t[1], 2 * t[2])
    u = _cross(v, t)
    return x[0] + q[0] * t[0] + u[0], x[1] + q[0] * t[1] + u[1], x[2] + q[0] * t[2] + u[2]


def _rotate_inverse(q: Vec, x: Vec) -> Vec:
    """R(q)^T x (the conjugate's rotation)."""
    return _rotate((q[0], -q[1], -q[2], -q[3]), x)


def _qmatrix(q: Vec) -> np.ndarray:
    """Rotation matrices (M, 3, 3) of unit quaternions (w, x, y, z)."""
    w, x, y, z = q
    out = np.empty((len(w), 3, 3))
    out[:, 0, 0] = 1 - 2 * (y * y + z * z)
    out[:, 0, 1] = 2 * (x * y - w * z)
    out[:, 0, 2] = 2 * (x * z + w * y)
    out[:, 1, 0] = 2 * (x * y + w * z)
    out[:, 1, 1] = 1 - 2 * (x * x + z * z)
    out[:, 1, 2] = 2 * (y * z - w * x)
    out[:, 2, 0] = 2 * (x * z - w * y)
    out[:, 2, 1] = 2 * (y * z + w * x)
    out[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return out


# --------------------------------------------------------------------------- the spline


def cumulative_basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(l, l', l'') (each (M, 3), columns j = 1, 2, 3) of the uniform cubic cumulative basis at
    u (M,) in [0, 1]; derivatives by u (formulas in the module)."""
    u2, u3 = u * u, u * u * u
    lam = np.stack([(5 + 3 * u - 3 * u2 + u3) / 6, (1 + 3 * u + 3 * u2 - 2 * u3) / 6,
                    u3 / 6], axis=1)
    d1 = np.stack([(1 - u) ** 2 / 2, (1 + 2 * u - 2 * u2) / 2, u2 / 2], axis=1)
    d2 = np.stack([u - 1, 1 - 2 * u, u], axis=1)
    return lam, d1, d2


@dataclass(frozen=True)
class SplineState:
    """The spline at M times. World frame unless named body; R_world_body rotates body vectors
    into the world. Units: m, m/s, m/s^2, rad/s, rad/s^2."""

    rotation: np.ndarray  # (M, 3, 3) R_world_body
    position: np.ndarray  # (M, 3) body origin in the world, m
    velocity: np.ndarray  # (M, 3) world, m/s
    acceleration: np.ndarray  # (M, 3) world, m/s^2
    omega_body: np.ndarray  # (M, 3) rad/s, R^T dR/dt = [omega_body]x
    omega_world: np.ndarray  # (M, 3) rad/s, dR/dt R^T = [omega_world]x
    alpha_body: np.ndarray  # (M, 3) rad/s^2, d(omega_body)/dt
    alpha_world: np.ndarray  # (M, 3) rad/s^2, d(omega_world)/dt = R alpha_body

    def poses(self) -> np.ndarray:
        """T_world_body (M, 4, 4)."""
        out = np.zeros((len(self.position), 4, 4))
        out[:, :3, :3] = self.rotation
        out[:, :3, 3] = self.position
        out[:, 3, 3] = 1.0
        return out


@dataclass(frozen=True)
class PoseSpline:
    """A uniform cumulative cubic B-spline of T_world_body (module docstring).

    ``positions`` (N, 3) metres and ``rotations`` (N, 3, 3) are the control points, N >= 4;
    ``start_ns`` the time of segment 0's start, ``knot_ns`` > 0 the knot spacing in ns. The
    curve is defined on [start_ns, end_ns], end_ns = start_ns + (N - 3) knot_ns."""

    start_ns: int
    knot_ns: int
    positions: np.ndarray
    rotations: np.ndarray
    increments: np.ndarray = field(init=False, repr=False)  # (N-1, 3): Log(Q_j^T Q_{j+1})
    quaternions: np.ndarray = field(init=False, repr=False)  # (N, 4): Q_j as (w, x, y, z)

    def __post_init__(self) -> None:
        if isinstance(self.knot_ns, bool) or not isinstance(self.knot_ns, int | np.integer) \
                or self.knot_ns <= 0:
            raise SpecError(f"spline.knot_ns: must be an integer number of nanoseconds > 0, "
                            f"got {self.knot_ns!r}")
        if isinstance(self.start_ns, bool) or not isinstance(self.start_ns, int | np.integer):
            raise SpecError(f"spline.start_ns: must be an integer number of nanoseconds, got "
                            f"{self.start_ns!r}")
        positions = np.asarray(self.positions, dtype=np.float64)
        rotations = np.asarray(self.rotations, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) < 4:
            raise SpecError(f"spline.positions: must be (N, 3) with N >= 4 control points, got "
                            f"shape {positions.shape}")
        if rotations.shape != (len(positions), 3, 3):
            raise SpecError(f"spline.rotations: must be ({len(positions)}, 3, 3), got shape "
                            f"{rotations.shape}")
        if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(rotations))):
            raise SpecError("spline: control points must be finite")
        gram = np.einsum("nki,nkj->nij", rotations, rotations) - np.eye(3)
        if np.abs(gram).max() > ORTHONORMAL_TOL or np.any(np.linalg.det(rotations) <= 0):
            raise SpecError(f"spline.rotations: must be rotation matrices (R^T R = I within "
                            f"{ORTHONORMAL_TOL:g}, det +1)")
        object.__setattr__(self, "start_ns", int(self.start_ns))
        object.__setattr__(self, "knot_ns", int(self.knot_ns))
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "rotations", rotations)
        rel = np.einsum("nki,nkj->nij", rotations[:-1], rotations[1:])
        object.__setattr__(self, "increments", so3_log(rel))
        object.__setattr__(self, "quaternions",
                           np.stack(_qexp(tuple(so3_log(rotations).T)), axis=1))

    @property
    def segments_count(self) -> int:
        """Number of segments, N - 3."""
        return len(self.positions) - 3

    @property
    def end_ns(self) -> int:
        """Last time the curve is defined at, ns."""
        return self.start_ns + self.segments_count * self.knot_ns

    @property
    def duration_s(self) -> float:
        """end - start in seconds."""
        return self.segments_count * self.knot_ns / NS_PER_S

    def segments(self, t_ns: np.ndarray | Sequence[int] | int) -> tuple[np.ndarray, np.ndarray]:
        """(segment index (M,) int64, u (M,) in [0, 1]) of integer times in ns; the end time is
        segment N - 4 at u = 1. SpecError for non-integer times or times outside the curve."""
        t = np.atleast_1d(np.asarray(t_ns))
        if t.dtype.kind not in "iu":
            raise SpecError(f"spline times: must be integer nanoseconds, got dtype {t.dtype}")
        offset = t.astype(np.int64) - np.int64(self.start_ns)
        span = self.segments_count * self.knot_ns
        if t.size and (offset.min() < 0 or offset.max() > span):
            raise SpecError(f"spline times: must lie in [{self.start_ns}, {self.end_ns}] ns, got "
                            f"[{int(t.min())}, {int(t.max())}]")
        index, rem = np.divmod(offset, np.int64(self.knot_ns))
        last = index >= self.segments_count
        index = np.where(last, self.segments_count - 1, index)
        u = np.where(last, 1.0, rem / self.knot_ns)
        return index, u

    def evaluate(self, t_ns: np.ndarray | Sequence[int] | int) -> SplineState:
        """The pose and its derivatives at integer times ``t_ns`` (M,) in ns."""
        index, u = self.segments(t_ns)
        return self.evaluate_segments(index, u)

    def poses(self, t_ns: np.ndarray | Sequence[int] | int) -> np.ndarray:
        """T_world_body (M, 4, 4) at integer times in ns (no derivatives computed)."""
        index, u = self.segments(t_ns)
        out = np.zeros((len(u), 4, 4))
        out[:, 3, 3] = 1.0
        for lo in range(0, len(u), CHUNK):
            i, s = index[lo:lo + CHUNK], u[lo:lo + CHUNK]
            lam, _, _ = cumulative_basis(s)
            out[lo:lo + CHUNK, :3, 3] = self._position(i, lam)
            out[lo:lo + CHUNK, :3, :3] = self._rotation(i, lam)
        return out

    def _position(self, i: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """p = C_i + sum_j l_j (C_{i+j} - C_{i+j-1}) for a basis (M, 3) (or its derivatives,
        then without C_i: see :meth:`evaluate_segments`)."""
        c = self.positions
        return (c[i] + lam[:, 0:1] * (c[i + 1] - c[i]) + lam[:, 1:2] * (c[i + 2] - c[i + 1])
                + lam[:, 2:3] * (c[i + 3] - c[i + 2]))

    def _rotation(self, i: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """R = Q_i Exp(l_1 d_1) Exp(l_2 d_2) Exp(l_3 d_3)."""
        r = self.rotations[i]
        for j in range(3):
            r = r @ so3_exp(lam[:, j:j + 1] * self.increments[i + j])
        return r

    def evaluate_segments(self, index: np.ndarray, u: np.ndarray) -> SplineState:
        """The pose and derivatives in segments ``index`` (M,) at ``u`` (M,) in [0, 1]
        (formulas in the module). u = 1 of segment i and u = 0 of segment i + 1 are the same
        time, seen from the left and from the right (tests compare them)."""
        index = np.asarray(index, dtype=np.int64)
        u = np.asarray(u, dtype=np.float64)
        if index.size and (index.min() < 0 or index.max() >= self.segments_count):
            raise SpecError(f"spline segment: must be in [0, {self.segments_count - 1}]")
        m = len(u)
        out = {name: np.empty((m, 3)) for name in (
            "position", "velocity", "acceleration", "omega_body", "omega_world", "alpha_body",
            "alpha_world")}
        rot = np.empty((m, 3, 3))
        dt = self.knot_ns / NS_PER_S
        c = self.positions
        qc = self.quaternions
        inc = self.increments
        for lo in range(0, m, CHUNK):
            sl = slice(lo, lo + CHUNK)
            i = index[sl]
            lam, d1, d2 = cumulative_basis(u[sl])
            four = c[i[:, None] + np.arange(4)]  # (M, 4, 3)
            e = np.diff(four, axis=1)  # (M, 3, 3): C_{i+j} - C_{i+j-1}
            out["position"][sl] = four[:, 0] + np.einsum("mj,mjk->mk", lam, e)
            out["velocity"][sl] = np.einsum("mj,mjk->mk", d1, e) / dt
            out["acceleration"][sl] = np.einsum("mj,mjk->mk", d2, e) / (dt * dt)
            # the rotation recursion on quaternions, one array per component (contiguous)
            q = tuple(np.ascontiguousarray(qc[i].T))
            incs = np.ascontiguousarray(np.transpose(inc[i[:, None] + np.arange(3)], (1, 2, 0)))
            zero = np.zeros(len(i))
            w: Vec = (zero, zero, zero)
            wd: Vec = (zero, zero, zero)
            for j in range(3):
                d = tuple(incs[j])
                a = _qexp(tuple(lam[:, j] * d[k] for k in range(3)))
                q = _qmul(q, a)
                rate = tuple((d1[:, j] / dt) * d[k] for k in range(3))
                accel = tuple((d2[:, j] / (dt * dt)) * d[k] for k in range(3))
                w = _add(_rotate_inverse(a, w), rate)  # A^T w + l' d
                wd = _add(_add(_rotate_inverse(a, wd), accel), _cross(w, rate))
            rot[sl] = _qmatrix(q)
            out["omega_body"][sl] = np.stack(w, axis=1)
            out["alpha_body"][sl] = np.stack(wd, axis=1)
            out["omega_world"][sl] = np.stack(_rotate(q, w), axis=1)
            out["alpha_world"][sl] = np.stack(_rotate(q, wd), axis=1)
        return SplineState(rotation=rot, **out)


# --------------------------------------------------------------------------- fitting


def _check_stamps(stamps_ns: np.ndarray | Sequence[int], where: str) -> np.ndarray:
    """Integer ns stamps (M,) increasing strictly, M >= 2; SpecError naming ``where``."""
    t = np.asarray(stamps_ns)
    if t.ndim != 1 or t.dtype.kind not in "iu":
        raise SpecError(f"{where}: timestamps must be a list of integer nanoseconds")
    if len(t) < 2:
        raise SpecError(f"{where}: at least 2 poses are needed to fit a spline, got {len(t)}")
    t = t.astype(np.int64)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        k = int(bad[0]) + 1
        raise SpecError(f"{where}: timestamps must increase strictly; pose {k} at {int(t[k])} ns "
                        f"follows {int(t[k - 1])} ns")
    return t


def _check_knot(knot_ns: int) -> int:
    """``knot_ns`` as a positive int; SpecError naming it otherwise."""
    if isinstance(knot_ns, bool) or not isinstance(knot_ns, int | np.integer) or knot_ns <= 0:
        raise SpecError(f"knot_ns: must be an integer number of nanoseconds > 0, got "
                        f"{knot_ns!r}")
    return int(knot_ns)


def fit_poses(stamps_ns: np.ndarray | Sequence[int], poses: np.ndarray | Sequence[np.ndarray],
              knot_ns: int, *, iterations: int = 10, where: str = "poses") -> PoseSpline:
    """The spline of knot spacing ``knot_ns`` closest to poses T_world_body (M, 4, 4) at
    strictly increasing integer ``stamps_ns`` (M,), M >= 2, by least squares.

    The curve starts at stamps[0] and has ceil((stamps[-1] - stamps[0]) / knot_ns) segments (it
    ends at or after the last stamp). Positions: linear least squares,

        min sum_s |p(t_s) - p_s|^2 + POSITION_SMOOTHING sum_j |C_{j-1} - 2 C_j + C_{j+1}|^2,

    solved once (sparse normal equations). Rotations: the control rotations start at the
    sample rotation nearest each control point's time (Q_j belongs to t_0 + (j - 1) dt), then
    Gauss-Newton (damped by ROTATION_DAMPING) on min sum_s |Log(R_s^T R(t_s))|^2 with the
    updates Q_j <- Q_j Exp(delta_j); the Jacobian is by central differences, four control
    points apart at once (a sample sees four consecutive control points, so perturbing every
    fourth one moves each sample through exactly one), ``iterations`` at most, stopping when
    the largest update is below 1e-12 rad. The result does not pass exactly through the poses
    (:func:`pose_residuals`)."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    t = _check_stamps(stamps_ns, where)
    knot = _check_knot(knot_ns)
    p = np.asarray(poses, dtype=np.float64)
    if p.shape != (len(t), 4, 4) or not np.all(np.isfinite(p)):
        raise SpecError(f"{where}: must be {len(t)} finite 4x4 poses, got shape {p.shape}")
    start = int(t[0])
    segments = max(1, -(-(int(t[-1]) - start) // knot))
    n = segments + 3
    index, rem = np.divmod(t - start, knot)
    last = index >= segments
    index = np.where(last, segments - 1, index)
    u = np.where(last, 1.0, rem / knot)
    lam, _, _ = cumulative_basis(u)
    # positions: the plain basis B_0..B_3 from the cumulative one
    basis = np.stack([1 - lam[:, 0], lam[:, 0] - lam[:, 1], lam[:, 1] - lam[:, 2], lam[:, 2]],
                     axis=1)
    m = len(t)
    rows = np.repeat(np.arange(m), 4)
    cols = (index[:, None] + np.arange(4)).ravel()
    a = sparse.csr_matrix((basis.ravel(), (rows, cols)), shape=(m, n))
    diff2 = sparse.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(n - 2, n))
    normal = (a.T @ a + POSITION_SMOOTHING * (diff2.T @ diff2)).tocsc()
    control_p = np.column_stack([spsolve(normal, a.T @ p[:, :3, 3][:, k]) for k in range(3)])
    # rotations: start at the nearest sample, then Gauss-Newton
    control_t = start + (np.arange(n) - 1) * knot
    nearest = np.clip(np.searchsorted(t, control_t), 0, m - 1)
    before = np.clip(nearest - 1, 0, m - 1)
    nearest = np.where(np.abs(t[before] - control_t) < np.abs(t[nearest] - control_t),
                       before, nearest)
    measured_t = np.transpose(p[:, :3, :3], (0, 2, 1))  # R_s^T
    control_r = p[nearest, :3, :3].copy()

    def residuals(rot: np.ndarray) -> np.ndarray:
        spline = PoseSpline(start, knot, control_p, rot)
        return so3_log(measured_t @ spline._rotation(index, lam))

    eps = 1e-6
    for _ in range(iterations):
        r0 = residuals(control_r)
        jac_rows, jac_cols, jac_vals = [], [], []
        for colour in range(4):
            which = np.arange(n) % 4 == colour
            seen = index + (colour - index) % 4  # the control point of this colour per sample
            for axis in range(3):
                step = np.zeros((n, 3))
                step[which, axis] = eps
                plus = residuals(control_r @ so3_exp(step))
                minus = residuals(control_r @ so3_exp(-step))
                deriv = (plus - minus) / (2 * eps)  # (m, 3)
                jac_rows.append((np.arange(m)[:, None] * 3 + np.arange(3)).ravel())
                jac_cols.append(np.repeat(seen * 3 + axis, 3))
                jac_vals.append(deriv.ravel())
        jac = sparse.csr_matrix((np.concatenate(jac_vals),
                                 (np.concatenate(jac_rows), np.concatenate(jac_cols))),
                                shape=(3 * m, 3 * n))
        lhs = (jac.T @ jac + ROTATION_DAMPING * sparse.identity(3 * n)).tocsc()
        delta = -spsolve(lhs, jac.T @ r0.ravel()).reshape(n, 3)
        control_r = control_r @ so3_exp(delta)
        if np.abs(delta).max() < 1e-12:
            break
    # re-orthonormalise against the drift of repeated products
    uu, _, vt = np.linalg.svd(control_r)
    control_r = uu @ vt
    return PoseSpline(start, knot, control_p, control_r)


def pose_residuals(spline: PoseSpline, stamps_ns: np.ndarray | Sequence[int],
                   poses: np.ndarray | Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(position error m (M,), rotation error rad (M,)) of the spline against poses
    T_world_body at integer times: |p(t) - p_s| and |Log(R_s^T R(t))|."""
    p = np.asarray(poses, dtype=np.float64)
    got = spline.poses(np.asarray(stamps_ns))
    dp = np.linalg.norm(got[:, :3, 3] - p[:, :3, 3], axis=1)
    dr = np.linalg.norm(so3_log(np.transpose(p[:, :3, :3], (0, 2, 1)) @ got[:, :3, :3]),
                        axis=1)
    return dp, dr


def waypoint_poses(waypoints: Sequence[Waypoint], step_ns: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns, T_world_cam) of render/trajectory.py's C1 look-at interpolation of
    ``waypoints`` sampled every ``step_ns`` from the first waypoint, plus the waypoints' own
    times (so the samples hold every waypoint exactly)."""
    from omnisynth.render.poses import look_at
    from omnisynth.render.trajectory import hermite

    times = np.array([w.time for w in waypoints], dtype=np.float64)
    stamps = np.round(times * NS_PER_S).astype(np.int64)
    grid = np.arange(stamps[0], stamps[-1], step_ns, dtype=np.int64)
    t_ns = np.union1d(grid, stamps)
    t_s = times[0] + (t_ns - stamps[0]) / NS_PER_S
    t_s[np.searchsorted(t_ns, stamps)] = times  # the waypoints' own times, exactly
    curves = [hermite(times, np.array([getattr(w.view, name) for w in waypoints]), t_s)
              for name in ("origin", "target", "up")]
    out = np.empty((len(t_ns), 4, 4))
    for k in range(len(t_ns)):
        origin, target, up = (c[k] for c in curves)
        forward = target - origin
        if np.linalg.norm(forward) < 1e-9 or np.linalg.norm(np.cross(forward, up)) < 1e-9:
            raise SpecError(f"waypoints: at {t_s[k]:.6g} s the interpolated origin, target and "
                            "up do not define a frame (move the waypoints' targets or up)")
        out[k] = look_at(LookAt(origin=origin, target=target, up=up))
    return t_ns, out


def fit_waypoints(waypoints: Sequence[Waypoint], knot_ns: int, samples_per_knot: int = 4
                  ) -> PoseSpline:
    """The spline (T_world_cam) fitted by :func:`fit_poses` to render/trajectory.py's C1
    look-at interpolation of ``waypoints`` (at least 2, times strictly increasing, seconds),
    sampled ``samples_per_knot`` times a knot. The interpolation passes through the waypoints
    with an acceleration that jumps at them; the C2 spline smooths the jumps, so it passes
    near the waypoints, not through them (:func:`pose_residuals`; finer knots come closer)."""
    if len(waypoints) < 2:
        raise SpecError(f"waypoints: at least 2 are needed, got {len(waypoints)}")
    times = [w.time for w in waypoints]
    if not all(math.isfinite(x) for x in times):
        raise SpecError("waypoints.time: must be finite seconds")
    for k in range(1, len(times)):
        if times[k] <= times[k - 1]:
            raise SpecError(f"waypoints[{k}].time: must be greater than waypoints[{k - 1}]"
                            f".time = {times[k - 1]:g} s, got {times[k]:g} s")
    knot = _check_knot(knot_ns)
    if isinstance(samples_per_knot, bool) or not isinstance(samples_per_knot, int) \
            or not 1 <= samples_per_knot <= 1000:
        raise SpecError(f"samples_per_knot: must be an integer in [1, 1000], got "
                        f"{samples_per_knot!r}")
    stamps, poses = waypoint_poses(waypoints, max(1, knot // samples_per_knot))
    return fit_poses(stamps, poses, knot, where="waypoints")
