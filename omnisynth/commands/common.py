"""What every subcommand shares: exit statuses, argument types, calibration progress."""

from __future__ import annotations

import argparse
from typing import Any

from omnisynth.core.progress import progress_bar, say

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


class CalibrationProgress:
    """The progress of detection, then calibration (validate's and calibrate's): a detecting
    bar, opened by :meth:`detected` when its work first shows; a calibrating bar, opened when
    the first calibrator starts (closing the detecting one); one line per finished
    calibration, ``calibrator NAME: ok, xi = ..., rms ...`` or ``calibrator NAME: failed
    (reason)``. ``running`` is the calibrator being run (for its iteration lines)."""

    def __init__(self, calibrators: int) -> None:
        self.calibrators = calibrators
        self.bars: dict[str, Any] = {}
        self.running = ""

    def detected(self, total: int, unit: str, done: int = 1) -> None:
        """``done`` more of ``total`` items detected."""
        if "detecting" not in self.bars:
            self.bars["detecting"] = progress_bar(total=total, desc="detecting", unit=unit)
        self.bars["detecting"].update(done)

    @property
    def detecting(self) -> bool:
        return "detecting" in self.bars

    def started(self, name: str, n_views: int) -> None:
        self.running = name
        if "calibrating" not in self.bars:
            if "detecting" in self.bars:  # detection is over: its bar closes first
                self.bars["detecting"].close()
            self.bars["calibrating"] = progress_bar(total=self.calibrators,
                                                    desc="calibrating", unit="calibrator")
        self.bars["calibrating"].set_postfix_str(f"{name} ({n_views} views)")

    def done(self, result: Any) -> None:
        camera = result.camera
        xi = getattr(camera, "xi", None)
        if camera is None:
            detail = f" ({result.reason})"
        else:
            detail = (f", xi = {xi:.4f}" if xi is not None else "") + (
                f", rms {result.rms_px:.3f} px" if result.rms_px is not None else "")
        say(f"calibrator {result.name}: {result.status}{detail}")
        self.bars["calibrating"].update(1)

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()
