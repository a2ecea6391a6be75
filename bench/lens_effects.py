"""Render-time cost of the lens effects (issue 24 items 1-2) against the base render, one run.

The shipped ORIFL190-3 calibration spec (scenes/orifl190_calib.toml: omnidir, a checkerboard,
an environment and a sphere light) renders its frame 0 at ``--resolution`` (default 320x240,
the intrinsics scaled) and ``--spp`` (default 16) with each lens of :data:`LENSES`: none (the
base), cos^4 vignetting, a polynomial vignetting, a thin lens (R = 3 mm focused at 0.3 m, the
board at about 0.6 m), a PSF sigma(theta) = 0.5 + 0.5 theta^2 px, and all of them. Each
renderer (FrameRenderer: Mitsuba's RGB and geometry passes, the vignetting layer) is warmed up
by one render; then ``--repeats`` renders of each, interleaved, and the median is taken. It
prints per lens: the median time (s), the ratio to the base's and the predicted blur at the
board (render/lens.py: board_blur, the frame record's ``blur``: circle of confusion radius and
PSF sigma, px).

Run: ``.venv/bin/python bench/lens_effects.py [--resolution 320x240] [--spp 16] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tomllib
from pathlib import Path

from omnisynth.render.dataset_format import frame_record
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.overrides import Overrides, apply_overrides
from omnisynth.render.scene import build_frames
from omnisynth.render.spec import parse_spec

SPEC = Path(__file__).resolve().parents[1] / "scenes" / "orifl190_calib.toml"
LENSES: dict[str, dict | None] = {
    "base": None,
    "cos4": {"vignetting": "cos4"},
    "polynomial": {"vignetting": [-0.25, 0.02]},
    "aperture": {"aperture_radius": 0.003, "focus_distance": 0.3},
    "psf": {"psf_sigma": [0.5, 0.5]},
    "all": {"vignetting": "cos4", "aperture_radius": 0.003, "focus_distance": 0.3,
            "psf_sigma": [0.5, 0.5]},
}


def renderer(lens: dict | None, resolution: tuple[int, int], spp: int
             ) -> tuple[FrameRenderer, object]:
    """The spec with ``lens`` as its [camera.lens] (none: the base), at the resolution and
    spp, and its frame 0."""
    data = tomllib.loads(SPEC.read_text())
    if lens is not None:
        data["camera"]["lens"] = lens
    spec = apply_overrides(parse_spec(data), Overrides(spp=spp, resolution=resolution))
    return FrameRenderer(spec), build_frames(spec)[0]


def main() -> None:
    """Parse the flags, render, print the table (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", default="320x240")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    width, height = (int(n) for n in args.resolution.lower().split("x"))
    runs = {name: renderer(lens, (width, height), args.spp) for name, lens in LENSES.items()}
    for made, frame in runs.values():
        made.render(frame)  # warm-up: the kernels compile
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, (made, frame) in runs.items():
            start = time.perf_counter()
            made.render(frame)
            times[name].append(time.perf_counter() - start)
    base = statistics.median(times["base"])
    print(f"ORIFL190-3 frame 0, {width}x{height}, {args.spp} spp, median of {args.repeats}")
    print(f"{'lens':<12}{'time s':>10}{'ratio':>8}{'coc px':>10}{'psf px':>10}")
    for name, (_, frame) in runs.items():
        median = statistics.median(times[name])
        blur = frame_record(frame)["targets"][0].get("blur") or {}
        print(f"{name:<12}{median:>10.3f}{median / base:>8.2f}"
              f"{blur.get('coc_radius_px', 0.0):>10.3f}{blur.get('psf_sigma_px', 0.0):>10.3f}")


if __name__ == "__main__":
    main()
