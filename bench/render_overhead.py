"""Cost of the omnidir sensor against Mitsuba's built-in perspective sensor.

The same scene (the textured room of scenes/room_views.toml) is rendered at 640x480 with
16 and 64 spp by:

* ``perspective``: Mitsuba's sensor, 90 degrees horizontal field of view;
* ``omnidir``: our plugin with the same pinhole (xi = 0, same rays: the pure overhead);
* ``omnidir+dist``: the same with k1, k2, p1, p2 set (``NEWTON_ITERATIONS`` = 10 Newton
  steps of undistortion per ray);
* ``fisheye``: the paper's camera (xi = 2.916), other rays, shown for reference.

Renders are interleaved in one process after a warm-up (kernel compilation); the median of
each is reported with its ratio to the perspective median of the same spp. Then the default
calibration spec is written end to end (both passes, EXR and PNG) and its frames per second
printed. Run: ``.venv/bin/python bench/render_overhead.py [--repeats N]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import tempfile
import time
from pathlib import Path

import mitsuba as mi
import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--variant", default="llvm_ad_rgb")
    parser.add_argument("--skip-dataset", action="store_true")
    args = parser.parse_args()

    mi.set_variant(args.variant)
    from omnisynth import render
    from omnisynth.render.cameras import ORIFL190, UnifiedCamera
    from omnisynth.render.poses import mitsuba_to_world
    from omnisynth.render.scene import build_frames, film_dict, omnidir_sensor_dict, scene_dict
    from omnisynth.render.spec import load_spec

    render.register()
    spec = load_spec(ROOT / "scenes" / "room_views.toml")
    scene = mi.load_dict(scene_dict(spec))
    t_world_cam = build_frames(spec)[1].T_world_cam
    width, height, fov = 640, 480, 90.0
    f = width / (2 * math.tan(math.radians(fov) / 2))
    pinhole = UnifiedCamera(width=width, height=height, fu=f, fv=f, u0=width / 2 - 0.5,
                            v0=height / 2 - 0.5, xi=0.0)
    distorted = pinhole.with_params({"k1": -0.08, "k2": 0.01, "p1": 0.001, "p2": -0.001})

    def sensors(spp: int) -> dict[str, object]:
        sampler = {"type": "independent", "sample_count": spp}
        return {
            "perspective": mi.load_dict({
                "type": "perspective", "fov": fov, "fov_axis": "x", "film": film_dict(pinhole),
                "to_world": mi.ScalarTransform4f(mitsuba_to_world(t_world_cam).tolist()),
                "sampler": sampler}),
            "omnidir": mi.load_dict(omnidir_sensor_dict(pinhole, t_world_cam, sampler)),
            "omnidir+dist": mi.load_dict(omnidir_sensor_dict(distorted, t_world_cam, sampler)),
            "fisheye": mi.load_dict(omnidir_sensor_dict(ORIFL190, t_world_cam, sampler)),
        }

    print(f"variant {args.variant}, 640x480, median of {args.repeats} interleaved renders")
    print(f"{'spp':>4} {'sensor':<14} {'median s':>9} {'ratio':>6}")
    for spp in (16, 64):
        group = sensors(spp)
        for sensor in group.values():  # warm-up: compile every kernel once
            np.asarray(mi.render(scene, sensor=sensor, seed=0))
        times: dict[str, list[float]] = {name: [] for name in group}
        for rep in range(args.repeats):
            for name, sensor in group.items():
                start = time.perf_counter()
                np.asarray(mi.render(scene, sensor=sensor, seed=rep + 1))  # forces evaluation
                times[name].append(time.perf_counter() - start)
        base = statistics.median(times["perspective"])
        for name, values in times.items():
            med = statistics.median(values)
            print(f"{spp:>4} {name:<14} {med:>9.4f} {med / base:>6.3f}")

    if not args.skip_dataset:
        from omnisynth.render.dataset import write_dataset

        calib = load_spec(ROOT / "scenes" / "orifl190_calib.toml")
        calib = dataclasses.replace(calib, render=dataclasses.replace(calib.render,
                                                                      variant=args.variant))
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            data = write_dataset(calib, Path(tmp))
            elapsed = time.perf_counter() - start
        n = len(data["frames"])
        print(f"orifl190_calib: {n} frames at {calib.render.spp} spp in {elapsed:.1f} s "
              f"= {n / elapsed:.2f} frames/s (RGB + geometry pass, EXR + PNG, checksums)")


if __name__ == "__main__":
    main()
