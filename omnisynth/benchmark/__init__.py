"""The benchmark: every calibrator on every dataset of a suite, judged against the truth.

:mod:`~omnisynth.benchmark.suite` reads a suite (lenses, targets, conditions, seeds),
:mod:`~omnisynth.benchmark.runner` renders what is missing and runs the calibrators (reusing
every dataset and result already there), :mod:`~omnisynth.benchmark.leaderboard` aggregates
over the seeds and :mod:`~omnisynth.benchmark.plots` draws the figures. :func:`run_benchmark`
is what ``omnisynth benchmark`` runs; it writes ``leaderboard.json``, ``leaderboard.md`` and
the plots into ``out``.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from omnisynth.benchmark.leaderboard import leaderboard, markdown
from omnisynth.benchmark.plots import figures
from omnisynth.benchmark.runner import BenchmarkProgress, external_results, run_suite
from omnisynth.benchmark.suite import Suite, SuiteError, load_suite
from omnisynth.core.reporting import write_json

__all__ = ["BenchmarkProgress", "Suite", "SuiteError", "load_suite", "run_benchmark"]


def run_benchmark(suite: Suite, out: Path, extra: dict[str, Path] | None = None,
                  executor: object = None, progress: BenchmarkProgress | None = None
                  ) -> dict[str, Any]:
    """Run ``suite`` into ``out`` (an existing, locked folder); returns leaderboard.json's
    content. ``extra``: NAME -> folder of results made elsewhere (extra rows)."""
    start = time.perf_counter()
    extra = extra or {}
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
    plots = figures(out, board)
    wall = time.perf_counter() - start
    board["wall_seconds"] = wall
    board["plots"] = plots
    write_json(out / "leaderboard.json", board)
    (out / "leaderboard.md").write_text(markdown(board, wall, plots))
    return board
