"""Ctrl-C that never lands inside Mitsuba: interrupts are deferred across native calls.

Python raises KeyboardInterrupt wherever the main thread happens to be. Inside a Mitsuba call
that is Python code called back from C++ (our sensor's ``sample_ray`` while Dr.Jit traces a
kernel), where the exception unwinds through native frames: tracebacks from deep inside
Mitsuba, or a process abort ("GIL is released"). So the command line installs
:func:`install`, and code that calls into Mitsuba wraps the call in :func:`native_section`:

* outside a section, Ctrl-C raises KeyboardInterrupt at once, as usual;
* inside one, the first Ctrl-C is remembered and raised when the section ends (a frame being
  rendered finishes first); a second Ctrl-C ends the process at once by the signal's default
  action (the shell reports status 130; finished frames stay, and the next run removes the
  temporary files).

Python runs signal handlers only between bytecodes of the main thread, so while a kernel runs
the first Ctrl-C is noticed when it returns.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager

_depth = 0
_pending = False
_installed = False
_received = False


def _handler(signum: int, frame: object) -> None:
    global _pending, _received
    _received = True
    if _depth == 0:
        raise KeyboardInterrupt
    _pending = True
    # A second Ctrl-C must work even while native code runs, where Python handlers wait for
    # the call to return: the kernel's default action (terminate) does not wait.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    sys.stderr.write("\nomnisynth: interrupt received; stopping when the current frame is "
                     "written (Ctrl-C again stops at once and loses that frame)\n")
    sys.stderr.flush()


def install() -> None:
    """Route SIGINT through the deferring handler (main thread only; idempotent)."""
    global _installed
    if not _installed:
        signal.signal(signal.SIGINT, _handler)
        _installed = True


def uninstall() -> None:
    """Restore Python's default SIGINT handling."""
    global _installed, _pending, _received
    if _installed:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _installed = _pending = _received = False


def received() -> bool:
    """True once a Ctrl-C reached the installed handler. A KeyboardInterrupt raised inside an
    import comes out as another exception: a RuntimeError when it lands in a class's
    ``__set_name__`` (a dataclass being defined), an ImportError when a native module was left
    half-registered; after a Ctrl-C, such a failure is the interrupt, not a bug."""
    return _received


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
        signal.signal(signal.SIGINT, _handler)
        raise KeyboardInterrupt
