"""Render time of a rig frame against the sum of its cameras rendered alone (issue 22).

The rig spec (default scenes/t265_stereo.toml) is written end to end (``write_dataset``: both
passes, EXR and PNG, every camera of every pose), then each camera alone as a one-camera spec
with the very poses it has in the rig (T_world_cam = T_world_rig T_rig_cam, a trajectory of
those poses), the same spp, resolution and seed. The runs alternate (rig, cam0, cam1, ...,
repeated) so machine load falls on all of them alike; the median of each is reported, and the
ratio rig / (sum of the cameras alone): 1.0 means the rig costs exactly its cameras (one scene
load shared by them is the only saving a rig can have).

Run: ``.venv/bin/python bench/rig_render.py [--spec S] [--frames N] [--spp N]
[--resolution WxH] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spec", type=Path, default=ROOT / "scenes" / "t265_stereo.toml")
    parser.add_argument("--frames", type=int, default=4, help="rig poses")
    parser.add_argument("--spp", type=int, default=8)
    parser.add_argument("--resolution", default=None, metavar="WxH")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.overrides import Overrides, apply_overrides
    from omnisynth.render.scene import build_frames
    from omnisynth.render.spec import load_spec
    from omnisynth.render.spec_types import TrajectoryViews

    size = tuple(int(v) for v in args.resolution.split("x")) if args.resolution else None
    rig_spec = apply_overrides(load_spec(args.spec), Overrides(spp=args.spp, resolution=size))
    if rig_spec.rig is None:
        raise SystemExit(f"{args.spec}: not a rig spec")
    frames = build_frames(rig_spec)[:args.frames * len(rig_spec.rig)]
    alone = {}
    for member in rig_spec.rig:
        poses = tuple(f.T_world_cam for f in frames if f.camera == member.name)
        views = TrajectoryViews(timestamps_ns=tuple(range(len(poses))), poses=poses)
        alone[member.name] = dataclasses.replace(rig_spec, rig=None, camera=member.camera,
                                                 views=views)
    runs = {"rig": (rig_spec, args.frames)} | {n: (s, None) for n, s in alone.items()}
    times: dict[str, list[float]] = {name: [] for name in runs}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats + 1):  # the first round warms up (kernels compiled)
            for name, (spec, limit) in runs.items():
                out = Path(tmp) / f"{name}_{repeat}"
                start = time.perf_counter()
                write_dataset(spec, out, frame_limit=limit)
                if repeat:
                    times[name].append(time.perf_counter() - start)
    medians = {name: statistics.median(t) for name, t in times.items()}
    cameras = sum(medians[n] for n in alone)
    w, h = rig_spec.camera.width, rig_spec.camera.height
    print(f"{args.spec.name}: {len(rig_spec.rig)} cameras at {w}x{h}, {args.frames} poses, "
          f"{args.spp} spp, median of {args.repeats} (after a warm-up round)")
    print("| run | seconds | per pose s |")
    print("|---|---|---|")
    for name, seconds in medians.items():
        print(f"| {name} | {seconds:.3f} | {seconds / args.frames:.3f} |")
    print(f"| cameras alone, summed | {cameras:.3f} | {cameras / args.frames:.3f} |")
    print(f"rig / sum of its cameras alone: {medians['rig'] / cameras:.3f}")


if __name__ == "__main__":
    main()
