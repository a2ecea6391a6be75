"""A test hook that fails the process at a chosen write: proves that no kill loses data.

Every write and rename of a dataset file calls :func:`checkpoint` first. When the
environment variable ``OMNISYNTH_FAULT`` is ``ACTION:N``, the N-th checkpoint (1-based) of the
process does ACTION instead of returning:

* ``kill``: ``os._exit(137)`` at once, like ``kill -9`` (no cleanup, no ``finally``);
* ``enospc``: raise ``OSError(ENOSPC)``, as a full disk does.

Unset (the normal case) it costs one dictionary lookup. ``OMNISYNTH_FAULT_LOG=PATH`` appends
each checkpoint's name to PATH, so a test can count them.
"""

from __future__ import annotations

import errno
import os

_count = 0


def checkpoint(event: str) -> None:
    """Mark a point where the process may die (``event`` names the write, for the log)."""
    global _count
    spec = os.environ.get("OMNISYNTH_FAULT")
    log = os.environ.get("OMNISYNTH_FAULT_LOG")
    if spec is None and log is None:
        return
    _count += 1
    if log:
        with open(log, "a") as fh:
            fh.write(f"{_count} {event}\n")
    if spec is None:
        return
    action, _, at = spec.partition(":")
    if not at.isdigit() or int(at) != _count:
        return
    if action == "kill":
        os._exit(137)
    if action == "enospc":
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), event)


def reset() -> None:
    """Start counting checkpoints from zero again (for in-process tests)."""
    global _count
    _count = 0
