"""``omnisynth benchmark SUITE --out DIR``: every calibrator on every dataset of a suite."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from omnisynth.commands.render import add_executor_arguments, executor_from
from omnisynth.core.progress import progress_bar, say

INTERRUPTED_HINT = ("rendered frames and finished results are kept, run the same command "
                    "again to resume")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``benchmark`` subcommand's arguments."""
    b = sub.add_parser("benchmark", help="run every calibrator on every dataset of a suite "
                                         "and write a leaderboard")
    b.add_argument("suite", type=Path, metavar="SUITE",
                   help="benchmark suite (TOML), e.g. scenes/benchmark/default.toml")
    b.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="folder for datasets, results, leaderboard.md/.json and plots "
                        "(a rerun reuses every dataset and result there)")
    b.add_argument("--quick", action="store_true",
                   help="run the suite's [quick] subset (one seed, fewer views, lower spp)")
    b.add_argument("--result", action="append", default=[], metavar="NAME=DIR",
                   help="calibrations made elsewhere as extra leaderboard rows: DIR holds one "
                        "camera file per dataset (DIR/<dataset>.<ext> or DIR/<dataset>/FILE); "
                        "repeatable")
    add_executor_arguments(b)


def parse_results(values: list[str], calibrators: list[str]) -> dict[str, Path]:
    """--result NAME=DIR pairs; ValidationError naming the flag for a malformed one."""
    from omnisynth.benchmark.suite import NAME_PATTERN
    from omnisynth.validate.errors import ValidationError

    out: dict[str, Path] = {}
    for value in values:
        name, sep, folder = value.partition("=")
        if not sep or not folder:
            raise ValidationError(f"--result: expected NAME=DIR, got {value!r}")
        if not NAME_PATTERN.match(name):
            raise ValidationError(f"--result {value}: NAME must be 1-64 letters, digits, '_', "
                                  "'.', '-' (starting with a letter or digit)")
        if name in calibrators or name in out:
            raise ValidationError(f"--result {value}: the name {name!r} is already a row "
                                  "(a calibrator or another --result)")
        path = Path(folder)
        if not path.is_dir():
            raise ValidationError(f"--result {value}: {folder} is not a folder")
        out[name] = path
    return out


def run(args: argparse.Namespace) -> int:
    """Run the suite with progress bars; exit 0 (failed calibrations are rows, not errors)."""
    from omnisynth.benchmark import BenchmarkProgress, load_suite, run_benchmark
    from omnisynth.core.reporting import prepare_output_folder
    from omnisynth.validate.calibrators import registry as backends

    suite = load_suite(args.suite, backends.names())
    if args.quick:
        suite = suite.quick_suite()
    extra = parse_results(args.result, list(suite.calibrators))
    executor = executor_from(args)
    executor.check()  # a --ray-address that is not Ray: one line, before --out is touched
    out = prepare_output_folder(args.out)
    bars: dict[str, Any] = {}
    n_calibrators = len(suite.calibrators)

    def total(n: int) -> None:
        bars["datasets"] = progress_bar(total=n, desc="datasets", unit="dataset")
        bars["calibrations"] = progress_bar(total=n * n_calibrators, desc="calibrations",
                                            unit="run")

    def started(name: str) -> None:
        bars["datasets"].set_postfix_str(name)

    def frame(name: str, done: int, n: int, status: str) -> None:
        bar = bars.get("frames")
        if bar is None or bar.desc != f"rendering {name}":
            if bar is not None:
                bar.close()
            bar = bars["frames"] = progress_bar(total=n, desc=f"rendering {name}",
                                                unit="frame", leave=False)
        bar.set_postfix_str(status)
        bar.update(done - bar.n)

    def dataset_done(name: str, status: str) -> None:
        bars["datasets"].update(1)
        if status != "ok":
            say(f"{name}: {status}")

    def calibration_done(name: str, calibrator: str, entry: dict[str, Any],
                         reused: bool) -> None:
        bars["calibrations"].update(1)
        if entry.get("status") == "ok":
            diff = (entry.get("projection_diff_px") or {}).get("mean")
            detail = f"ok, projection difference {diff:.3f} px" if diff is not None else "ok"
        else:
            detail = f"failed ({entry.get('reason')})"
        seconds = entry.get("seconds")
        when = "reused" if reused else (f"{seconds:.1f} s" if seconds is not None else "")
        say(f"{name} {calibrator}: {detail} [{when}]")

    def cache_refused(name: str, calibrator: str, why: str) -> None:
        say(f"results/{name}/{calibrator}.json: {why}; computing it again")

    try:
        board = run_benchmark(suite, out, extra, executor=executor, progress=BenchmarkProgress(
            datasets_total=total, dataset_started=started, frame=frame,
            dataset_done=dataset_done, calibration_done=calibration_done,
            cache_refused=cache_refused))
    finally:
        for bar in bars.values():
            bar.close()
    failed = sum(r["seeds"] - r["succeeded"] for r in board["rows"])
    print(f"leaderboard: {out / 'leaderboard.md'} ({len(board['rows'])} rows, {failed} failed "
          f"calibrations, {board['wall_seconds']:.0f} s)")
    return 0
