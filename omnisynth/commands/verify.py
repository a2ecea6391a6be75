"""``omnisynth verify DATASET``: the integrity check of a dataset folder or of a pack (a tar
archive ``omnisynth pack`` wrote), one line per problem."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from omnisynth.commands.common import EXIT_CHECK_FAILED, EXIT_OK
from omnisynth.core.progress import ProgressCallback


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``verify`` subcommand's arguments."""
    v = sub.add_parser("verify", help="check a dataset folder: checksums, image sizes, EXR "
                       "layers, frames against the embedded spec and camera")
    v.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder (holds dataset.json), or a pack: FILE.tar[.gz|.xz] "
                        "(unpacked into a private temporary folder, removed after)")
    v.add_argument("--quick", action="store_true",
                   help="only what validate and motion check first: dataset.json, the lock, "
                        "checksums and image sizes")


def run(args: argparse.Namespace) -> int:
    """Print every problem on its own line, then a summary; exit 1 when there is any.

    A DATASET that is neither a folder nor a tar archive is bad input (one line, exit 2); a
    folder or an archive that is not a sound dataset is a failed check (exit 1), whatever is
    wrong with it. A check that could not run (a PNG-only pack's EXR checks) is said on its
    own line before the summary.
    """
    from omnisynth.validate.dataset.archive import is_archive, verify_archive
    from omnisynth.validate.dataset.verify import verify_dataset
    from omnisynth.validate.errors import ValidationError

    archive = is_archive(args.dataset)
    if not args.dataset.is_dir() and not archive:
        raise ValidationError(f"DATASET {args.dataset}: " + (
            "neither a folder nor a tar archive" if args.dataset.exists() else
            "no such folder or file"))

    progress = ProgressCallback("verifying", "frame")

    start = time.perf_counter()
    notes: list[str] = []
    try:
        if archive:
            check = verify_archive(args.dataset, full=not args.quick, progress=progress)
            problems, notes = check.problems, check.notes
            counts = (check.frames, check.files - check.left_out, f", {check.members} members")
        else:
            problems = verify_dataset(args.dataset, full=not args.quick, progress=progress,
                                      notes=notes)
    finally:
        progress.close()
    seconds = time.perf_counter() - start
    for line in problems + notes:
        print(line)
    if problems:
        n = len(problems)
        print(f"{args.dataset}: {n} problem{'s' if n > 1 else ''} (checked in {seconds:.1f} s)")
        return EXIT_CHECK_FAILED
    if not archive:
        raw = json.loads((args.dataset / "dataset.json").read_text())  # verified: well formed
        pack = args.dataset / "pack.json"  # a PNG-only pack unpacked: verified, well formed
        left = len(json.loads(pack.read_text())["files_left_out"]) if pack.is_file() else 0
        counts = (len(raw["frames"]), len(raw["files"]) - left, "")
    skipped = "; some checks skipped, see above" if notes else ""
    print(f"{args.dataset}: ok ({counts[0]} frames, {counts[1]} files{counts[2]}, "
          f"{'quick check' if args.quick else 'checked'} in {seconds:.1f} s{skipped})")
    return EXIT_OK
