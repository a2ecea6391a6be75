"""The calibrators by name, found without a hand-kept list, and how they are run.

Every module or package of :mod:`omnisynth.validate.calibrators` other than this one and
:mod:`~omnisynth.validate.calibrators.base` is imported once, on first use, and its
``CALIBRATORS`` tuple read (as Mitsuba's plugin folders are scanned): adding a back end is
adding one file (docs/DESIGN.md §5, "A calibrator"). :func:`run` times one calibrator and
turns the numerical errors of its libraries into a failed result; :func:`run_all` runs several,
each after the calibrator it starts from.
"""

from __future__ import annotations

import functools
import importlib
import pkgutil
import time
from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import cv2
import numpy as np

from omnisynth.core import workers
from omnisynth.validate.calibrators.base import LOSSES, CalibrationInput, Calibrator
from omnisynth.validate.records import CalibrationResult

PACKAGE = "omnisynth.validate.calibrators"
NOT_BACK_ENDS = ("base", "registry")
"""Modules of the package that hold no calibrator."""


@functools.cache
def calibrators() -> dict[str, Calibrator]:
    """Every calibrator by name, in the order of their modules' names (each module's own
    order within it); a name declared twice is an error."""
    package = importlib.import_module(PACKAGE)
    found: dict[str, Calibrator] = {}
    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda m: m.name):
        if info.name in NOT_BACK_ENDS or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{PACKAGE}.{info.name}")
        for calibrator in getattr(module, "CALIBRATORS", ()):
            if calibrator.name in found:
                raise RuntimeError(f"calibrator {calibrator.name!r} is declared twice "
                                   f"(again in {module.__name__})")
            found[calibrator.name] = calibrator
    return found


def names() -> list[str]:
    """Every calibrator's name."""
    return list(calibrators())


def get(name: str, flag: str = "--calibrator") -> Calibrator:
    """The calibrator ``name``, or KeyError naming the flag and the known names."""
    known = calibrators()
    if name not in known:
        raise KeyError(f"{flag}: unknown {name!r}; known: {', '.join(known)}")
    return known[name]


def run(name: str, given: CalibrationInput) -> CalibrationResult:
    """Run calibrator ``name`` on ``given``, timed; any numerical error of OpenCV, numpy or
    our solver is a failed result. A calibrator that needs images fails without a dataset,
    and one that starts from another fails without that one's result."""
    calibrator = get(name)
    if given.loss not in LOSSES:
        raise ValueError(f"--loss: must be one of {', '.join(LOSSES)}, got {given.loss!r}")
    start = time.perf_counter()
    if calibrator.needs_images and given.dataset is None:
        result = CalibrationResult(name=name, status="failed",
                                   reason="it needs the dataset's images; none were given")
    elif (first := calibrator.start_of(given.options)) is not None and first not in given.starts:
        result = CalibrationResult(name=name, status="failed",
                                   reason=f"it starts from {first}, which did not run")
    else:
        try:
            result = calibrator.calibrate(given)
        except (RuntimeError, ValueError, np.linalg.LinAlgError, cv2.error) as err:
            result = CalibrationResult(name=name, status="failed",
                                       reason=f"{type(err).__name__}: "
                                              f"{str(err).strip().splitlines()[-1]}")
    result.seconds = time.perf_counter() - start
    return result


def in_run_order(requested: list[str], options: Mapping[str, Any]) -> list[str]:
    """``requested`` with every calibrator's start placed before it (added where it is not
    requested, moved where it comes later), each name once."""
    order: list[str] = []

    def add(name: str, chain: tuple[str, ...]) -> None:
        if name in order:
            return
        if name in chain:
            raise ValueError(f"--calibrator: {' -> '.join((*chain, name))} start from each other")
        first = get(name).start_of(options)
        if first is not None:
            add(first, (*chain, name))
        order.append(name)

    for name in requested:
        add(name, ())
    return order


def run_all(requested: list[str], given: CalibrationInput,
            started: Callable[[str], None] | None = None,
            done: Callable[[CalibrationResult], None] | None = None,
            parallel: bool = False) -> dict[str, CalibrationResult]:
    """Every calibrator of ``requested`` and the ones they start from
    (:func:`in_run_order`), each given the results before it; ``started(name)`` and
    ``done(result)`` report progress (in the caller's thread, in run order).

    With ``parallel``, calibrators whose starts are done run side by side in the shared
    worker processes (:mod:`omnisynth.core.workers`), in waves: first those that start from
    none, then those that start from the first wave's, and so on. A calibrator that reads
    the images or reports its iterations (``given.progress``, which cannot cross to another
    process) runs in the caller, beside its wave. The results are a serial run's to
    rounding: each calibrator gets the same input and none depends on another's timing, but
    a worker adds with one BLAS and one OpenCV thread (measured: parameters within 1e-13
    relative on the default calibration dataset)."""
    order = in_run_order(requested, given.options)
    results: dict[str, CalibrationResult] = {}
    if not parallel or len(order) < 2:
        for name in order:
            if started:
                started(name)
            results[name] = run(name, replace(given, starts={**given.starts, **results}))
            if done:
                done(results[name])
        return results
    pending = list(order)
    while pending:
        wave = [n for n in pending if get(n).start_of(given.options) not in pending]
        pending = [n for n in pending if n not in wave]
        wave_input = replace(given, starts={**given.starts, **results})
        inline = [n for n in wave if get(n).needs_images and given.progress is not None]
        remote = [n for n in wave if n not in inline]
        for name in wave:
            if started:
                started(name)
        pool = workers.executor(WORKER_PRELOAD)
        futures = {n: pool.submit(run, n, replace(wave_input, progress=None)) for n in remote}
        finished = {n: run(n, wave_input) for n in inline}
        for name in wave:
            results[name] = finished[name] if name in finished else futures[name].result()
            if done:
                done(results[name])
    return {name: results[name] for name in order}


WORKER_PRELOAD = ("numpy", "scipy.optimize", "cv2", "omnisynth.validate.calibrators.registry",
                  "omnisynth.validate.calibrators.omnisynth",
                  "omnisynth.validate.calibrators.opencv_omnidir")
"""Modules the worker processes' server imports once (:func:`omnisynth.core.workers.executor`)."""
