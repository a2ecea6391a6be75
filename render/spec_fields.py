"""Readers of TOML fields that check what they read: tables, numbers, integers, vectors.

Each reader returns the value or raises :class:`SpecError` naming the field (``where``, such as
``views.distance`` or ``targets[0].position[2]``) and the allowed range: numbers must be finite
and in [lo, hi] (or (lo, hi] with ``lo_open``), booleans are not numbers, a vector's components
lie within +-COORDINATE_LIMIT. The spec (render/spec.py), the navigation's and the benchmark's
settings read their tables with them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from omnisynth.core.progress import ProgressCallback
from omnisynth.core.reporting import shown


class SpecError(ValueError):
    """A specification value is wrong; the message names the field and the allowed range."""


def take_table(table: Any, where: str, allowed: Mapping[str, Any]) -> dict[str, Any]:
    """Check that ``table`` is a table whose keys are all in ``allowed``; fill defaults.

    ``allowed`` maps a key to its default; ``...`` marks a required key.
    """
    if not isinstance(table, Mapping):
        raise SpecError(f"{where}: expected a table, got {type(table).__name__}")
    unknown = sorted(map(repr, set(table) - set(allowed)))
    if unknown:
        raise SpecError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                        f"allowed: {', '.join(sorted(allowed))}")
    out = {}
    for key, default in allowed.items():
        if key in table:
            out[key] = table[key]
        elif default is ...:
            raise SpecError(f"{where}.{key}: required")
        else:
            out[key] = default
    return out


def number_field(value: Any, where: str, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if ok:
        try:
            value = float(value)
        except OverflowError:  # an integer beyond the float range
            value, ok = math.inf, False
        ok = (ok and math.isfinite(value) and (value > lo if lo_open else value >= lo)
              and value <= hi)
    if not ok:
        bracket = "(" if lo_open else "["
        raise SpecError(f"{where}: must be a number in {bracket}{lo}, {hi}], got {shown(value)}")
    return value


def integer_field(value: Any, where: str, lo: int, hi: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (
            hi is not None and value > hi):
        raise SpecError(f"{where}: must be an integer in [{lo}, {hi if hi else 'inf'}], "
                        f"got {shown(value)}")
    return value


COORDINATE_LIMIT = 1e6
"""Largest magnitude of a vector's component in a spec (metres or degrees): a scene a thousand
kilometres across is a typo, and squaring 1e154 overflows a float."""


def vector_field(value: Any, where: str, n: int) -> np.ndarray:
    """A list of ``n`` numbers, each within +-COORDINATE_LIMIT."""
    if not isinstance(value, list | tuple) or len(value) != n:
        raise SpecError(f"{where}: must be a list of {n} numbers, got {shown(value)}")
    return np.array([number_field(v, f"{where}[{i}]", -COORDINATE_LIMIT, COORDINATE_LIMIT)
                     for i, v in enumerate(value)])


PROGRESS_AFTER = {"views": 3000, "tum": 50_000, "waypoints": 20_000, "truth": 1500}
"""Steps after which a loop a spec makes long shows progress, by loop: attempts at placing a
random view (about 0.3 ms each here), TUM lines read (about 15 us), waypoint frames
interpolated (about 20 us), frames whose truth is computed (about 0.6 ms): about a second of
work each. A count, not a time, so what a spec prints does not depend on the machine's load
(the tests compare stderr)."""


class LoopProgress(ProgressCallback):
    """Progress of a loop whose length a spec sets: nothing for its first
    ``PROGRESS_AFTER[loop]`` steps, then omnisynth.core.progress's bar (a live bar on a
    terminal, a plain line a tenth of the way in a file) on stderr. ``update(done, status)``
    after each step (``done``: the count shown, of ``total``); ``close()`` at the end (a
    context manager closes it)."""

    def __init__(self, loop: str, desc: str, total: int | None, unit: str) -> None:
        super().__init__(desc, unit)
        self.after, self.total, self.steps = PROGRESS_AFTER[loop], total, 0

    def update(self, done: int, status: str | None = None) -> None:
        """One more step, ``done`` of ``total`` so far (``status`` shown after the count)."""
        self.steps += 1
        if self.bar is not None or self.steps > self.after:
            self(done, self.total, status)


def rotation_xyz(degrees: np.ndarray) -> np.ndarray:
    """R = Rz Ry Rx for XYZ Euler angles in degrees (rotate about x first)."""
    ax, ay, az = np.radians(degrees)
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


RIGID_TOLERANCE = 1e-6
"""How far a spec's 4 x 4 pose may be from rigid (max |R^T R - I| of its rotation block, and of
its last row from (0, 0, 0, 1)): a matrix printed with 7 or more digits passes, a typo does
not."""


def rigid_transform_field(rows: Any, where: str) -> np.ndarray:
    """A rigid transform given as 4 rows of 4 numbers (a rotation block with R^T R = I to
    RIGID_TOLERANCE and det +1, last row 0 0 0 1); SpecError naming ``where`` otherwise."""
    if not isinstance(rows, list) or len(rows) != 4:
        raise SpecError(f"{where}: must be 4 rows of 4 numbers, got {shown(rows)}")
    pose = np.array([vector_field(r, f"{where}[{i}]", 4) for i, r in enumerate(rows)])
    rotation = pose[:3, :3]
    off = max(float(np.abs(rotation.T @ rotation - np.eye(3)).max()),
              float(np.abs(pose[3] - [0, 0, 0, 1]).max()))
    det = float(np.linalg.det(rotation))
    if off > RIGID_TOLERANCE or det <= 0:
        fault = f"off by {off:.3g}" if off > RIGID_TOLERANCE else f"det {det:.3g} (a reflection)"
        raise SpecError(f"{where}: must be a rigid transform (a rotation block with R^T R = I "
                        f"to {RIGID_TOLERANCE:g} and det +1, last row 0 0 0 1); it is {fault}")
    return pose


def euler_pose_field(position: Any, rotation_deg: Any, where: str) -> np.ndarray:
    """T from ``position`` (metres) and ``rotation_deg`` (XYZ Euler degrees, rotation_xyz),
    each a list of 3 numbers (SpecError naming ``where.position`` / ``where.rotation_deg``)."""
    pose = np.eye(4)
    pose[:3, :3] = rotation_xyz(vector_field(rotation_deg, f"{where}.rotation_deg", 3))
    pose[:3, 3] = vector_field(position, f"{where}.position", 3)
    return pose
