"""Every registry model through the ``omnidir`` plugin: exactness, validity and render cost.

For each camera of ``tests/render/test_sensor.py``'s ``MODEL_CASES`` (ucm, eucm, ds, kb4,
pinhole_radtan8; scaled to the chosen size) and the unified model (the paper's ORIFL190-3 and a
distorted Mei camera, the baseline), one ray per pixel centre is traced in a closed box
(render/geometry_pass.py) and each hit is projected back through an independent reference: the
test's closed forms from the papers, cv2.fisheye (kb4, z > 0 checked), cv2.projectPoints
(rational), cv2.omnidir.projectPoints (unified). Printed per camera:

* ``valid``, ``invalid``: pixels numpy's ``unproject`` lifts or not; ``>90``: valid rays past
  90 degrees;
* ``mean px``, ``max px``: reprojection error of the hits (float32 rays and hits);
* ``w!=mask``, ``hit!=mask``: pixels whose sensor weight, or whose hit, disagrees with numpy's
  mask (0 is the goal; a pixel centre within float32 rounding of an edge can differ);
* ``rays ms`` (the geometry pass) and ``render ms`` (the textured room of
  scenes/room_views.toml, path traced at ``--spp``), medians of ``--repeats`` interleaved runs
  after a warm-up, each with its ratio to the ORIFL190 omnidir camera measured in the same run.

Run: ``.venv/bin/python bench/model_geometry.py [--size 320x240] [--spp 16] [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

import cv2
import mitsuba as mi
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def omnidir_reference(cam, points: np.ndarray) -> np.ndarray:
    """cv2.omnidir.projectPoints (Mei's model, any angle up to its fold)."""
    uv, _ = cv2.omnidir.projectPoints(points.reshape(-1, 1, 3), np.zeros((1, 3)),
                                      np.zeros((1, 3)), cam.K, cam.xi, cam.D.reshape(1, 4))
    return uv.reshape(-1, 2)


def wall_ms(function, repeats: int) -> list[float]:
    """Wall times (ms) of ``repeats`` calls."""
    out = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        out.append(1e3 * (time.perf_counter() - start))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="320x240", help="WxH of every camera")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--variant", default="llvm_ad_rgb")
    args = parser.parse_args()
    width, height = (int(n) for n in args.size.lower().split("x"))

    mi.set_variant(args.variant)
    from omnisynth import render
    from omnisynth.render.cameras import ORIFL190, UnifiedCamera
    from omnisynth.render.cameras.scaling import scaled
    from omnisynth.render.geometry_pass import geometry_layers
    from omnisynth.render.scene import build_frames, omnidir_sensor_dict, scene_dict
    from omnisynth.render.spec import load_spec
    from tests.render.test_sensor import (
        MODEL_CASES,
        T_WORLD_MODEL_CAM,
        _box,
        _model_hits,
    )

    render.register()
    cameras = {
        "omnidir-orifl190": (ORIFL190, omnidir_reference),
        "omnidir-distorted": (UnifiedCamera(width=640, height=480, fu=870.6, fv=868.34, s=1.5,
                                            u0=327.37, v0=231.87, xi=2.916, k1=-0.08, k2=0.02,
                                            p1=0.002, p2=-0.0015), omnidir_reference),
        **{name: (camera, reference) for name, (camera, reference, _, _) in MODEL_CASES.items()},
    }
    cameras = {name: (scaled(cam, width, height), ref)
               for name, (cam, ref) in cameras.items()}

    box = _box(mi)
    spec = load_spec(ROOT / "scenes" / "room_views.toml")
    room = mi.load_dict(scene_dict(spec))
    t_room = build_frames(spec)[1].T_world_cam
    rows = {}
    for name, (camera, reference) in cameras.items():
        layers, weight, cam_pts, hit = _model_hits(mi, camera, box)
        valid = camera.unproject(camera.pixel_grid())[1]
        err = np.linalg.norm(reference(camera, cam_pts) - camera.pixel_grid()[hit], axis=1)
        cos = np.clip(cam_pts[:, 2] / np.linalg.norm(cam_pts, axis=1), -1.0, 1.0)
        rows[name] = {"valid": int(valid.sum()), "invalid": int((~valid).sum()),
                      "past_90": int((np.degrees(np.arccos(cos)) > 90).sum()),
                      "mean": float(err.mean()), "max": float(err.max()),
                      "weight": int(((weight > 0) != valid).sum()),
                      "hit": int((hit != valid).sum())}

    # timing: every sensor built and warmed up first, then interleaved repeats
    geometry_sensors = {name: mi.load_dict(omnidir_sensor_dict(cam, T_WORLD_MODEL_CAM, {
        "type": "stratified", "sample_count": 1, "jitter": False}))
        for name, (cam, _) in cameras.items()}
    render_sensors = {name: mi.load_dict(omnidir_sensor_dict(cam, t_room, {
        "type": "independent", "sample_count": args.spp}))
        for name, (cam, _) in cameras.items()}
    for name in cameras:
        geometry_layers(mi, box, geometry_sensors[name])
        np.asarray(mi.render(room, sensor=render_sensors[name], seed=0))
    rays_ms: dict[str, list[float]] = {name: [] for name in cameras}
    render_ms: dict[str, list[float]] = {name: [] for name in cameras}
    for rep in range(args.repeats):
        for name in cameras:
            rays_ms[name] += wall_ms(lambda n=name: geometry_layers(mi, box,
                                                                     geometry_sensors[n]), 1)
            render_ms[name] += wall_ms(lambda n=name, r=rep: np.asarray(
                mi.render(room, sensor=render_sensors[n], seed=r + 1)), 1)
    base_rays = statistics.median(rays_ms["omnidir-orifl190"])
    base_render = statistics.median(render_ms["omnidir-orifl190"])

    print(f"variant {args.variant}, {width}x{height}, closed box (errors, masks); room at "
          f"{args.spp} spp (render); medians of {args.repeats} interleaved runs; ratios to "
          "omnidir-orifl190 in this run")
    header = (f"{'camera':<19} {'valid':>6} {'invalid':>7} {'>90':>6} {'mean px':>8} "
              f"{'max px':>8} {'w!=mask':>7} {'hit!=mask':>9} {'rays ms':>8} {'ratio':>5} "
              f"{'render ms':>9} {'ratio':>5}")
    print(header)
    print("-" * len(header))
    for name, row in rows.items():
        rays = statistics.median(rays_ms[name])
        rend = statistics.median(render_ms[name])
        print(f"{name:<19} {row['valid']:>6} {row['invalid']:>7} {row['past_90']:>6} "
              f"{row['mean']:>8.1e} {row['max']:>8.1e} {row['weight']:>7} {row['hit']:>9} "
              f"{rays:>8.1f} {rays / base_rays:>5.2f} {rend:>9.1f} {rend / base_render:>5.2f}")
    worst = max(row["max"] for row in rows.values())
    print(f"worst reprojection error {worst:.1e} px ({'within' if worst < 0.05 else 'BEYOND'} "
          f"the tests' 0.05 px); mask disagreements "
          f"{sum(row['weight'] + row['hit'] for row in rows.values())}; "
          f"{math.fsum(r['past_90'] for r in rows.values()):.0f} rays past 90 degrees in all")


if __name__ == "__main__":
    main()
