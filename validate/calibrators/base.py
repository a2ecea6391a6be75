"""The calibrator interface: what every back end receives (:class:`CalibrationInput`), what it
declares (:class:`Calibrator`) and what it returns
(:class:`~omnisynth.validate.records.CalibrationResult`).

A back end is one module (or package) of :mod:`omnisynth.validate.calibrators` holding a
module-level ``CALIBRATORS`` tuple of :class:`Calibrator`; the registry
(:mod:`omnisynth.validate.calibrators.registry`) finds it by itself. A calibrator never raises
on bad data: a failure is a result with ``status = "failed"`` and the reason (the registry also
turns the numerical errors it knows into such a result).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.records import CalibrationResult, View

LOSSES = ("linear", "huber", "soft_l1", "cauchy", "arctan")
"""Robust losses by scipy's names; OpenCV's and mrcal's back ends have none and say so."""

IterationProgress = Callable[[int, float, int, float], None]
"""(iteration, residual RMS, pixels or residuals used, seconds) of an iterative calibrator."""


@dataclass(frozen=True)
class CalibrationInput:
    """Everything a calibrator may use.

    ``views``: the observed corners; ``width`` x ``height``: the image size in pixels;
    ``loss`` (one of :data:`LOSSES`) and ``loss_scale`` (pixels): the robust loss of solvers
    that have one; ``dataset``: the folder's images, camera response and truth where there is
    one (a calibrator that ``needs_images`` gets it); ``starts``: the results of the
    calibrators it starts from, by name; ``options``: calibrator settings by key (the command
    line's, e.g. ``photometric_start``); ``progress``: called per iteration by calibrators
    that iterate for long.
    """

    views: list[View]
    width: int
    height: int
    loss: str = "linear"
    loss_scale: float = 1.0
    dataset: Dataset | None = None
    starts: Mapping[str, CalibrationResult] = field(default_factory=dict)
    options: Mapping[str, Any] = field(default_factory=dict)
    progress: IterationProgress | None = None


@dataclass(frozen=True)
class Calibrator:
    """A back end as the registry knows it.

    ``name``: what ``--calibrator`` takes; ``summary``: one line for the documentation;
    ``calibrate(input) -> CalibrationResult``; ``needs_images``: it reads the dataset's images
    (it cannot run on corners alone); ``start(options) -> name | None``: the calibrator whose
    result it refines (run before it, once, and reported beside it); ``report_key`` and
    ``summarise(entries, options) -> dict | None``: an extra report.json section made from the
    calibrations' entries; ``markdown(report) -> lines``: its section of report.md.
    """

    name: str
    summary: str
    calibrate: Callable[[CalibrationInput], CalibrationResult]
    needs_images: bool = False
    start: Callable[[Mapping[str, Any]], str | None] | None = None
    report_key: str | None = None
    summarise: Callable[[dict[str, Any], Mapping[str, Any]], dict[str, Any] | None] | None = None
    markdown: Callable[[dict[str, Any]], list[str]] | None = None

    def start_of(self, options: Mapping[str, Any]) -> str | None:
        """The calibrator this one starts from under ``options``, or None."""
        return self.start(options) if self.start is not None else None


def too_few_views(name: str, views: list[View]) -> CalibrationResult | None:
    """The failed result of a calibrator given fewer than 3 views, else None."""
    if len(views) < 3:
        return CalibrationResult(name=name, status="failed",
                                 reason=f"only {len(views)} usable view(s); at least 3 needed")
    return None
