"""Frame timestamps for exports. A sequence (``views.mode = "trajectory"``) has its own: each
frame's ``timestamp_ns``, used as it is when the first is at least MIN_START_NS, else shifted
by ``start_ns`` (a trajectory that starts at 0 s gets EuRoC-like stamps). Other datasets' frames
are views, not a sequence, so each is given a time on a fixed clock:

    t_k = start_ns + round(k * 1e9 / rate_hz)        (nanoseconds, frame k = 0, 1, ...)

The default start, 1e18 ns (2001-09-09), gives the 19-digit stamps of EuRoC recordings;
Kalibr's bag creator needs at least 10 digits (it splits the file name's last 9 digits off as
nanoseconds) and ROS treats a zero stamp as "latest", so small starts are refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

DEFAULT_START_NS = 10**18
DEFAULT_RATE_HZ = 20.0
MIN_START_NS = 10**9
"""Smallest start: one second, the first stamp with 10 digits (see the module docstring)."""


class TimingError(ValueError):
    """A clock setting is out of range; the message names the flag."""


@dataclass(frozen=True)
class Clock:
    """``rate_hz`` frames a second from ``start_ns``."""

    rate_hz: float = DEFAULT_RATE_HZ
    start_ns: int = DEFAULT_START_NS

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1e-3 <= self.rate_hz <= 1e6):
            raise TimingError(f"--rate: must be a frame rate in [0.001, 1e6] Hz, got "
                              f"{self.rate_hz}")
        if not MIN_START_NS <= self.start_ns <= 4 * 10**18:
            raise TimingError(f"--start-ns: must be in [{MIN_START_NS}, 4e18] ns, got "
                              f"{self.start_ns}")

    def stamps(self, n: int) -> list[int]:
        """The n frames' timestamps, nanoseconds."""
        return [self.start_ns + round(k * 1e9 / self.rate_hz) for k in range(n)]


def frame_stamps(frames: list[dict], clock: Clock) -> tuple[list[int], float]:
    """(timestamps in ns, frame rate in Hz) of a dataset's frames (see the module): a
    sequence's own stamps (rate: 1e9 / the median interval), else ``clock``'s."""
    own = [f.get("timestamp_ns") for f in frames]
    if not own or not all(isinstance(t, int) and not isinstance(t, bool) for t in own):
        return clock.stamps(len(frames)), clock.rate_hz
    shift = 0 if own[0] >= MIN_START_NS else clock.start_ns
    stamps = [shift + t for t in own]
    gaps = sorted(b - a for a, b in zip(stamps, stamps[1:], strict=False))
    rate = 1e9 / gaps[len(gaps) // 2] if gaps and gaps[len(gaps) // 2] > 0 else clock.rate_hz
    return stamps, rate
