"""Motion blur and the rolling shutter (issue 23 item 3), measured in one run.

The shipped ORIFL190-3 (640 x 480 omnidir) sweeps sideways past a 7 x 6
checkerboard (4 cm squares) 0.3 m away along a bspline trajectory (``--speed`` m/s, default
1.0, no rotation: the board's centre on the optical axis at mid-sweep); frame 1 (t = 0.1 s,
mid-sweep) is rendered at ``--spp`` (default 16) with each exposure in ``--exposures-ms``
(default 0 1 2 5 10), a global shutter; ``--frames`` renders more of the sweep's frames (0,
1, 2: the board 0.1 m to one side, centred, 0.1 m to the other) for a found rate. For each
exposure it prints

    blur_px      the corners' blur length from the spline: |d pixel / dt| x exposure, where
                 d pixel / dt is the corner's projection differenced over +-0.1 ms of the
                 spline (mean and max over the valid corners of the frames)
    <det> found  how many of the frames the checkerboard detector (classic, sb:
                 validate/detection) found the board in (the frame's 8-bit PNG,
                 render.encode.png_bytes)
    <det> err    its corner error against the truth (the mid-exposure pose's projection; px):
                 the mean over the found frames' corners / the largest

then the render time (Mitsuba's RGB and geometry passes, after a warm-up render of each, the
median of ``--repeats``, interleaved) of the global shutter, a 30 us rolling shutter and a
10 ms exposure, as ratios to the global shutter's (``--skip-timing`` leaves it out).

Run: ``.venv/bin/python bench/motion_blur.py [--speed 1.0] [--spp 32] [--repeats 3]
[--frames 1] [--skip-timing]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from omnisynth.render.encode import png_bytes
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.scene import build_frames, camera_poses
from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_types import DatasetSpec
from omnisynth.validate.detection.registry import detect_view

CAMERA = {"width": 640, "height": 480, "fu": 870.60, "fv": 868.34, "xi": 2.916, "u0": 327.37,
          "v0": 231.87}
"""ORIFL190-3 (scenes/orifl190_calib.toml's camera)."""
COLS, ROWS = 7, 6
SQUARE_M = 0.04
DISTANCE_M = 0.3
DETECTORS = ("classic", "sb")


def spec_data(speed: float, spp: int, timing: dict) -> dict:
    """The sweep (module docstring) with ``timing`` in the camera table."""
    centre = np.array([0.5 * (COLS - 1), 0.5 * (ROWS - 1), 0.0]) * SQUARE_M  # the board's
    waypoints = [{"time": 0.1 * k,
                  "origin": (centre + [speed * 0.1 * (k - 1), 0.0, -DISTANCE_M]).tolist(),
                  "target": (centre + [speed * 0.1 * (k - 1), 0.0, 0.0]).tolist()}
                 for k in range(3)]
    return {"name": "motion-blur", "seed": 11, "render": {"spp": spp},
            "camera": {**CAMERA, **timing},
            "response": {"curve": "srgb", "exposure": 1.0},
            "scene": {"environment": 1.0},
            "targets": [{"id": "board", "inner_corners": [COLS, ROWS],
                         "square_size": SQUARE_M}],
            "views": {"mode": "trajectory", "rate_hz": 10.0, "interpolation": "bspline",
                      "waypoints": waypoints}}


def corner_speed_px_s(spec: DatasetSpec, t_ns: int) -> np.ndarray:
    """|d pixel / dt| (px/s) of each board corner at t, by central differences of the
    spline's pose over +-0.1 ms (NaN where a projection is invalid)."""
    placed = spec.targets[0]
    world = (placed.T_world_target[:3, :3] @ placed.board.object_points().T).T \
        + placed.T_world_target[:3, 3]
    uv = []
    for t in (t_ns - 100_000, t_ns + 100_000):
        inv = np.linalg.inv(camera_poses(spec.views.spline, np.eye(4), np.array([t]))[0])
        p, ok = spec.camera.project(world @ inv[:3, :3].T + inv[:3, 3])
        uv.append(np.where(ok[:, None], p, np.nan))
    return np.linalg.norm(uv[1] - uv[0], axis=1) / 2e-4


def gray(spec: DatasetSpec, frame: object, layers: dict) -> np.ndarray:
    """The frame's PNG as 8-bit gray."""
    image = cv2.imdecode(np.frombuffer(png_bytes(spec, frame.stream, layers), np.uint8),
                         cv2.IMREAD_GRAYSCALE)
    return image


def render_once(renderer: FrameRenderer, frame: object) -> tuple[dict, float]:
    """The frame's layers and the render's wall time (s)."""
    start = time.perf_counter()
    layers = renderer.render(frame)
    return layers, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--speed", type=float, default=1.0, help="m/s sideways")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--exposures-ms", type=float, nargs="+", default=[0, 1, 2, 5, 10])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--frames", type=int, nargs="+", default=[1], choices=[0, 1, 2],
                        help="the sweep's frames to detect in (1: mid-sweep)")
    parser.add_argument("--skip-timing", action="store_true",
                        help="leave out the render times")
    args = parser.parse_args()
    print(f"speed {args.speed} m/s, {CAMERA['width']}x{CAMERA['height']}, spp {args.spp}")
    header = f"{'exp_ms':>7} {'blur_mean':>9} {'blur_max':>8}"
    header += "".join(f" {d + ' found':>13} {d + ' err mean/max':>20}" for d in DETECTORS)
    print(header)
    for exposure_ms in args.exposures_ms:
        spec = parse_spec(spec_data(args.speed, args.spp, {"exposure": exposure_ms / 1e3}))
        renderer = FrameRenderer(spec)
        blur, errors = [], {d: [] for d in DETECTORS}
        found = dict.fromkeys(DETECTORS, 0)
        for index in args.frames:
            frame = build_frames(spec)[index]
            truth = frame.targets[0]
            truth_px = np.where(truth.corners_valid[:, None], truth.corners_px, np.nan)
            speed = corner_speed_px_s(spec, frame.timestamp_ns)[truth.corners_valid]
            blur.append(speed * exposure_ms / 1e3)
            image = gray(spec, frame, render_once(renderer, frame)[0])
            for detector in DETECTORS:
                detection = detect_view(image, truth_px, COLS, ROWS, detector)
                if detection.found:
                    found[detector] += 1
                    known = np.isfinite(truth_px).all(axis=1)
                    errors[detector].append(np.linalg.norm(
                        detection.corners[known] - truth_px[known], axis=1))
        blur = np.concatenate(blur)
        row = f"{exposure_ms:7g} {blur.mean():9.2f} {blur.max():8.2f}"
        for detector in DETECTORS:
            err = np.concatenate(errors[detector]) if errors[detector] else None
            text = f"{err.mean():.3f} / {err.max():.3f}" if err is not None else "-"
            row += f" {f'{found[detector]}/{len(args.frames)}':>13} {text:>20}"
        print(row, flush=True)
    if args.skip_timing:
        return
    cases = {"global": {}, "rolling 30us": {"shutter": "rolling", "line_delay": 3e-5},
             "exposure 10ms": {"exposure": 0.01}}
    renderers = {}
    for name, timing in cases.items():
        spec = parse_spec(spec_data(args.speed, args.spp, timing))
        renderers[name] = (FrameRenderer(spec), build_frames(spec)[1])
        for _ in range(2):  # warm-up: compile the kernels (a timed camera's settle at the 2nd)
            render_once(*renderers[name])
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, (renderer, frame) in renderers.items():
            times[name].append(render_once(renderer, frame)[1])
    base = statistics.median(times["global"])
    for name, values in times.items():
        median = statistics.median(values)
        print(f"render {name:14} {median * 1e3:8.1f} ms  ratio {median / base:.2f}")


if __name__ == "__main__":
    main()
