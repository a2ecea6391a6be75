"""The cost of each sensor effect (issue 24 item 3) against the base camera response, in one run.

One frame of the default calibration spec (scenes/orifl190_calib.toml, its noise model) is
rendered once at ``--resolution`` (default 640x480) and ``--spp`` (default 1); then the frame's
PNG (render.encode.png_and_record: the response, OpenCV's PNG encoder, and for auto-exposure
the board mask) is made ``--repeats`` times with each response below, interleaved (the machine
is shared: every round times every variant once, so a slow moment slows them all), and the
median of each is printed with its ratio to the base response's median and to the frame's
render time (Mitsuba's RGB and geometry passes, timed once):

    base         the spec's response (format 2: exposure, table noise, sRGB)
    bayer-raw    + an RGGB mosaic written raw (an 8-bit mono PNG)
    bayer-<m>    + the mosaic demosaiced by OpenCV (bilinear, ea, vng)
    fixed        + PRNU 1 % and DSNU 3 electrons (the pattern cached after the first frame;
                 its first build is printed apart)
    gain         + gain 10 electrons per 8-bit number (full-well clipping below white)
    exposure_s   exposure_s x sensitivity instead of exposure
    measured     a measured curve of 17 points instead of sRGB
    auto         + auto-exposure on the board's mean
    all          every effect at once (bilinear demosaic)

Run: ``.venv/bin/python bench/sensor_effects.py [--resolution 640x480] [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time
from pathlib import Path

from omnisynth.render import response as response_module
from omnisynth.render.encode import png_and_record
from omnisynth.render.overrides import Overrides, apply_overrides
from omnisynth.render.spec import load_spec
from omnisynth.render.spec_types import AutoExposure, Bayer, FixedPattern, SensorResponse

SPEC = Path(__file__).resolve().parents[1] / "scenes" / "orifl190_calib.toml"


def variants(base) -> dict[str, SensorResponse]:
    """The responses timed, by name (module docstring)."""
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    plain = SensorResponse(**fields)
    points = tuple((i / 16, (i / 16) ** (1 / 2.2)) for i in range(17))
    fw = base.noise.full_well
    return {
        "base": base,
        "bayer-raw": dataclasses.replace(plain, bayer=Bayer("RGGB", "raw")),
        "bayer-bilinear": dataclasses.replace(plain, bayer=Bayer("RGGB", "bilinear")),
        "bayer-ea": dataclasses.replace(plain, bayer=Bayer("RGGB", "ea")),
        "bayer-vng": dataclasses.replace(plain, bayer=Bayer("RGGB", "vng")),
        "fixed": dataclasses.replace(plain, fixed_pattern=FixedPattern(prnu=0.01, dsnu=3.0)),
        "gain": dataclasses.replace(plain, gain=10.0),
        "exposure_s": dataclasses.replace(plain, exposure_s=0.01, sensitivity=fw * 100.0),
        "measured": dataclasses.replace(plain, curve="measured", curve_points=points),
        "auto": dataclasses.replace(plain, auto_exposure=AutoExposure("mean", 0.3)),
        "all": dataclasses.replace(plain, bayer=Bayer("RGGB", "bilinear"),
                                   fixed_pattern=FixedPattern(prnu=0.01, dsnu=3.0), gain=10.0,
                                   curve="measured", curve_points=points,
                                   auto_exposure=AutoExposure("mean", 0.3)),
    }


def main() -> None:
    """Render one frame, time every variant's PNG, print the medians and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--resolution", default="640x480")
    parser.add_argument("--spp", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    width, height = map(int, args.resolution.split("x"))
    spec = apply_overrides(load_spec(SPEC), Overrides(resolution=(width, height), spp=args.spp))
    from omnisynth.render.frame_renderer import FrameRenderer
    from omnisynth.render.scene import build_frames

    frame = build_frames(spec)[0]
    renderer = FrameRenderer(spec)
    renderer.render(frame)  # the kernels compiled
    start = time.perf_counter()
    layers = renderer.render(frame)
    render_s = time.perf_counter() - start
    responses = variants(spec.response)
    specs = {name: dataclasses.replace(spec, response=r) for name, r in responses.items()}
    start = time.perf_counter()
    png_and_record(specs["fixed"], frame.stream, layers)
    first_fixed = time.perf_counter() - start  # builds the fixed pattern (then cached)
    for s in specs.values():  # every table built before timing
        response_module.response_tables(s.response)
        png_and_record(s, frame.stream, layers)
    times: dict[str, list[float]] = {name: [] for name in specs}
    for _ in range(args.repeats):
        for name, s in specs.items():
            start = time.perf_counter()
            png_and_record(s, frame.stream, layers)
            times[name].append(time.perf_counter() - start)
    base = statistics.median(times["base"])
    print(f"{width}x{height}, spp {args.spp}, {args.repeats} interleaved repeats; the frame's "
          f"render (RGB + geometry): {render_s * 1e3:.1f} ms")
    print(f"{'variant':<16}{'PNG ms':>9}{'x base':>9}{'+% of a frame':>15}")
    for name, values in times.items():
        median = statistics.median(values)
        extra = (median - base) / (render_s + base) * 100
        print(f"{name:<16}{median * 1e3:>9.2f}{median / base:>9.2f}{extra:>14.1f}%")
    print(f"fixed pattern's first frame (the pattern built): {first_fixed * 1e3:.2f} ms")


if __name__ == "__main__":
    main()
