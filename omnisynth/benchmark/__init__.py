"""The benchmark: every calibrator on every dataset of a suite, judged against the truth.

:mod:`~omnisynth.benchmark.suite` reads a suite (lenses, targets, conditions, seeds),
:mod:`~omnisynth.benchmark.runner` renders what is missing and runs the calibrators (reusing
every dataset and result already there), :mod:`~omnisynth.benchmark.leaderboard` aggregates
over the seeds and :mod:`~omnisynth.benchmark.plots` draws the figures. :func:`run_benchmark`
is what ``omnisynth benchmark`` runs; it writes ``leaderboard.json``, ``leaderboard.md`` and
the plots into ``out``, staged: the previous run's leaderboard files are removed before any
work (``leaderboard.md`` first), the new ones are written into ``out/.leaderboard-staging``
and renamed into ``out`` only when all of them are complete (``leaderboard.md`` last). So a
run that fails or is interrupted leaves no leaderboard rather than an older one looking
current, and a leaderboard.md is always beside its own JSON and plots; the datasets and
results it was made from stay, and the next run makes it again from them.

A suite with realism axes adds leaderboard.json's ``realism`` (leaderboard.realism), a
"Realism" section of leaderboard.md and one ``realism_<axis>.png`` per axis.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

from omnisynth.benchmark.leaderboard import leaderboard, markdown, realism
from omnisynth.benchmark.plots import figures
from omnisynth.benchmark.runner import BenchmarkProgress, external_results, run_suite
from omnisynth.benchmark.suite import APERTURE_SPP_FLOOR, Strength, Suite, SuiteError, load_suite
from omnisynth.core.reporting import write_json

__all__ = ["BenchmarkProgress", "Suite", "SuiteError", "load_suite", "run_benchmark"]

LEADERBOARD = "leaderboard.md"
LEADERBOARD_FILES = ("leaderboard.json", "projection_difference.png", "success.png",
                     "time.png", "honesty.png", LEADERBOARD)
"""Every file of a leaderboard, leaderboard.md (what a reader opens) last (and one
``realism_<axis>.png`` per realism axis)."""
STAGING = ".leaderboard-staging"
REALISM_PLOTS = "realism_*.png"


def withdraw_leaderboard(out: Path) -> None:
    """Remove the leaderboard files of an earlier run (leaderboard.md first) and a staging
    folder an interrupted run left: from here until the new one is complete, none is shown."""
    for name in (LEADERBOARD, *LEADERBOARD_FILES[:-1]):
        path = out / name
        if path.is_symlink() or path.is_file():
            path.unlink()
    for path in sorted(out.glob(REALISM_PLOTS)):
        if path.is_symlink() or path.is_file():
            path.unlink()
    staging = out / STAGING
    if staging.is_symlink():
        staging.unlink()
    elif staging.exists():
        shutil.rmtree(staging)


def publish_leaderboard(out: Path, staging: Path, names: list[str]) -> None:
    """Rename the complete files of ``staging`` into ``out``, leaderboard.md last, then remove
    the staging folder."""
    for name in sorted(names, key=lambda n: n == LEADERBOARD):
        os.replace(staging / name, out / name)
    shutil.rmtree(staging, ignore_errors=True)


def strength_text(strength: Strength) -> str:
    """What a realism strength does, in one line: its description, else its overrides and
    image transform."""
    if strength.description:
        return strength.description
    parts = [f"{table} {json.dumps(value, sort_keys=True)}"
             for table, value in strength.overrides.items()]
    if strength.image is not None:
        if strength.image.blur_sigma_px:
            parts.append(f"image Gaussian blur sigma {strength.image.blur_sigma_px:g} px "
                         "(stand-in for defocus)")
        if strength.image.jpeg_quality is not None:
            parts.append(f"image JPEG quality {strength.image.jpeg_quality}")
    return "; ".join(parts)


def undersampled_note(spp: int) -> str:
    """The leaderboard's warning on a strength rendered through an aperture at ``spp`` <
    APERTURE_SPP_FLOOR (suite.py's module docstring)."""
    return (f"aperture sampled by {spp} rays per pixel (fewer than {APERTURE_SPP_FLOOR}): "
            "these rows carry the path tracer's noise over each circle of confusion, not only "
            "the blur")


def realism_axes(suite: Suite) -> list[dict[str, Any]]:
    """The suite's realism axes for the leaderboard: per axis its strengths ("none" first:
    the scenario's own datasets), each with what it does (and :func:`undersampled_note`
    where the suite says so), its spp and its dataset names."""
    around = suite.scenario(suite.realism.scenario)
    around_spp = suite.spec(around, suite.seeds[0]).render.spp
    items = suite.realism_items()
    axes = []

    def what(strength: Strength) -> str:
        spp = suite.aperture_undersampled(strength)
        text = strength_text(strength)
        return text if spp is None else f"{text}; {undersampled_note(spp)}"

    for axis in suite.realism.axes:
        strengths = [{"name": "none", "what": f"scenario {around.name} as rendered",
                      "overrides": {}, "image": None, "spp": around_spp,
                      "datasets": [suite.dataset_name(around, seed) for seed in suite.seeds]}]
        strengths += [{"name": s.name, "what": what(s),
                       "overrides": dict(s.overrides),
                       "image": None if s.image is None else s.image.record(),
                       "spp": suite.strength_spec(s).render.spp,
                       "datasets": [i.name for i in items
                                    if i.axis == axis.name and i.strength.name == s.name]}
                      for s in axis.strengths]
        axes.append({"name": axis.name, "strengths": strengths})
    return axes


def run_benchmark(suite: Suite, out: Path, extra: dict[str, Path] | None = None,
                  executor: object = None, progress: BenchmarkProgress | None = None
                  ) -> dict[str, Any]:
    """Run ``suite`` into ``out`` (an existing, locked folder); returns leaderboard.json's
    content. ``extra``: NAME -> folder of results made elsewhere (extra rows)."""
    start = time.perf_counter()
    extra = extra or {}
    withdraw_leaderboard(out)
    outcomes, results = run_suite(suite, out, executor=executor, progress=progress)
    for dataset, rows in external_results(extra, outcomes).items():
        results[dataset].update(rows)
    scenarios = [{"name": s.name, "lens": s.lens, "target": s.target, "views": s.views,
                  "off_axis_deg": s.off_axis_deg, "noise": s.noise,
                  "datasets": [suite.dataset_name(s, seed) for seed in suite.seeds]}
                 for s in suite.scenarios]
    board = leaderboard(suite.name, scenarios, [*suite.calibrators, *extra], results)
    board["datasets"] = [{"name": o.name, "status": o.status, "reason": o.reason,
                          "views_observed": o.views_observed} for o in outcomes]
    board["detector"] = suite.detector
    if suite.realism is not None:
        board["realism_scenario"] = suite.realism.scenario
        board["realism_detectors"] = list(suite.realism.detectors)
        board["realism"] = realism(realism_axes(suite), board["calibrators"], results,
                                   {o.name: o.detectors for o in outcomes if o.detectors})
    staging = out / STAGING
    staging.mkdir()
    plots = figures(staging, board)
    wall = time.perf_counter() - start
    board["wall_seconds"] = wall
    board["plots"] = plots
    write_json(staging / "leaderboard.json", board)
    (staging / LEADERBOARD).write_text(markdown(board, wall, plots))
    publish_leaderboard(out, staging, ["leaderboard.json", *plots, LEADERBOARD])
    return board
