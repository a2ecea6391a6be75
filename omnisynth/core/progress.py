"""Progress of long work on stderr: a live bar on a terminal, plain lines in a file.

On a terminal, :func:`progress_bar` is a tqdm bar. When stderr is not a terminal (CI, a log
file, a pipe) it is a :class:`PlainProgress`: one line each time the work passes another tenth
of its total (every item when there are at most ten), one line when it closes, and no carriage
returns or cursor movements, so a log holds a few readable lines instead of one line of
redraws. :func:`say` prints a message above the bars (tqdm.write) or as a plain line.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any

from tqdm import tqdm

STEPS = 10
"""A plain progress reports each time done crosses another 1/STEPS of the total."""


def is_terminal(stream: IO[str]) -> bool:
    """True where ``stream`` is a terminal (a file, a pipe or a closed stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class PlainProgress:
    """The part of tqdm's interface the commands use, written as plain lines:
    ``desc: done/total unit (percent), elapsed s[, postfix]``."""

    def __init__(self, total: int | None = None, desc: str = "", unit: str = "it",
                 file: IO[str] | None = None) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.file = file if file is not None else sys.stderr
        self.n = 0
        self.postfix = ""
        self.start = time.monotonic()
        self.shown = -1  # the count last written
        self.closed = False

    def _due(self) -> bool:
        if self.total:
            if self.total <= STEPS:
                return True
            step = self.total / STEPS
            return int(self.n / step) > int(max(self.shown, 0) / step) or self.n >= self.total
        return self.n in (1, 2, 5) or (self.n >= 10 and str(self.n).strip("0") in ("1", "2",
                                                                                  "5"))

    def _line(self) -> str:
        count = f"{self.n}/{self.total}" if self.total else f"{self.n}"
        share = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        post = f", {self.postfix}" if self.postfix else ""
        return (f"{self.desc}: {count} {self.unit}{share}, "
                f"{time.monotonic() - self.start:.1f} s{post}")

    def _write(self) -> None:
        self.file.write(self._line() + "\n")
        self.file.flush()
        self.shown = self.n

    def update(self, n: int = 1) -> None:
        """``n`` more done; a line when another tenth of the total is passed (nothing for 0)."""
        if n <= 0:
            return
        self.n += n
        if self._due() and self.n != self.shown:
            self._write()

    def set_postfix_str(self, text: str) -> None:
        """Text shown after the count in the next line."""
        self.postfix = text

    def close(self) -> None:
        """A last line if the count moved since the last one."""
        if not self.closed and self.n != self.shown:
            self._write()
        self.closed = True

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(total: int | None = None, desc: str = "", unit: str = "it",
                 file: IO[str] | None = None, **tqdm_options: Any) -> tqdm | PlainProgress:
    """A tqdm bar where ``file`` (stderr by default) is a terminal, else a
    :class:`PlainProgress` (``tqdm_options`` apply to the bar only)."""
    stream = file if file is not None else sys.stderr
    if is_terminal(stream):
        return tqdm(total=total, desc=desc, unit=unit, file=stream, **tqdm_options)
    return PlainProgress(total=total, desc=desc, unit=unit, file=stream)


class ProgressCallback:
    """A ``progress(done, total[, status])`` callback for library code that reports counts:
    its bar (:func:`progress_bar`) opens at the first call, so nothing is shown before the work
    starts, moves to ``done`` and shows ``status``; :meth:`close` ends it (a context manager
    closes it on exit)."""

    def __init__(self, desc: str, unit: str = "it") -> None:
        self.desc, self.unit = desc, unit
        self.bar: tqdm | PlainProgress | None = None

    def __call__(self, done: int, total: int | None, status: str | None = None) -> None:
        if self.bar is None:
            self.bar = progress_bar(total=total, desc=self.desc, unit=self.unit)
        if status is not None:
            self.bar.set_postfix_str(status)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        """End the bar, if it opened."""
        if self.bar is not None:
            self.bar.close()

    def __enter__(self) -> ProgressCallback:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def say(message: str, file: IO[str] | None = None) -> None:
    """``message`` on its own line: above any live bar on a terminal, else plainly."""
    stream = file if file is not None else sys.stderr
    if is_terminal(stream):
        tqdm.write(message, file=stream)
    else:
        stream.write(message + "\n")
        stream.flush()
