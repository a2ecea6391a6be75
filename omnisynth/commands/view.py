"""``omnisynth view DATASET --out SITE``: a static HTML viewer of a dataset (and its report)."""

from __future__ import annotations

import argparse
from pathlib import Path

from omnisynth.core.progress import ProgressCallback

INTERRUPTED_HINT = "nothing was written (the site is staged and renamed only when complete)"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``view`` subcommand's arguments."""
    v = sub.add_parser("view", help="write a static HTML viewer of a dataset: frames with "
                                    "their truth corners, depth, normal and valid layers, "
                                    "camera centres")
    v.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder (holds dataset.json)")
    v.add_argument("--out", type=Path, required=True, metavar="SITE",
                   help="folder to write: index.html and its assets, opened from file:// "
                        "(written whole: staged, then renamed)")
    v.add_argument("--report", type=Path, metavar="DIR",
                   help="a validate report folder of this dataset (omnisynth validate "
                        "--out): its detection statistics per view and each calibration's "
                        "reprojected corners")
    v.add_argument("--overwrite", action="store_true",
                   help="replace SITE when it exists and is not empty")
    v.add_argument("--no-verify", action="store_true",
                   help="skip the dataset's input check (checksums, image sizes, the truth "
                        "against its spec)")


def run(args: argparse.Namespace) -> int:
    """Verify the dataset, read the report, write the site; print where."""
    from omnisynth.core.reporting import check_apart
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.dataset.verify import verify_inputs
    from omnisynth.viewer.report import read_report
    from omnisynth.viewer.site import build_site, check_out

    check_apart(args.out, [("DATASET", args.dataset), ("--report", args.report)])
    dataset = load_dataset(args.dataset)
    if not args.no_verify:
        verify_inputs(args.dataset)
    report = read_report(args.report, dataset) if args.report is not None else None
    check_out(args.out, args.dataset, args.report, args.overwrite)  # before any work

    with ProgressCallback("writing", "frame") as progress:
        summary = build_site(dataset, args.out, report=report, overwrite=args.overwrite,
                             progress=progress)
    print(f"wrote the viewer of {summary['frames']} frames to {args.out} "
          f"({summary['files']} files, {summary['seconds']:.1f} s; open "
          f"{(args.out / 'index.html').resolve().as_uri()})")
    return 0
