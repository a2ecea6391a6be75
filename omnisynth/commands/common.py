"""What every subcommand shares: exit statuses and argument types."""

from __future__ import annotations

import argparse

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
"""A check the user asked for failed (--expect-xi missed, navigation did not arrive)."""
EXIT_USAGE = 2
"""The input was wrong: a one-line ``omnisynth: error: ...`` says which flag or field."""
EXIT_INTERRUPTED = 130


def resolution(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` -> (width, height)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def calibration_line(result: object) -> str:
    """One line for a calibration that has finished: ``calibrator NAME: ok, xi = ..., rms ...``
    or ``calibrator NAME: failed (reason)`` (validate's and calibrate's progress)."""
    camera = getattr(result, "camera", None)
    xi = getattr(camera, "xi", None)
    if camera is None:
        detail = f" ({result.reason})"
    else:
        detail = (f", xi = {xi:.4f}" if xi is not None else "") + (
            f", rms {result.rms_px:.3f} px" if result.rms_px is not None else "")
    return f"calibrator {result.name}: {result.status}{detail}"

