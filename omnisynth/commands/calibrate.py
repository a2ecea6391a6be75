"""``omnisynth calibrate IMAGES... --target TARGET --out DIR``: calibrate a camera from real
photographs of a board, and report what can be known without a truth."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from omnisynth.commands.common import CalibrationProgress
from omnisynth.core.progress import say
from omnisynth.validate.calibrators.base import LOSSES
from omnisynth.validate.models.camera_files import FORMATS

INTERRUPTED_HINT = "nothing was written (the report folder appears only when complete)"


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``calibrate`` subcommand's arguments."""
    from omnisynth.validate.photos.session import DEFAULT_DETECTOR, applicable_calibrators

    names = applicable_calibrators()
    c = sub.add_parser("calibrate", help="calibrate a camera from real photographs of a board "
                                         "and report what needs no truth")
    c.add_argument("images", nargs="+", metavar="IMAGES",
                   help="PNG or JPEG files, folders of them or glob patterns (8 or 16 bit, "
                        "mono or colour, one size)")
    c.add_argument("--target", required=True, type=Path, metavar="TARGET",
                   help="the board: a Kalibr target YAML (checkerboard, aprilgrid) or a TOML "
                        "file with one [[targets]] table (checkerboard, aprilgrid, charuco)")
    c.add_argument("--out", required=True, type=Path, metavar="DIR",
                   help="report folder (written whole, or not at all)")
    c.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out folder")
    c.add_argument("--calibrator", action="append", choices=names, metavar="NAME",
                   help="calibration back end, one of " + ", ".join(names)
                        + " (repeat the flag for several; default: all of them)")
    c.add_argument("--detector", default=DEFAULT_DETECTOR, metavar="NAME",
                   help=f"checkerboard detector whose corners are calibrated (classic, sb; "
                        f"default {DEFAULT_DETECTOR}); a fiducial target is read by its own")
    c.add_argument("--format", action="append", choices=list(FORMATS), metavar="FORMAT",
                   help="camera file format of each calibration: " + ", ".join(FORMATS)
                        + " (repeatable; default json)")
    c.add_argument("--mask", default="auto", metavar="auto|none|FILE",
                   help="the image circle: found from the images (auto, the default), the "
                        "whole image (none) or a mask image (non-zero inside)")
    c.add_argument("--reference", type=Path, metavar="FILE",
                   help="a published calibration of the camera (any format 'omnisynth camera "
                        "show' reads) to compare with over the covered pixels")
    c.add_argument("--loss", choices=LOSSES, default="linear",
                   help="robust loss of our solver (scipy names; OpenCV has none)")
    c.add_argument("--loss-scale", type=float, default=1.0, metavar="PX",
                   help="inlier scale of --loss in pixels")


def check_output_folder(out: Path, overwrite: bool, inputs: list[Path],
                        folders: list[Path] = ()) -> None:
    """Refuse an ``--out`` that is not a folder, exists without ``overwrite``, holds an input
    (``--overwrite`` would delete it) or lies inside a folder of inputs; before any work."""
    from omnisynth.core.reporting import OutputFolderError, check_apart
    from omnisynth.exports.staging import check_destination

    where = out.resolve()
    check_destination(out, overwrite)
    check_apart(out, [*(("an input", path) for path in inputs),
                      *(("the images folder", folder) for folder in folders)])
    ancestor = where.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir() or not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputFolderError(f"--out {out}: cannot be created ({ancestor} is not a writable "
                                f"folder)")


def run(args: argparse.Namespace) -> int:
    """Calibrate, showing progress; the report folder is staged and renamed when complete."""
    from omnisynth.exports.staging import staged_folder
    from omnisynth.validate.photos.report import write_report
    from omnisynth.validate.photos.session import (
        CalibrateSettings,
        Progress,
        run_session,
        write_session,
    )

    settings = CalibrateSettings(images=list(args.images), target=args.target,
                                 detector=args.detector, mask=args.mask,
                                 reference=args.reference, loss=args.loss,
                                 loss_scale=args.loss_scale)
    if args.calibrator:
        settings.calibrators = list(dict.fromkeys(args.calibrator))
    if args.format:
        settings.formats = list(dict.fromkeys(args.format))
    from omnisynth.validate.photos.images import collect_images

    images = collect_images(settings.images)
    inputs = [*images, args.target, *([args.reference] if args.reference else []),
              *([Path(args.mask)] if args.mask not in ("auto", "none") else [])]
    check_output_folder(args.out, args.overwrite, inputs,
                        [Path(a) for a in settings.images if Path(a).is_dir()])
    shown = CalibrationProgress(len(settings.calibrators))
    seen = [0]  # images detected before the bar opens: it opens when a view is found, so a
    # folder without a board ends in the one error line alone

    def image_done(_name: str, found: bool) -> None:
        seen[0] += 1
        if shown.detecting or found:
            shown.detected(len(images), "image", 1 if shown.detecting else seen[0])

    def skipped(message: str) -> None:
        say(f"skipped: {message}")

    try:
        session = run_session(settings, Progress(image=image_done, skipped=skipped,
                                                 calibrator_started=shown.started,
                                                 calibrator_done=shown.done))
        with staged_folder(args.out, args.overwrite) as stage:
            report = write_session(stage, session, settings)
            write_report(stage, session, report)
    finally:
        shown.close()
    print(f"report: {args.out / 'report.md'}")
    return 0
