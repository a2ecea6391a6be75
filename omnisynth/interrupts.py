"""Ctrl-C that never lands inside Mitsuba: interrupts are deferred across native calls.

Python raises KeyboardInterrupt wherever the main thread happens to be. Inside a Mitsuba call
that is Python code called back from C++ (our sensor's ``sample_ray`` while Dr.Jit traces a
kernel), where the exception unwinds through native frames: tracebacks from deep inside
Mitsuba, or a process abort ("GIL is released"). So the command line installs
:func:`install`, and code that calls into Mitsuba wraps the call in :func:`native_section`:

* outside a section, Ctrl-C raises KeyboardInterrupt at once, as usual;
* inside one, the first Ctrl-C is remembered and raised when the section ends (a frame being
  rendered finishes first, and is written); a second Ctrl-C inside the section ends the
  process at once with one line and exit status 130 (finished frames stay, temporary files
  are removed by the next run).
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

EXIT_INTERRUPTED = 130

_depth = 0
_pending = False
_installed = False


def _handler(signum: int, frame: object) -> None:
    global _pending
    if _depth == 0:
        raise KeyboardInterrupt
    if _pending:
        sys.stderr.write("\nomnisynth: interrupted twice; stopped at once (finished frames "
                         "are kept, run the same command again to resume)\n")
        sys.stderr.flush()
        os._exit(EXIT_INTERRUPTED)
    _pending = True
    sys.stderr.write("\nomnisynth: interrupt received; stopping after the current native "
                     "call (press Ctrl-C again to stop at once)\n")
    sys.stderr.flush()


def install() -> None:
    """Route SIGINT through the deferring handler (main thread only; idempotent)."""
    global _installed
    if not _installed:
        signal.signal(signal.SIGINT, _handler)
        _installed = True


def uninstall() -> None:
    """Restore Python's default SIGINT handling."""
    global _installed, _pending
    if _installed:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _installed = _pending = False


@contextmanager
def native_section() -> Iterator[None]:
    """Defer Ctrl-C for the ``with`` block (re-entrant); raise it when the block ends."""
    global _depth, _pending
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
    if _depth == 0 and _pending:
        _pending = False
        raise KeyboardInterrupt
