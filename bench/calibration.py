"""Our calibration solver against OpenCV's cv2.omnidir.calibrate on one synthetic problem.

The problem: the paper's camera (xi = 2.916) and the calibration spec's board at 20 random
poses, exact corner projections plus N(0, sigma^2) noise (sigma = 0.3 px by default). Each back
end runs ``--repeats`` times; the median time, its ratio to OpenCV's (same preset) and the
errors of xi, fu and the projection difference are printed. A second table runs the all-free
pair on exact projections (sigma 0), where the global minimum is the truth: xi is printed to
1e-7, and ``xi ok`` says whether it is within 1e-6 of 2.916.
Run: ``.venv/bin/python bench/calibration.py [--sigma 0.3] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from omnisynth.render.cameras import ORIFL190
from omnisynth.render.spec import load_spec
from omnisynth.render.synthetic import synthetic_corners
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.metrics.compare import projection_difference
from omnisynth.validate.records import View

ROOT = Path(__file__).resolve().parent.parent
PAIRS = (("opencv-omnidir-fixed", "omnisynth"), ("opencv-omnidir", "omnisynth-free"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sigma", type=float, default=0.3)
    parser.add_argument("--views", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    spec = load_spec(ROOT / "scenes" / "orifl190_calib.toml")
    corners = synthetic_corners(spec, args.views, args.sigma, seed=0)
    views = [View(c.id, c.object_points, c.image_points) for c in corners]
    print(f"{args.views} views, sigma {args.sigma} px, true xi {ORIFL190.xi}; median of "
          f"{args.repeats} runs")
    table(views, PAIRS, args.repeats)
    exact = synthetic_corners(spec, args.views, 0.0, seed=0)
    print(f"\nexact projections (sigma 0), {args.views} views, all parameters free")
    print(f"{'calibrator':<22} {'time s':>8} {'ratio':>7} {'xi':>12} {'xi err':>12} xi ok")
    base_time = None
    for name in PAIRS[1]:
        given = CalibrationInput([View(c.id, c.object_points, c.image_points) for c in exact],
                                 640, 480)
        runs = [backends.run(name, given) for _ in range(args.repeats)]
        seconds = statistics.median(r.seconds for r in runs)
        base_time = base_time or seconds
        xi = runs[-1].camera.xi if runs[-1].status == "ok" else float("nan")
        print(f"{name:<22} {seconds:>8.3f} {seconds / base_time:>7.2f} {xi:>12.7f} "
              f"{xi - ORIFL190.xi:>12.2e} {abs(xi - ORIFL190.xi) <= 1e-6}")


def table(views: list[View], pairs: tuple[tuple[str, str], ...], repeats: int) -> None:
    """One row per calibrator: median time, ratio to its OpenCV baseline, errors."""
    print(f"{'calibrator':<22} {'time s':>8} {'ratio':>7} {'xi':>8} {'xi err':>9} "
          f"{'fu err %':>9} {'rms px':>7} {'proj mean':>9} {'proj max':>9}")
    for baseline, ours in pairs:
        base_time = None
        for name in (baseline, ours):
            runs = [backends.run(name, CalibrationInput(views, 640, 480)) for _ in range(repeats)]
            result = runs[-1]
            seconds = statistics.median(r.seconds for r in runs)
            base_time = base_time or seconds
            if result.status != "ok":
                print(f"{name:<22} {seconds:>8.3f} {seconds / base_time:>7.2f} failed: "
                      f"{result.reason}")
                continue
            cam = result.camera
            diff = projection_difference(cam, ORIFL190)
            print(f"{name:<22} {seconds:>8.3f} {seconds / base_time:>7.2f} {cam.xi:>8.4f} "
                  f"{cam.xi - ORIFL190.xi:>9.4f} {100 * (cam.fu / ORIFL190.fu - 1):>9.3f} "
                  f"{result.rms_px:>7.3f} {diff['mean']:>9.3f} {diff['max']:>9.3f}")


if __name__ == "__main__":
    main()
