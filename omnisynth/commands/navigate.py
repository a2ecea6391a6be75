"""``omnisynth navigate SPEC --out DIR``: teach a visual route, then navigate it (Section V)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from omnisynth.commands.common import EXIT_CHECK_FAILED
from omnisynth.commands.render import add_executor_arguments, executor_from
from omnisynth.core.progress import progress_bar

INTERRUPTED_HINT = "finished frames are kept, run the same command again to resume"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""
REPORT_FILES = ("navigation.json", "trajectory.png", "errors.png", "views.gif")
"""The report files beside navigation.md (omnisynth.navigation.report.write_outputs), removed
before a new report is renamed in so that none of an earlier run stays beside it."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``navigate`` subcommand's arguments."""
    n = sub.add_parser("navigate", help="teach a visual route, then navigate it (Section V)")
    n.add_argument("spec", type=Path, metavar="SPEC",
                   help="navigation spec, e.g. scenes/navigation.toml")
    n.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    n.add_argument("--calibration", default="truth", metavar="truth|FILE",
                   help="'truth' or a calibration file (as for validate --result)")
    n.add_argument("--scale-calibration", action="store_true",
                   help="scale a --calibration file made for another image size to the spec's "
                        "camera (default: refuse it)")
    n.add_argument("--keys", type=int, metavar="N",
                   help="number of key images (overrides route.keys)")
    n.add_argument("--variant", help="Mitsuba variant for the control-step views")
    n.add_argument("--overwrite", action="store_true",
                   help="replace a memory of another spec found in DIR/memory")
    n.add_argument("--tracker", choices=("simulated", "detected"), default="simulated",
                   help="corners as exact projections plus navigation.point_noise_px (default), "
                        "or from OpenCV's detector on each rendered full-size view (needs "
                        "posters large in both the key image and the current view)")


    add_executor_arguments(n)


def run(args: argparse.Namespace) -> int:
    """Teach (the memory), navigate, report; exit 1 unless the robot arrived."""
    from omnisynth.commands.render import spec_inputs
    from omnisynth.core.reporting import check_apart, own_subfolder, prepare_output_folder
    from omnisynth.exports.staging import staged_files
    from omnisynth.navigation import DetectingTracker, load_navigation_spec, navigate
    from omnisynth.navigation.report import summary, write_outputs
    from omnisynth.navigation.views import gray_renderer, key_images, teach, view_renderer
    from omnisynth.render.preflight import check_variant
    from omnisynth.render.spec import VARIANTS
    from omnisynth.render.spec_fields import SpecError
    from omnisynth.validate.models.results import read_result

    spec = load_navigation_spec(args.spec, keys=args.keys)
    reads = [*spec_inputs(args.spec, spec.dataset), ("--calibration", None if args.calibration
                                                      == "truth" else Path(args.calibration))]
    check_apart(args.out, reads)
    own_subfolder(args.out, "memory", create=False)  # never a link to another dataset
    executor = executor_from(args)  # the teach drive's views (the memory)
    if args.variant is not None:
        if args.variant not in VARIANTS:
            raise SpecError(f"--variant: must be one of {', '.join(VARIANTS)}, "
                            f"got {args.variant!r}")
        spec = dataclasses.replace(spec, dataset=dataclasses.replace(
            spec.dataset, render=dataclasses.replace(spec.dataset.render, variant=args.variant)))
    cam = spec.dataset.camera
    if args.calibration == "truth":
        calibration, source = cam, "ground truth"
    else:
        calibration = read_result(args.calibration, cam.width, cam.height, flag="--calibration",
                                  scale=args.scale_calibration, size_of="the spec's camera images")
        source = f"file {args.calibration}"
    check_variant(spec.dataset.render.variant)  # a CUDA variant without a GPU: before rendering
    out = prepare_output_folder(args.out)
    with progress_bar(desc="learning: teach path", unit="frame") as bar:
        def learned(done: int, total: int, status: str) -> None:
            bar.total = total
            bar.update(done - bar.n)

        teach(spec, out / "memory", overwrite=args.overwrite, progress=learned,
              executor=executor)

    tracker, keys = None, None
    if args.tracker == "detected":
        tracker = DetectingTracker(spec, gray_renderer(view_renderer(spec, cam)))
        keys = key_images(spec, out / "memory")
    with progress_bar(desc="navigating", unit="step") as bar:
        def progress(record: object) -> None:
            bar.set_postfix_str(f"t={record.t:.1f}s key {record.key + 1} y={record.est_y:+.3f}m "
                                f"{record.points} pts")
            bar.update(1)

        result = navigate(spec, calibration,
                          render_view=view_renderer(spec, cam.scaled(*spec.step_resolution)),
                          progress=progress, tracker=tracker, key_images=keys)
    report = summary(spec, result, source)
    report["tracker"] = args.tracker
    with staged_files(out, REPORT_FILES, last="navigation.md") as stage:
        write_outputs(stage, spec, result, report)
    print(f"{result.status}: {result.message}; report: {out / 'navigation.md'}")
    return 0 if result.status == "arrived" else EXIT_CHECK_FAILED
