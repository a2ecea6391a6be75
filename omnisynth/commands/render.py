"""``omnisynth render SPEC --out DIR``: render a dataset spec into a dataset folder."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from omnisynth.commands.common import resolution
from omnisynth.core.progress import ProgressCallback

INTERRUPTED_HINT = "finished frames are kept, run the same command again to resume"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``render`` subcommand's arguments."""
    r = sub.add_parser("render", help="render a dataset spec (TOML) into a dataset folder")
    r.add_argument("spec", type=Path, metavar="SPEC",
                   help="dataset spec, e.g. scenes/orifl190_calib.toml")
    r.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="dataset folder to write (resumable)")
    r.add_argument("--frames", type=int, metavar="N",
                   help="render only the first N frames (of a rig: the first N poses, every "
                        "camera)")
    r.add_argument("--spp", type=int, metavar="N",
                   help="samples per pixel (overrides render.spp)")
    r.add_argument("--seed", type=int, metavar="N",
                   help="seed of poses and noise (overrides seed)")
    r.add_argument("--resolution", type=resolution, metavar="WxH",
                   help="image size; the intrinsics scale with it")
    r.add_argument("--variant", help="Mitsuba variant (default: the spec's, llvm_ad_rgb)")
    r.add_argument("--overwrite", action="store_true",
                   help="write into --out even if it holds another dataset or files omnisynth "
                        "did not write; stale frames are removed")
    r.add_argument("--dry-run", action="store_true",
                   help="check the spec, the truth, memory, the variant and --out, print what "
                        "would be rendered, write nothing")
    add_executor_arguments(r)


def add_executor_arguments(r: argparse.ArgumentParser) -> None:
    """--executor, --ray-address, --workers (every command that renders many frames)."""
    r.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="where frames render: this process (default) or Ray tasks whose "
                        "files this process writes")
    r.add_argument("--ray-address", metavar="ADDR",
                   help="Ray cluster to join (default: start a local one); --executor ray")
    r.add_argument("--workers", type=int, metavar="N",
                   help="Ray workers, each holding the scene (default 1); --executor ray")


def spec_inputs(spec_file: Path, spec: Any) -> Iterator[tuple[str, Path]]:
    """What a render of ``spec`` reads (for core.reporting.check_apart): the spec file and
    every file the spec names (its ``inputs``: a scene file, a TUM file, what they load)."""
    yield "SPEC", Path(spec_file)
    for name in getattr(spec, "inputs", {}) or {}:
        yield "the spec's file", spec.input_path(name)


def executor_from(args: argparse.Namespace) -> object:
    """The executor the flags ask for (render.executors.make_executor)."""
    from omnisynth.render.executors import make_executor

    return make_executor(args.executor, args.ray_address, args.workers)


def run(args: argparse.Namespace) -> int:
    """Render with a progress bar (frames rendered or skipped as already complete)."""
    from omnisynth.core.reporting import check_apart
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.overrides import Overrides, apply_overrides
    from omnisynth.render.spec import load_spec

    spec = apply_overrides(load_spec(args.spec), Overrides(
        frames=args.frames, spp=args.spp, seed=args.seed, resolution=args.resolution,
        variant=args.variant))
    check_apart(args.out, spec_inputs(args.spec, spec))  # --out never holds what it reads
    executor = executor_from(args)
    if args.dry_run:
        plan = write_dataset(spec, args.out, frame_limit=args.frames, overwrite=args.overwrite,
                             dry_run=True, executor=executor)
        print(f"{spec.name}: {plan['frames']} frames, {plan['complete']} already complete in "
              f"{args.out}, {plan['frames'] - plan['complete']} to render (dry run: nothing "
              "written)")
        return 0
    what, unit = ((f"rendering {spec.name}", "frame") if spec.rig is None else
                  (f"rendering {spec.name} ({len(spec.rig)} cameras a pose)", "image"))
    with ProgressCallback(what, unit) as progress:  # opens at frame 1
        dataset = write_dataset(spec, args.out, frame_limit=args.frames,
                                overwrite=args.overwrite, progress=progress, executor=executor)
    if spec.rig is None:
        print(f"wrote {len(dataset['frames'])} frames to {args.out}")
    else:
        poses = len(dataset["frames"]) // len(spec.rig)
        print(f"wrote {poses} rig poses x {len(spec.rig)} cameras = {len(dataset['frames'])} "
              f"images to {args.out}")
    return 0
