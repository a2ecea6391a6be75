"""``omnisynth motion DATASET``: the paper's Table III from a dataset's view pairs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from omnisynth.core.progress import progress_bar
from omnisynth.validate.calibrators import registry
from omnisynth.validate.detection.registry import corner_sources

INTERRUPTED_HINT = "nothing was written (the output folder appears only when complete)"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``motion`` subcommand's arguments."""
    m = sub.add_parser("motion", help="camera motion between view pairs (the paper's Table III)")
    m.add_argument("dataset", type=Path, metavar="DATASET",
                   help="dataset folder with 'motions' (scenes/table3.toml)")
    m.add_argument("--calibration", default="truth", metavar="truth|FILE|CALIBRATOR",
                   help="'truth' (the dataset's camera), a calibration file (any format "
                        "'omnisynth camera show' reads, such as a validate report's "
                        "calibration_omnisynth.json) or a calibrator run on this dataset: "
                        + ", ".join(registry.names()))
    m.add_argument("--scale-calibration", action="store_true",
                   help="scale a --calibration FILE made for another image size to the "
                        "dataset's (default: refuse it)")
    m.add_argument("--detector", choices=corner_sources(), default="classic",
                   help="corners from a detector, or the exact ground truth")
    m.add_argument("--out", type=Path, metavar="DIR",
                   help="output folder (default: DATASET-motion beside the dataset; written "
                        "whole: staged, then renamed)")
    m.add_argument("--overwrite", action="store_true",
                   help="replace an existing output folder that is not empty")
    m.add_argument("--no-verify", action="store_true",
                   help="skip the dataset's input check (checksums, image sizes, the truth "
                        "against its spec)")


def _calibration(arg: str, dataset: Any, views: list, scale: bool = False) -> tuple[Any, str]:
    from omnisynth.validate.calibrators import registry as backends
    from omnisynth.validate.calibrators.base import CalibrationInput
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.results import read_result

    cam = dataset.camera
    if arg == "truth":
        return cam, "ground truth"
    if arg in backends.names():
        given = CalibrationInput(views, cam.width, cam.height, dataset=dataset)
        result = backends.run_all([arg], given)[arg]
        if result.status != "ok":
            raise ValidationError(f"--calibration {arg}: calibration failed ({result.reason})")
        return result.camera, f"{arg} on this dataset's {len(views)} views"
    if not Path(arg).exists():
        raise ValidationError(f"--calibration: {arg!r} is neither 'truth', a calibrator "
                              f"({', '.join(backends.names())}) nor an existing file")
    return (read_result(arg, cam.width, cam.height, flag="--calibration", scale=scale),
            f"file {arg}")


def run(args: argparse.Namespace) -> int:
    """Detect, estimate every pair's motion, write motion.json and motion.md."""
    from omnisynth.core.reporting import beside, check_apart, write_json
    from omnisynth.exports.staging import check_destination, staged_folder
    from omnisynth.validate.calibrators.registry import names
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.detection.observe import observe
    from omnisynth.validate.motion.table3 import (
        check_motions,
        corners_by_frame,
        motion_case,
        table3_markdown,
    )

    out = args.out or beside(args.dataset, "motion")
    file = args.calibration not in ("truth", *names()) and Path(args.calibration).exists()
    check_apart(out, [("DATASET", args.dataset),
                      ("--calibration", Path(args.calibration) if file else None)])
    check_destination(out, args.overwrite)  # before any work
    dataset = load_dataset(args.dataset)
    if not args.no_verify:
        from omnisynth.validate.dataset.verify import verify_inputs

        verify_inputs(args.dataset)
    motions = check_motions(dataset.raw.get("motions"), f"{args.dataset}/dataset.json",
                            {str(f.get("id")) for f in dataset.raw["frames"]})
    # truth or a file: read (and size-checked) now; a calibrator runs after the detection
    known = None if args.calibration in names() else _calibration(
        args.calibration, dataset, [], scale=args.scale_calibration)
    with progress_bar(total=len(dataset.views), desc="detecting", unit="view") as bar:
        views, _ = observe(dataset, args.detector, detectors=(),
                           progress=lambda _vid: bar.update(1))
    camera, source = known or _calibration(args.calibration, dataset, views)
    corners = corners_by_frame(views)
    cases = {m["name"]: motion_case(m, camera, corners) for m in motions}
    report = {"dataset": str(args.dataset), "calibration": source,
              "camera": camera.to_dict(), "detector": args.detector, "cases": cases}
    text = table3_markdown(report)
    with staged_folder(out, args.overwrite) as stage:
        write_json(stage / "motion.json", report)
        (stage / "motion.md").write_text(text)
    print(text)
    return 0
