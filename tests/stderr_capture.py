"""What a fresh ``omnisynth`` process would print on stderr, for in-process command tests."""

from __future__ import annotations

import contextlib
import io
import sys
import warnings


@contextlib.contextmanager
def printed_warnings(err: io.StringIO | None = None):
    """Record the warnings a fresh ``omnisynth`` process would print on stderr (Python's
    default filters: each location once, deprecations hidden) and write them to ``err``
    (default: sys.stderr, which capsys captures): pytest would otherwise keep them off
    stderr and hide extra lines the shell shows."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning,
                         ResourceWarning):
            warnings.filterwarnings("ignore", category=category)
        try:
            yield
        finally:
            seen = set()
            for w in caught:
                key = (w.category, str(w.message), w.filename, w.lineno)
                if key not in seen:
                    seen.add(key)
                    (err or sys.stderr).write(warnings.formatwarning(
                        w.message, w.category, w.filename, w.lineno, w.line))
