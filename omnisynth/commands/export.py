"""``omnisynth export DATASET --format FORMAT --out DIR``: a dataset in another tool's files."""

from __future__ import annotations

import argparse
from pathlib import Path

FORMAT_NAMES = ("euroc", "rosbag", "kalibr", "basalt", "mrcal")
INTERRUPTED_HINT = "nothing was written (an export is staged and renamed only when complete)"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``export`` subcommand's arguments."""
    e = sub.add_parser("export", help="write a dataset as another tool reads it (EuRoC "
                                      "folder, ROS1 bag, Kalibr and basalt target files)")
    e.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder (holds dataset.json)")
    e.add_argument("--format", required=True, choices=FORMAT_NAMES,
                   help="euroc: ASL/EuRoC folder (Kalibr's bag creator, basalt); rosbag: "
                        "ROS1 bag with sensor_msgs/Image on /cam0/image_raw (Kalibr); kalibr: "
                        "Kalibr's target YAML and the true camchain; basalt: its aprilgrid "
                        "JSON and the true calibration.json; mrcal: images and corners.vnl")
    e.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="folder to write (written whole: staged, then renamed)")
    e.add_argument("--rate", type=float, default=20.0, metavar="HZ",
                   help="frame rate of the timestamps given to the frames (default 20)")
    e.add_argument("--start-ns", type=int, default=10**18, metavar="NS",
                   help="timestamp of the first frame in nanoseconds (default 1e18)")
    e.add_argument("--truth", action="store_true",
                   help="mrcal: the exact corners instead of OpenCV's detections")
    e.add_argument("--overwrite", action="store_true", help="replace an existing DIR")
    e.add_argument("--no-verify", action="store_true",
                   help="skip the dataset's input check (checksums, image sizes, the truth "
                        "against its spec)")


def run(args: argparse.Namespace) -> int:
    """Verify the dataset, export it, print where."""
    from omnisynth.core.reporting import check_apart
    from omnisynth.exports import FORMATS
    from omnisynth.exports.staging import check_destination, staged_folder
    from omnisynth.exports.timing import Clock, TimingError
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.dataset.verify import verify_inputs
    from omnisynth.validate.errors import ValidationError

    try:
        clock = Clock(rate_hz=args.rate, start_ns=args.start_ns)
    except TimingError as err:
        raise ValidationError(str(err)) from None
    if args.truth and args.format != "mrcal":
        raise ValidationError(f"--truth: only for --format mrcal, not {args.format}")
    check_apart(args.out, [("DATASET", args.dataset)])
    check_destination(args.out, args.overwrite)  # before the dataset is read and verified
    dataset = load_dataset(args.dataset)
    if not args.no_verify:
        verify_inputs(args.dataset)
    with staged_folder(args.out, args.overwrite) as stage:
        options = {"truth": args.truth} if args.format == "mrcal" else {}
        summary = FORMATS[args.format](dataset, stage, clock, named=args.out.absolute(),
                                       **options)
    print(f"wrote {args.format} export of {summary['frames']} frames to {args.out} "
          f"(see {args.out / 'README.txt'})")
    return 0
