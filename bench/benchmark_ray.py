"""The benchmark on Ray against the benchmark here (issue 27, item 4): one suite run twice into
fresh folders, ``omnisynth benchmark SUITE`` and the same with ``--executor ray --workers N``;
prints each run's wall time with the machine's load average (1, 5, 15 min, os.getloadavg)
before and after it, and whether the two leaderboard.json are the same, times aside
(``seconds``, ``wall_seconds``).

    python bench/benchmark_ray.py [--suite scenes/benchmark/default.toml] [--full]
                                  [--workers 2] [--out /tmp/omnisynth-bench-ray] [--ray-first]

``--quick`` is the default (the suite's [quick] subset); ``--full`` runs the whole suite.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
TIMES = frozenset({"seconds", "wall_seconds"})


def without_times(value: Any) -> Any:
    """``value`` with every ``seconds`` and ``wall_seconds`` key left out, at any depth."""
    if isinstance(value, dict):
        return {k: without_times(v) for k, v in value.items() if k not in TIMES}
    if isinstance(value, list):
        return [without_times(v) for v in value]
    return value


def differences(a: Any, b: Any, path: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ (JSON paths; NaN equals NaN)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b))
                for d in differences(a.get(k), b.get(k), f"{path}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for k, (x, y) in enumerate(zip(a, b, strict=True))
                for d in differences(x, y, f"{path}[{k}]")]
    same = a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)
    return [] if same else [f"{path}: {a!r} vs {b!r}"]


def run(args: list[str], out: Path) -> tuple[float, tuple[float, ...], tuple[float, ...]]:
    """(wall seconds, load before, load after) of ``omnisynth benchmark ARGS --out OUT``."""
    shutil.rmtree(out, ignore_errors=True)
    before = os.getloadavg()
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "omnisynth", "benchmark", *args, "--out", str(out)],
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start, before, os.getloadavg()


def main() -> int:
    """Run both, print the table and the comparison; exit 1 if the leaderboards differ."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", type=Path, default=ROOT / "scenes/benchmark/default.toml")
    parser.add_argument("--full", action="store_true", help="the whole suite, not --quick")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("/tmp/omnisynth-bench-ray"))
    parser.add_argument("--ray-first", action="store_true",
                        help="run Ray first (a second sample with the load's drift reversed)")
    args = parser.parse_args()
    base = [str(args.suite), *([] if args.full else ["--quick"])]
    runs = {"local": base, f"ray, {args.workers} workers": [*base, "--executor", "ray",
                                                             "--workers", str(args.workers)]}
    if args.ray_first:
        runs = dict(reversed(runs.items()))
    print(f"suite {args.suite.name} ({'full' if args.full else 'quick'}), {os.cpu_count()} "
          "cores; load average 1/5/15 min")
    boards = {}
    for k, (label, flags) in enumerate(runs.items()):
        out = args.out / f"run{k}"
        wall, before, after = run(flags, out)
        boards[label] = json.loads((out / "leaderboard.json").read_text())
        print(f"  {label:18s} {wall:8.1f} s   load before {before[0]:.2f} {before[1]:.2f} "
              f"{before[2]:.2f}, after {after[0]:.2f} {after[1]:.2f} {after[2]:.2f}")
    local, ray = (without_times(boards[k]) for k in sorted(boards, key=lambda k: k != "local"))
    diff = differences(local, ray)
    print(f"leaderboard.json, times aside: {'the same' if not diff else 'DIFFERENT'} "
          f"({len(local['rows'])} rows)")
    for line in diff[:20]:
        print("  " + line)
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
