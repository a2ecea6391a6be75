"""The ``omnisynth`` console script: a Ctrl-C even while the command line is being imported
ends with one line and exit status 130, never a traceback."""

from __future__ import annotations

import signal
import sys

EXIT_INTERRUPTED = 130


def entry() -> int:
    """Import the command line and run it (``[project.scripts]`` points here)."""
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
