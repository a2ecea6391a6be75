"""``omnisynth pack DATASET --out FILE``: a verified dataset in one reproducible tar archive."""

from __future__ import annotations

import argparse
from pathlib import Path

from omnisynth.core.progress import ProgressCallback
from omnisynth.exports.pack import COMPRESSIONS, pack_dataset
from omnisynth.validate.dataset.pack_manifest import LEAVABLE

INTERRUPTED_HINT = "nothing was written (the archive is renamed into place only when complete)"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``pack`` subcommand's arguments."""
    p = sub.add_parser("pack", help="verify a dataset and write it as one tar archive "
                                    "(reproducible bytes; omnisynth verify reads it)")
    p.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder (holds dataset.json)")
    p.add_argument("--out", type=Path, required=True, metavar="FILE",
                   help="archive to write: NAME.tar, NAME.tar.gz (or .tgz) or NAME.tar.xz")
    p.add_argument("--without", action="append", choices=LEAVABLE, default=[],
                   help="leave every frame's EXR out (a PNG-only set; pack.json says so)")
    p.add_argument("--compress", choices=COMPRESSIONS,
                   help="compression (default: the one FILE's ending names; must agree)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing FILE")


def run(args: argparse.Namespace) -> int:
    """Verify, pack with progress bars (frames verified, frames packed), print the archive."""
    from omnisynth.core.reporting import check_apart

    check_apart(args.out, [("DATASET", args.dataset)])
    bars = {"verifying": ProgressCallback("verifying", "frame"),
            "packing": ProgressCallback("packing", "frame")}

    def progress(stage: str, done: int, total: int) -> None:
        if stage == "packing":
            bars["verifying"].close()  # verification is over
        bars[stage](done, total)

    try:
        summary = pack_dataset(args.dataset, args.out, tuple(args.without), args.compress,
                               args.overwrite, progress)
    finally:
        for bar in bars.values():
            bar.close()
    left = (f", without {', '.join(summary['left_out'])} (see pack.json)"
            if summary["left_out"] else "")
    print(f"wrote {args.out}: {summary['frames']} frames{left}, {summary['members']} members, "
          f"{summary['bytes'] / 2**20:.1f} MiB ({summary['compression']}); check it with "
          f"'omnisynth verify {args.out}'")
    return 0
