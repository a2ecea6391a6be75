"""The ``omnisynth`` console script: a Ctrl-C even while the command line is being imported
ends with one line and exit status 130, never a traceback."""

from __future__ import annotations

import os
import signal
import sys

EXIT_INTERRUPTED = 130

OPENBLAS_THREAD_TIMEOUT = "16"
"""log2 of the CPU cycles an idle OpenBLAS thread (numpy's) spins before it sleeps: 2^16, some
25 microseconds, instead of OpenBLAS's 2^28 (0.1 s). Measured here: importing numpy, then
cv2, each left a thread spinning 60-90 ms of a core, and so did every threaded product, while
a render needs both cores; a 600x600 product is as fast either way (3.7 ms)."""


def quiet_idle_threads() -> None:
    """Set OpenBLAS's idle spin before numpy is loaded (a value the user set is kept)."""
    os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", OPENBLAS_THREAD_TIMEOUT)


def entry() -> int:
    """Import the command line and run it (``[project.scripts]`` points here)."""
    quiet_idle_threads()
    try:
        from omnisynth.commands import main

        status = main()
    except KeyboardInterrupt:  # before main() took over Ctrl-C (imports, argument parsing)
        print("omnisynth: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    # The work is done and reported: a Ctrl-C during the interpreter's exit must not turn the
    # status into "killed by SIGINT".
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return status


if __name__ == "__main__":
    raise SystemExit(entry())
