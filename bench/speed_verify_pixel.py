"""Speed of ``verify`` and of a frame's pixel, each against its floor, measured in one run.

1. **verify**: ``verify_dataset`` in full on the default calibration dataset (25 views,
   640x480) against the floor of reading it: sha256 of every listed file plus decoding every
   PNG (Pillow) and every EXR (render.exr.read_exr), one file after the other in one thread
   (what ``verify`` cannot do without). Both on the same files, interleaved, median of
   ``--repeats``. Printed for a dataset of this omnisynth's format (rendered here) with a
   thread per core and with one, for one of format 1 (``--old DATASET``, default
   outputs/ci/orifl190_calib when it is there: the Poisson rule; one thread is the check as it
   was before), and the records' check that ``validate`` runs first (items 7 to 10 of verify,
   no file decoded) beside the quick check.
2. **A frame's pixel**: the scene of the calibration spec rendered at 320x240 and 640x480
   with 1, 4 and 16 spp; for each, the median over ``--frames`` frames of one frame's path in
   this process: our ``omnidir`` render (RGB and geometry passes), the encoding (PNG after the
   response, EXR; render.encode.encode_frame with its helper thread) and the sha256 of both
   files, by each dataset format's rules in turn on the same layers (3: RLE EXRs, 2: ZIP
   EXRs, both format 2's PNG; 1: ZIP EXRs and the Poisson PNG, the rule before); and
   Mitsuba's ``perspective`` sensor (90 degrees, same film and spp, RGB only:
   the floor), interleaved. ``t = a + b px + c px spp`` is fitted by least squares (a: per
   frame, b: per pixel, c: per sample) to the wall time and to the CPU time (every thread: the
   work, which a shared machine's load changes less).

``rows()`` gives ``(name, seconds, floor seconds)`` for bench/speed.py. Run:
``.venv/bin/python bench/speed_verify_pixel.py [--repeats 5] [--frames 3] [--skip-frame]``.
The machine's load average is printed with the figures: on a shared machine, read the ratios.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "scenes" / "orifl190_calib.toml"
OLD_DATASET = ROOT / "outputs" / "ci" / "orifl190_calib"
SIZES = ((320, 240), (640, 480))
SPPS = (1, 4, 16)
REPORT_PX = 640 * 480
"""The per-pixel and per-sample costs are given for a 640x480 frame (at 1 spp)."""
FRAME_FORMATS = (3, 2, 1)
"""The dataset formats whose files a frame's path is timed with (render.dataset_format)."""
_FORMAT_NAMES = {3: "format 3", 2: "format 2", 1: "format 1 (before)"}


def load_average() -> str:
    """``uptime``'s three load averages."""
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


# ---------------------------------------------------------------------------------------------
# verify against hashing plus decoding
# ---------------------------------------------------------------------------------------------


def read_floor(root: Path) -> float:
    """Seconds to sha256 every file dataset.json lists and decode every PNG and EXR, in one
    thread (the least any full check must do)."""
    from PIL import Image

    from omnisynth.render.exr import read_exr

    files = json.loads((root / "dataset.json").read_text())["files"]
    start = time.perf_counter()
    for name, digest in files.items():
        data = (root / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == digest, name
        if name.endswith(".png"):
            with Image.open(io.BytesIO(data)) as img:
                img.load()
                np.asarray(img)
        elif name.endswith(".exr"):
            read_exr(root / name)
    return time.perf_counter() - start


def timed(fn: Callable[[], object]) -> float:
    """Wall seconds of one call."""
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def render_dataset(out: Path) -> Path:
    """The default calibration dataset (this omnisynth's format), written into ``out``."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec

    write_dataset(load_spec(SPEC), out)
    return out


def verify_figures(new: Path, old: Path | None, repeats: int) -> dict[str, tuple[float, float]]:
    """Median seconds of each check and of its floor, interleaved (see the module)."""
    from omnisynth.render.dataset_format import FORMAT_VERSION
    from omnisynth.validate.dataset.verify import verify_dataset

    def check(root: Path, **kw: object) -> Callable[[], None]:
        def run() -> None:
            problems = verify_dataset(root, **kw)
            assert problems == [], problems[:3]
        return run

    cases: dict[str, tuple[Callable[[], object], Callable[[], float]]] = {
        f"verify full, format {FORMAT_VERSION} (a thread per core)": (
            check(new), lambda: read_floor(new)),
        f"verify full, format {FORMAT_VERSION}, 1 thread": (
            check(new, workers=1), lambda: read_floor(new)),
        "records' check before validate (vs quick check)": (
            check(new, full=False, records=True), lambda: timed(check(new, full=False))),
    }
    if old is not None:
        cases["verify full, format 1 dataset, 1 thread (before)"] = (
            check(old, workers=1), lambda: read_floor(old))
        cases["verify full, format 1 dataset (a thread per core)"] = (
            check(old), lambda: read_floor(old))
    for fn, floor in cases.values():  # warm: imports, the page cache, the tables
        fn()
        floor()
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in cases}
    for _ in range(repeats):
        for name, (fn, floor) in cases.items():
            times[name].append((timed(fn), floor()))
    return {name: (statistics.median(t for t, _ in v), statistics.median(f for _, f in v))
            for name, v in times.items()}


# ---------------------------------------------------------------------------------------------
# a frame's per-pixel and per-sample cost
# ---------------------------------------------------------------------------------------------


def _both(fn: Callable[[], object]) -> tuple[object, float, float]:
    """``fn()``, its wall seconds and its CPU seconds (every thread of the process)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def frame_samples(frames: int) -> list[dict[str, object]]:
    """For each size and spp: the median wall and CPU seconds of a frame's path (ours with
    each format's files, and the perspective floor)."""
    from omnisynth.render.spec import load_spec

    base = load_spec(SPEC)
    out = []
    with ThreadPoolExecutor(1, thread_name_prefix="bench-exr") as helper:
        for width, height in SIZES:
            for spp in SPPS:
                spec = dataclasses.replace(
                    base, camera=base.camera.scaled(width, height),
                    render=dataclasses.replace(base.render, spp=spp))
                out.append({"width": width, "height": height, "spp": spp,
                            **config_samples(spec, frames, helper)})
    return out


def config_samples(spec: object, frames: int, helper: ThreadPoolExecutor
                   ) -> dict[str, tuple[float, float]]:
    """Median (wall, CPU) seconds of each part of ``frames`` frames of ``spec`` after one
    warm-up frame: ``render`` (ours, both passes), ``encode v3``, ``encode v2`` and
    ``encode v1`` (the encoding and sha256 of the same layers by each format's rules) and
    ``perspective``."""
    import mitsuba as mi

    from omnisynth.render.encode import encode_frame
    from omnisynth.render.frame_renderer import FrameRenderer
    from omnisynth.render.poses import mitsuba_to_world
    from omnisynth.render.scene import build_frames, film_dict

    renderer = FrameRenderer(spec)

    def perspective(frame: object) -> np.ndarray:
        sensor = mi.load_dict({
            "type": "perspective", "fov": 90.0, "fov_axis": "x",
            "film": film_dict(spec.camera),
            "to_world": mi.ScalarTransform4f(mitsuba_to_world(frame.T_world_cam).tolist()),
            "sampler": {"type": "independent", "sample_count": spec.render.spp}})
        return np.array(mi.render(renderer.scene, sensor=sensor, seed=frame.index))

    def encoded(frame: object, layers: dict[str, np.ndarray], version: int) -> list[str]:
        files = encode_frame(spec, frame.index, layers, helper, version=version)
        return [hashlib.sha256(b).hexdigest() for b in files.values()]

    parts: dict[str, list[tuple[float, float]]] = {}
    for k, frame in enumerate(build_frames(spec)[:frames + 1]):
        layers, wall, cpu = _both(lambda f=frame: renderer.render(f))
        time.sleep(0.05)  # Dr.Jit's idle workers spin a while after a kernel
        got = {"render": (wall, cpu)}
        for version in FRAME_FORMATS:
            _, wall, cpu = _both(lambda f=frame, la=layers, v=version: encoded(f, la, v))
            got[f"encode v{version}"] = (wall, cpu)
        _, wall, cpu = _both(lambda f=frame: perspective(f))
        time.sleep(0.05)
        got["perspective"] = (wall, cpu)
        if k == 0:
            continue  # warm-up: kernels compiled, memory faulted in
        for name, value in got.items():
            parts.setdefault(name, []).append(value)
    return {name: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
            for name, v in parts.items()}


def fit(samples: list[dict[str, object]], value: Callable[[dict[str, object]], float]
        ) -> tuple[float, float, float]:
    """Least-squares ``t = a + b px + c px spp``: (a s, b s/px, c s/sample)."""
    design = np.array([[1.0, s["width"] * s["height"], s["width"] * s["height"] * s["spp"]]
                       for s in samples])
    y = np.array([value(s) for s in samples])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    return float(coef[0]), float(coef[1]), float(coef[2])


def frame_fits(samples: list[dict[str, object]]) -> dict[str, dict[str, tuple[float, ...]]]:
    """The fits of each path: ours by each format (format 1: before), the perspective floor,
    and the encoding alone of each format; by clock ("wall", "cpu")."""
    paths = {f"ours, {_FORMAT_NAMES[v]}": lambda s, i, v=v: s["render"][i] + s[f"encode v{v}"][i]
             for v in FRAME_FORMATS}
    paths["perspective (floor)"] = lambda s, i: s["perspective"][i]
    paths.update({f"encoding + sha256, format {v}": lambda s, i, v=v: s[f"encode v{v}"][i]
                  for v in FRAME_FORMATS})
    return {clock: {name: fit(samples, lambda s, f=f, i=i: f(s, i))
                    for name, f in paths.items()}
            for i, clock in enumerate(("wall", "cpu"))}


# ---------------------------------------------------------------------------------------------


def measure(repeats: int = 5, frames: int = 3, old: Path | None = OLD_DATASET,
            skip_frame: bool = False, dataset: Path | None = None
            ) -> tuple[dict[str, tuple[float, float]], dict[str, dict[str, tuple[float, ...]]]]:
    """Both sections' figures: verify's (seconds, floor) and the frame fits by clock."""
    old = old if old is not None and (old / "dataset.json").is_file() else None
    with tempfile.TemporaryDirectory() as tmp:
        new = dataset or render_dataset(Path(tmp) / "orifl190_calib")
        verify = verify_figures(new, old, repeats)
    fits = {} if skip_frame else frame_fits(frame_samples(frames))
    return verify, fits


def rows(repeats: int = 5, frames: int = 3) -> list[tuple[str, float, float]]:
    """``(name, seconds, floor seconds)``: each check of verify against hashing plus decoding
    the same files; a 640x480 frame's per-pixel work (CPU seconds, 1 spp) of ours in each
    format against the perspective sensor's, and its per-sample work likewise."""
    verify, fits = measure(repeats, frames)
    out = [(name, t, floor) for name, (t, floor) in verify.items()]
    cpu = fits["cpu"]
    floor = cpu["perspective (floor)"]
    for name in (f"ours, {_FORMAT_NAMES[v]}" for v in FRAME_FORMATS):
        out.append((f"frame per-pixel CPU, 640x480, {name}", cpu[name][1] * REPORT_PX,
                    floor[1] * REPORT_PX))
        out.append((f"frame per-sample CPU, 640x480 x 1 spp, {name}", cpu[name][2] * REPORT_PX,
                    floor[2] * REPORT_PX))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--frames", type=int, default=3, help="frames timed per size and spp")
    parser.add_argument("--old", type=Path, default=OLD_DATASET,
                        help="a format-1 dataset of the default spec (default: %(default)s)")
    parser.add_argument("--dataset", type=Path, default=None,
                        help="a format-2 dataset of the default spec (default: render one)")
    parser.add_argument("--skip-frame", action="store_true")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores; load average before: {load_average()}", flush=True)
    verify, fits = measure(args.repeats, args.frames, args.old, args.skip_frame, args.dataset)
    print(f"verify on the default calibration dataset (25 views, 640x480), median of "
          f"{args.repeats} interleaved runs; floor: sha256 of every file + decoding every PNG "
          "and EXR, one thread")
    print(f"  {'':<50} {'s':>7} {'floor s':>8} {'x floor':>8}")
    for name, (t, floor) in verify.items():
        print(f"  {name:<50} {t:7.3f} {floor:8.3f} {t / floor:8.2f}")
    for clock, paths in fits.items():
        print(f"a frame's cost ({clock} time), fitted t = a + b px + c px spp over "
              f"{', '.join(f'{w}x{h}' for w, h in SIZES)} x {', '.join(map(str, SPPS))} spp:")
        print(f"  {'':<32} {'a ms/frame':>10} {'b ns/px':>8} {'c ns/sample':>11} "
              f"{'b x floor':>9} {'c x floor':>9}")
        floor = paths["perspective (floor)"]
        for name, (a, b, c) in paths.items():
            print(f"  {name:<32} {a * 1e3:10.1f} {b * 1e9:8.1f} {c * 1e9:11.2f} "
                  f"{b / floor[1]:9.2f} {c / floor[2]:9.2f}")
        before = paths[f"ours, {_FORMAT_NAMES[1]}"]
        for version in FRAME_FORMATS[:-1]:
            after = paths[f"ours, {_FORMAT_NAMES[version]}"]
            print(f"  per-pixel work, format {version} / format 1: "
                  f"{after[1] / before[1]:.3f}; per-sample: {after[2] / before[2]:.3f}")
    print(f"load average after: {load_average()}")


if __name__ == "__main__":
    main()
