"""Throughput of the dataset writer: one machine against its floor, and Ray's scaling.

Everything renders the default calibration spec (scenes/orifl190_calib.toml: 25 frames,
640x480, 32 spp) unless ``--frames`` says fewer, and every ratio is against a baseline
measured in the same run (the machine is shared: repeat, and read the ratios):

1. **Floor**: a fresh process that imports Mitsuba, loads the spec's scene and renders the
   same frames' RGB with Mitsuba's own ``perspective`` sensor (90 degrees, same poses, spp and
   resolution), nothing written. **End to end**: ``omnisynth render SPEC --out DIR`` in a fresh
   process (imports, both passes, EXR, PNG, checksums, sidecars, dataset.json), and the same
   through ``write_dataset`` with the writer thread off (``LocalExecutor(background=False)``,
   the loop before the writer thread). Printed: medians of ``--repeats`` interleaved runs and
   their ratios to the floor, the CPU seconds (user + system: the work, which the load of a
   shared machine changes less) and whether both writers gave the same sha256 for every file.
2. **Ray**: frames per minute for ``local``, ``ray`` with 1 worker (2 threads) and 2 workers
   (1 thread each) on a local cluster of this machine's cores; the wall time includes starting
   the actors (import, scene load, kernel compilation), the steady rate counts frames after
   the first.
3. **Per-task overhead**: round trips of a Ray actor call that returns a frame's bytes (the
   mean size of the frames just written), against a local call; as a fraction of one frame's
   render time (local wall time / frames).
4. **Driver write limit**: frames per second ``store_frame`` writes from bytes in memory
   (temporary names, renames, sha256, sidecar): the most any number of workers can deliver.
5. **Where a frame's CPU goes** (``--skip-budget`` leaves it out): in one process, the CPU
   seconds (every thread) of each part of every frame: the floor's perspective render, our RGB
   and geometry passes, and the encoding (the Poisson and normal draws of the noise, the rest
   of the response, OpenCV's PNG, OpenEXR's file). The draws and the two compressors are fixed
   by the files' bytes, so (our passes + the encoding) / the floor is the least end to end
   over the floor that byte-identical files allow when every core is busy.

Run: ``.venv/bin/python bench/render_scaling.py [--repeats 3] [--frames 25] [--skip-ray]``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "scenes" / "orifl190_calib.toml"

PERSPECTIVE = r"""
def perspective_sensor(mi, spec, frame):
    from omnisynth.render.poses import mitsuba_to_world
    from omnisynth.render.scene import film_dict
    return mi.load_dict({"type": "perspective", "fov": 90.0, "fov_axis": "x",
                         "film": film_dict(spec.camera),
                         "to_world": mi.ScalarTransform4f(
                             mitsuba_to_world(frame.T_world_cam).tolist()),
                         "sampler": {"type": "independent", "sample_count": spec.render.spp}})
"""
"""The floor's sensor: Mitsuba's perspective camera, 90 degrees, the spec's film and spp."""

FLOOR = PERSPECTIVE + r"""
import math, sys, time
start = time.perf_counter()
import mitsuba as mi
import numpy as np
mi.set_variant("llvm_ad_rgb")
from omnisynth.render.scene import build_frames, scene_dict
from omnisynth.render.spec import load_spec
spec = load_spec(sys.argv[1])
scene = mi.load_dict(scene_dict(spec))
for frame in build_frames(spec)[:int(sys.argv[2])]:
    sensor = perspective_sensor(mi, spec, frame)
    np.array(mi.render(scene, sensor=sensor, seed=frame.index))
"""

NO_WRITER_THREAD = r"""
import sys
from pathlib import Path
from omnisynth.render.dataset import write_dataset
from omnisynth.render.executors import LocalExecutor
from omnisynth.render.spec import load_spec
write_dataset(load_spec(sys.argv[1]), Path(sys.argv[3]), frame_limit=int(sys.argv[2]),
              executor=LocalExecutor(background=False))
"""


CPU: dict[str, list[float]] = {}
"""CPU seconds (user + system) of each run, by name: the work done, which a shared machine's
load changes less than the wall time."""
SYSTEM: dict[str, list[float]] = {}
FAULTS: dict[str, list[int]] = {}
"""System seconds and minor page faults of each run, by name (render/allocator.py)."""


def timed(cmd: list[str], name: str = "") -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    CPU.setdefault(name, []).append(after.ru_utime + after.ru_stime - before.ru_utime
                                    - before.ru_stime)
    SYSTEM.setdefault(name, []).append(after.ru_stime - before.ru_stime)
    FAULTS.setdefault(name, []).append(after.ru_minflt - before.ru_minflt)
    return wall


def digests(out: Path) -> dict[str, str]:
    return json.loads((out / "dataset.json").read_text())["files"]


def floor_section(frames: int, repeats: int) -> None:
    py = sys.executable
    cli = str(Path(py).parent / "omnisynth")
    times: dict[str, list[float]] = {"floor": [], "cli": [], "no_writer_thread": []}
    same = []
    for rep in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            a, b = Path(tmp) / "cli", Path(tmp) / "plain"
            times["floor"].append(timed([py, "-c", FLOOR, str(SPEC), str(frames)], "floor"))
            times["cli"].append(timed([cli, "render", str(SPEC), "--out", str(a),
                                       "--frames", str(frames)], "cli"))
            times["no_writer_thread"].append(
                timed([py, "-c", NO_WRITER_THREAD, str(SPEC), str(frames), str(b)],
                      "no_writer_thread"))
            same.append(digests(a) == digests(b))
        print(f"  run {rep + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in times.items()),
              flush=True)
    floor = statistics.median(times["floor"])
    print(f"{frames} frames, median of {repeats} interleaved runs (fresh processes)")
    print(f"{'':<34} {'median s':>9} {'x floor':>8}  {'range s':>13} {'CPU s':>7} "
          f"{'x floor':>8} {'sys s':>6} {'faults':>7}")
    cpu_floor = statistics.median(CPU["floor"])
    for name, label in (("floor", "floor (perspective, RGB only)"),
                        ("cli", "omnisynth render (writer thread)"),
                        ("no_writer_thread", "write_dataset, no writer thread")):
        med = statistics.median(times[name])
        cpu = statistics.median(CPU[name])
        print(f"{label:<34} {med:>9.2f} {med / floor:>8.3f}  "
              f"{min(times[name]):>6.2f}-{max(times[name]):<6.2f} {cpu:>7.2f} "
              f"{cpu / cpu_floor:>8.3f} {statistics.median(SYSTEM[name]):>6.2f} "
              f"{int(statistics.median(FAULTS[name])):>7}")
    ratios = [c / f for c, f in zip(times["cli"], times["floor"], strict=True)]
    speedup = statistics.median(times["no_writer_thread"]) / statistics.median(times["cli"])
    print(f"end to end over the floor, run by run: {', '.join(f'{r:.3f}' for r in ratios)}")
    print(f"writer thread vs none: x{speedup:.3f}; files byte-identical in every run: "
          f"{all(same)}")


def ray_section(frames: int) -> None:
    import ray

    from omnisynth.render.dataset import store_frame, write_dataset
    from omnisynth.render.executors import LocalExecutor, RayExecutor
    from omnisynth.render.spec import load_spec

    spec = load_spec(SPEC)
    cores = os.cpu_count() or 1
    ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False,
             logging_level="ERROR")
    results = {}
    sizes: list[int] = []
    reference = None
    configs = [("local", LocalExecutor()),
               (f"ray, 1 worker x {cores} threads", RayExecutor(workers=1, cpus=cores)),
               (f"ray, {cores} workers x 1 thread", RayExecutor(workers=cores, cpus=1))]
    for name, executor in configs:
        stamps: list[float] = []
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            write_dataset(spec, Path(tmp), frame_limit=frames, executor=executor,
                          progress=lambda d, t, s, st=stamps: st.append(time.perf_counter())
                          if s == "rendered" else None)
            wall = time.perf_counter() - start
            files = digests(Path(tmp))
            reference = reference or files
            if not sizes:
                sizes = [sum((Path(tmp) / n).stat().st_size for n in (f"images/{k:04d}.png",
                                                                     f"exr/{k:04d}.exr"))
                         for k in range(frames)]
        steady = (len(stamps) - 1) / (stamps[-1] - stamps[0]) * 60 if len(stamps) > 1 else 0
        results[name] = wall
        print(f"{name:<28} {frames / wall * 60:7.1f} frames/min (wall {wall:.1f} s), "
              f"steady {steady:7.1f} frames/min; same files as local: {files == reference}",
              flush=True)
    frame_s = results["local"] / frames

    payload = os.urandom(int(statistics.mean(sizes)))

    @ray.remote(num_cpus=1)
    class Echo:
        def files(self) -> dict[str, bytes]:
            return {"exr": payload, "png": b""}

    echo = Echo.remote()
    ray.get(echo.files.remote())
    n = 50
    start = time.perf_counter()
    for _ in range(n):
        ray.get(echo.files.remote())
    overhead = (time.perf_counter() - start) / n
    print(f"per-task overhead (actor call returning {len(payload) / 2**20:.2f} MiB, "
          f"sequential): {overhead * 1e3:.1f} ms = {overhead / frame_s:.3f} of a local frame "
          f"({frame_s:.3f} s)")
    ray.shutdown()

    from omnisynth.render.scene import build_frames

    frame = build_frames(spec)[0]
    files = {"exr": payload, "png": os.urandom(sizes[0] // 10)}
    with tempfile.TemporaryDirectory() as tmp:
        for sub in ("images", "exr", "frames"):
            (Path(tmp) / sub).mkdir()
        key = hashlib.sha256(b"bench").hexdigest()
        store_frame(Path(tmp), frame, files, key)
        m = 40
        start = time.perf_counter()
        for _ in range(m):
            store_frame(Path(tmp), frame, files, key)
        per = (time.perf_counter() - start) / m
    print(f"driver write limit: {1 / per:.1f} frames/s ({per * 1e3:.1f} ms a frame of "
          f"{sum(map(len, files.values())) / 2**20:.2f} MiB) = {1 / per / (1 / frame_s):.1f} "
          "local machines' worth of frames")


BUDGET = PERSPECTIVE + r"""
import json, sys, tempfile, time
import cv2
import mitsuba as mi
import numpy as np
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.encode import exr_bytes, png_bytes
from omnisynth.render.scene import build_frames
from omnisynth.render.spec import load_spec
spec = load_spec(sys.argv[1])
renderer = FrameRenderer(spec)
noise = spec.response.noise
parts = {}
def cpu(name, fn):
    start = time.process_time()
    out = fn()
    parts.setdefault(name, []).append(time.process_time() - start)
    return out
def perspective(frame):
    sensor = perspective_sensor(mi, spec, frame)
    return np.array(mi.render(renderer.scene, sensor=sensor, seed=frame.index))
frames = build_frames(spec)[:int(sys.argv[2])]
perspective(frames[0]); renderer.render(frames[0])  # kernels compiled, memory warm
for frame in frames:
    cpu("floor: perspective RGB", lambda: perspective(frame))
    cpu("ours: RGB pass", lambda: renderer.render(frame, geometry=False))
    layers = cpu("ours: RGB + geometry passes", lambda: renderer.render(frame))
    # (each render's CPU includes the spinning of the workers after the one before: a few ms)
    time.sleep(0.2)  # Dr.Jit's idle workers spin a while after a kernel; not the encoding's
    rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1).astype(np.float64)
    rng = np.random.default_rng([spec.seed, frame.index])
    if noise is not None:
        cpu("draws: Poisson", lambda: rng.poisson(np.maximum(rgb, 0.0) * noise.full_well))
        cpu("draws: normal", lambda: rng.standard_normal(rgb.shape))
    image = cv2.imdecode(np.frombuffer(cpu("PNG (response + OpenCV)",
                                           lambda: png_bytes(spec, frame.index, layers)),
                                       np.uint8), cv2.IMREAD_COLOR)
    cpu("PNG: OpenCV's encoder", lambda: cv2.imencode(".png", image))
    cpu("EXR (OpenEXR)", lambda: exr_bytes(layers))
print(json.dumps({k: float(np.mean(v)) for k, v in parts.items()}))
"""


def budget_section(frames: int) -> None:
    out = subprocess.run([sys.executable, "-c", BUDGET, str(SPEC), str(frames)], check=True,
                         capture_output=True, text=True).stdout
    parts = json.loads(out.strip().splitlines()[-1])
    floor = parts["floor: perspective RGB"]
    ours = parts["ours: RGB + geometry passes"]
    encode = parts["PNG (response + OpenCV)"] + parts["EXR (OpenEXR)"]
    fixed = (parts.get("draws: Poisson", 0.0) + parts.get("draws: normal", 0.0)
             + parts["PNG: OpenCV's encoder"] + parts["EXR (OpenEXR)"])
    print(f"CPU of one frame (mean of {frames}, every thread), one process:")
    for name, value in parts.items():
        print(f"  {name:<30} {value * 1e3:7.1f} ms  {value / floor:6.3f} x floor")
    print(f"  {'ours: passes + encoding':<30} {(ours + encode) * 1e3:7.1f} ms  "
          f"{(ours + encode) / floor:6.3f} x floor")
    print(f"the draws, OpenCV's PNG and OpenEXR's file are fixed by the bytes: "
          f"{fixed * 1e3:.1f} ms a frame; with every core busy, end to end over the floor "
          f"cannot be below (passes + fixed encoding) / floor = {(ours + fixed) / floor:.3f} "
          f"per frame, before start-up")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, default=25)
    parser.add_argument("--skip-ray", action="store_true")
    parser.add_argument("--skip-floor", action="store_true")
    parser.add_argument("--skip-budget", action="store_true")
    args = parser.parse_args()
    print(f"{os.cpu_count()} cores; spec {SPEC.name}")
    if not args.skip_floor:
        floor_section(args.frames, args.repeats)
    if not args.skip_budget:
        budget_section(args.frames)
    if not args.skip_ray:
        ray_section(args.frames)


if __name__ == "__main__":
    main()
