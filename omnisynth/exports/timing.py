"""Frame timestamps for exports: a dataset's frames are views, not a sequence, so each is given
a time on a fixed clock.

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
