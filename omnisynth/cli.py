"""The ``omnisynth`` command line: render datasets, validate calibrations.

Errors in the user's input are reported as one line ``omnisynth: error: ...`` with exit
status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

EXIT_USAGE = 2
EXIT_CHECK_FAILED = 1


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    return w, h


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omnisynth", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="render a dataset spec (TOML) into a dataset folder")
    r.add_argument("spec", type=Path, help="dataset spec, e.g. scenes/orifl190_calib.toml")
    r.add_argument("--out", type=Path, required=True, help="dataset folder to write (resumable)")
    r.add_argument("--frames", type=int, help="render only the first N frames")
    r.add_argument("--spp", type=int, help="samples per pixel (overrides render.spp)")
    r.add_argument("--seed", type=int, help="seed of poses and noise (overrides seed)")
    r.add_argument("--resolution", type=_resolution, help="WIDTHxHEIGHT; intrinsics scale")
    r.add_argument("--variant", help="Mitsuba variant (default: the spec's, llvm_ad_rgb)")
    r.add_argument("--overwrite", action="store_true",
                   help="replace frames of a different spec found in --out")

    n = sub.add_parser("navigate", help="teach a visual route, then navigate it (Section V)")
    n.add_argument("spec", type=Path, help="navigation spec, e.g. scenes/navigation.toml")
    n.add_argument("--out", type=Path, required=True, help="output folder")
    n.add_argument("--calibration", default="truth",
                   help="'truth' or a calibration file (as for validate --result)")
    n.add_argument("--keys", type=int, help="number of key images (overrides route.keys)")
    n.add_argument("--variant", help="Mitsuba variant for the control-step views")
    n.add_argument("--overwrite", action="store_true",
                   help="replace a memory of another spec found in OUT/memory")
    n.add_argument("--tracker", choices=("simulated", "detected"), default="simulated",
                   help="corners as exact projections plus navigation.point_noise_px (default), "
                        "or from OpenCV's detector on each rendered full-size view (needs "
                        "posters large in both the key image and the current view)")

    from validate.cli import add_validate_parser
    from validate.fit_cli import add_fit_parser
    from validate.motion_cli import add_motion_parser

    add_validate_parser(sub)
    add_motion_parser(sub)
    add_fit_parser(sub)
    return parser


def _render(args: argparse.Namespace) -> int:
    from render.dataset import Overrides, apply_overrides, write_dataset
    from render.spec import load_spec

    spec = apply_overrides(load_spec(args.spec), Overrides(
        frames=args.frames, spp=args.spp, seed=args.seed, resolution=args.resolution,
        variant=args.variant))
    bar = tqdm(total=None, desc=f"rendering {spec.name}", unit="frame", file=sys.stderr)

    def progress(done: int, total: int, status: str) -> None:
        bar.total = total
        bar.set_postfix_str(status)
        bar.update(1)

    try:
        dataset = write_dataset(spec, args.out, frame_limit=args.frames,
                                overwrite=args.overwrite, progress=progress)
    finally:
        bar.close()
    print(f"wrote {len(dataset['frames'])} frames to {args.out}")
    return 0


def _navigate(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from omnisynth.navigation import load_navigation_spec, navigate, summary, write_outputs
    from render.dataset import FrameRenderer, write_dataset
    from render.response import apply_response
    from validate.results import read_result

    spec = load_navigation_spec(args.spec, keys=args.keys)
    if args.variant:
        spec = dataclasses.replace(spec, dataset=dataclasses.replace(
            spec.dataset, render=dataclasses.replace(spec.dataset.render, variant=args.variant)))
    cam = spec.dataset.camera
    if args.calibration == "truth":
        calibration, source = cam, "ground truth"
    else:
        calibration, source = read_result(args.calibration, cam.width, cam.height), \
            f"file {args.calibration}"
    with tqdm(desc="learning: teach path", unit="frame", file=sys.stderr) as bar:
        def learned(done: int, total: int, status: str) -> None:
            bar.total = total
            bar.update(1)

        memory = {"key_images": spec.key_frame_ids(),
                  "key_image_rule": f"every {spec.key_spacing} m of the teach path",
                  "teach_step_m": spec.teach_step}
        write_dataset(spec.dataset, args.out / "memory", progress=learned, extra=memory,
                      overwrite=args.overwrite)

    def view_renderer(camera):
        """t_world_cam -> 8-bit RGB view of the scene, ``step_spp`` samples per pixel."""
        from render.scene import Frame

        renderer = FrameRenderer(dataclasses.replace(
            spec.dataset, camera=camera,
            render=dataclasses.replace(spec.dataset.render, spp=spec.step_spp)))

        def render_rgb(t_world_cam):
            layers = renderer.render(Frame(index=0, T_world_cam=t_world_cam, targets=()),
                                     geometry=False)
            rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
            return apply_response(rgb, spec.dataset.response, np.random.default_rng(0))

        return render_rgb

    render_view = view_renderer(cam.scaled(*spec.step_resolution))
    tracker, key_images = None, None
    if args.tracker == "detected":
        import cv2

        from omnisynth.navigation import DetectingTracker

        render_full = view_renderer(cam)
        tracker = DetectingTracker(
            spec, lambda t: cv2.cvtColor(render_full(t), cv2.COLOR_RGB2GRAY))
        key_images = [cv2.imread(str(args.out / "memory" / "images" / f"{fid}.png"),
                                 cv2.IMREAD_GRAYSCALE) for fid in spec.key_frame_ids()]

    with tqdm(desc="navigating", unit="step", file=sys.stderr) as bar:
        def progress(record) -> None:
            bar.set_postfix_str(f"t={record.t:.1f}s key {record.key + 1} y={record.est_y:+.3f}m "
                                f"{record.points} pts")
            bar.update(1)

        result = navigate(spec, calibration, render_view=render_view, progress=progress,
                          tracker=tracker, key_images=key_images)
    report = summary(spec, result, source)
    report["tracker"] = args.tracker
    write_outputs(args.out, spec, result, report)
    print(f"{result.status}: {result.message}; report: {args.out / 'navigation.md'}")
    return 0 if result.status == "arrived" else EXIT_CHECK_FAILED


def main(argv: Sequence[str] | None = None) -> int:
    from render.camera import CameraParameterError
    from render.dataset import DatasetError
    from render.spec import SpecError
    from render.targets import TargetError
    from validate.errors import ValidationError

    args = _parser().parse_args(argv)
    from validate.cli import run_validate
    from validate.fit_cli import run_fit
    from validate.motion_cli import run_motion

    handlers = {"render": _render, "validate": run_validate, "motion": run_motion,
                "fit": run_fit, "navigate": _navigate}
    try:
        return handlers[args.command](args)
    except (SpecError, CameraParameterError, TargetError, DatasetError,
            ValidationError) as err:
        print(f"omnisynth: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("omnisynth: interrupted; finished frames are kept, run the same command again "
              "to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
