"""The renderer's geometry against the model, measured on full datasets (not a speed bench).

* AOV geometry: every pixel's rendered hit point (EXR ``position`` layers, one ray through the
  pixel centre) projected by the true model, against that pixel's centre: mean and max in
  pixels, also beyond 90 degrees off-axis; for ``scenes/room_views.toml`` and the first
  ``--calib-frames`` frames of ``scenes/orifl190_calib.toml``.
* xi = 0 against Mitsuba's ``perspective`` sensor: the same room, sampler and seed, 320x240 at
  16 spp; mean |difference| relative to the mean radiance.
* Validity: the sensor's zero-weight pixels against the EXR ``valid`` layer for a camera with
  skew and all four distortion terms (pixels that disagree).

Run: ``.venv/bin/python bench/geometry_figures.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import tempfile
from pathlib import Path

import mitsuba as mi
import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def hit_errors(root: Path) -> tuple[np.ndarray, np.ndarray]:
    """(pixel errors, angles in degrees) of every valid pixel that hit something."""
    import json

    from omnisynth.core.geometry import transform_points
    from omnisynth.render.cameras import UnifiedCamera
    from omnisynth.render.exr import read_exr

    data = json.loads((root / "dataset.json").read_text())
    camera = UnifiedCamera.from_dict(data["camera"]["parameters"])
    errors, angles = [], []
    for frame in data["frames"]:
        layers = read_exr(root / frame["exr"])
        hit = (layers["distance"] > 0) & (layers["valid"] > 0)
        world = np.stack([layers[f"position.{a}"] for a in "XYZ"], axis=-1)[hit]
        pts = transform_points(np.array(frame["T_cam_world"]), world.astype(np.float64))
        uv, _ = camera.project(pts)
        errors.append(np.linalg.norm(uv - camera.pixel_grid()[hit], axis=1))
        angles.append(np.degrees(np.arccos(np.clip(
            pts[:, 2] / np.linalg.norm(pts, axis=1), -1, 1))))
    return np.concatenate(errors), np.concatenate(angles)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calib-frames", type=int, default=25)
    args = parser.parse_args()
    mi.set_variant("llvm_ad_rgb")
    from omnisynth import render
    from omnisynth.render.cameras import UnifiedCamera
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.exr import read_exr
    from omnisynth.render.poses import mitsuba_to_world
    from omnisynth.render.scene import (
        build_frames,
        centre_sampler,
        film_dict,
        omnidir_sensor_dict,
        scene_dict,
    )
    from omnisynth.render.spec import load_spec

    render.register()
    room = load_spec(ROOT / "scenes" / "room_views.toml")
    calib = load_spec(ROOT / "scenes" / "orifl190_calib.toml")
    with tempfile.TemporaryDirectory() as tmp:
        for name, spec, frames in (("room_views", room, None),
                                   ("orifl190_calib", calib, args.calib_frames)):
            spec = dataclasses.replace(spec, render=dataclasses.replace(spec.render, spp=4))
            out = Path(tmp) / name
            write_dataset(spec, out, frame_limit=frames)
            err, theta = hit_errors(out)
            back = theta > 90
            print(f"AOV geometry {name}: {err.size} pixels, mean {err.mean():.2e} px, "
                  f"max {err.max():.2e} px; beyond 90 deg {back.sum()} pixels, max "
                  f"{err[back].max() if back.any() else float('nan'):.2e} px")

        width, height, fov = 320, 240, 90.0
        f = width / (2 * math.tan(math.radians(fov) / 2))
        pinhole = UnifiedCamera(width=width, height=height, fu=f, fv=f, u0=width / 2 - 0.5,
                                v0=height / 2 - 0.5, xi=0.0)
        spec = dataclasses.replace(room, render=dataclasses.replace(room.render, spp=16))
        scene = mi.load_dict(scene_dict(spec))
        t_world_cam = build_frames(spec)[1].T_world_cam
        sampler = {"type": "independent", "sample_count": 16}
        ours = mi.load_dict(omnidir_sensor_dict(pinhole, t_world_cam, sampler))
        theirs = mi.load_dict({
            "type": "perspective", "fov": fov, "fov_axis": "x", "film": film_dict(pinhole),
            "to_world": mi.ScalarTransform4f(mitsuba_to_world(t_world_cam).tolist()),
            "sampler": sampler})
        a = np.array(mi.render(scene, sensor=ours, seed=7))
        b = np.array(mi.render(scene, sensor=theirs, seed=7))
        print(f"xi = 0 vs perspective: mean |diff| {np.abs(a - b).mean() / b.mean():.2e} of the "
              "mean radiance")

        distorted = UnifiedCamera(width=640, height=480, fu=870.6, fv=868.34, s=1.5, u0=327.37,
                                  v0=231.87, xi=2.916, k1=-0.08, k2=0.02, p1=0.002, p2=-0.0015)
        out = Path(tmp) / "distorted"
        spec = dataclasses.replace(room, camera=distorted,
                                   render=dataclasses.replace(room.render, spp=1))
        data = write_dataset(spec, out, frame_limit=1)
        valid = read_exr(out / data["frames"][0]["exr"])["valid"] > 0
        sky = mi.load_dict({"type": "scene", "sky": {"type": "constant", "radiance": 1.0},
                            "integrator": {"type": "path", "max_depth": 2}})
        sensor = mi.load_dict(omnidir_sensor_dict(distorted, np.eye(4), centre_sampler()))
        weighted = np.array(mi.render(sky, sensor=sensor))[..., 0] > 0
        print(f"validity, distorted + skewed camera: {int((weighted != valid).sum())} of "
              f"{valid.size} pixels disagree ({int((~valid).sum())} invalid)")


if __name__ == "__main__":
    main()
