"""``omnisynth verify DATASET``: the integrity check of a dataset folder, one line per problem."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from omnisynth.commands.common import EXIT_CHECK_FAILED, EXIT_OK
from omnisynth.core.progress import progress_bar


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``verify`` subcommand's arguments."""
    v = sub.add_parser("verify", help="check a dataset folder: checksums, image sizes, EXR "
                       "layers, frames against the embedded spec and camera")
    v.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder (holds dataset.json)")
    v.add_argument("--quick", action="store_true",
                   help="only what validate and motion check first: dataset.json, the lock, "
                        "checksums and image sizes")


def run(args: argparse.Namespace) -> int:
    """Print every problem on its own line, then a summary; exit 1 when there is any.

    A DATASET that is not a folder is bad input (one line, exit 2); a folder that is not a
    sound dataset is a failed check (exit 1), whatever is wrong with it.
    """
    from omnisynth.validate.dataset.verify import verify_dataset
    from omnisynth.validate.errors import ValidationError

    if not args.dataset.is_dir():
        raise ValidationError(f"DATASET {args.dataset}: "
                              f"{'not a folder' if args.dataset.exists() else 'no such folder'}")

    bar: Any = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = progress_bar(total=total, desc="verifying", unit="frame")
        bar.update(1)

    start = time.perf_counter()
    try:
        problems = verify_dataset(args.dataset, full=not args.quick, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - start
    for line in problems:
        print(line)
    if problems:
        n = len(problems)
        print(f"{args.dataset}: {n} problem{'s' if n > 1 else ''} (checked in {seconds:.1f} s)")
        return EXIT_CHECK_FAILED
    raw = json.loads((args.dataset / "dataset.json").read_text())  # verified: well formed
    print(f"{args.dataset}: ok ({len(raw['frames'])} frames, {len(raw['files'])} files, "
          f"{'quick check' if args.quick else 'checked'} in {seconds:.1f} s)")
    return EXIT_OK
