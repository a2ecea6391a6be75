"""Where the user waits, each against its floor, measured in one run (issue 27).

1. **validate**: ``omnisynth validate`` (a subprocess: the wall a user sees, imports and
   the dataset's input check included) on the default calibration dataset with the four
   default calibrators, against the floor 1.5 x the sum of those calibrators' own times
   plus 1 s (each calibrator run alone, one after the other, in this process, on the same
   detected corners); and with
   ``--calibrator omnisynth`` alone, against 3 s. report.json's ``timings`` say where the
   wall went (detection, calibration, figures).
2. **The classic detector** against OpenCV's own loop on the same images, one thread, each
   view: read the PNG, ``cv2.findChessboardCorners`` (the classic detector's flags), then
   ``cv2.cornerSubPix`` (5 x 5 half-window, 30 iterations, 1e-3: OpenCV's tutorial values);
   ours: the same read, then ``detect_view(..., "classic")`` (search, rectified-patch
   refinement, grid check). Also with the reading left out (the images in memory), and the
   corner error against the truth per 15-degree off-axis bin (mean and max) for ours, for
   ours as of ``BASELINE`` (the module loaded from git: one OpenCV call per corner), and for
   OpenCV's loop.
3. **verify** and **a frame's pixel**: ``bench/speed_verify_pixel.py``'s rows (verify in
   full against hashing plus decoding; the per-pixel and per-sample cost of a frame against
   Mitsuba's perspective sensor).

Run: ``.venv/bin/python bench/speed.py [--dataset DIR] [--repeats N] [--skip-render]
[--detector-only] [--compare-commit REV ...]`` (renders the default calibration dataset into a
temporary folder unless ``--dataset`` names one; ``--detector-only`` runs part 2 alone;
``--compare-commit`` adds the classic detector as of each commit to part 2's table, e.g. the
one before a change, so that before and after are measured in one run). On a shared machine
the load average printed beside the figures says how far to trust them; the ratios are
measured in one run.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OMNISYNTH = ROOT / ".venv" / "bin" / "omnisynth"
SPEC = ROOT / "scenes" / "orifl190_calib.toml"
BASELINE = "561979d"
"""The commit before issue 27's detector work: its classic refinement made one OpenCV call per
corner."""
BIN_DEG = 15.0


def load_average() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.2f} (1 min), {five:.2f} (5 min) on {os.cpu_count()} cores"


def validate_wall(dataset: Path, out: Path, calibrators: list[str]) -> tuple[float, dict]:
    """Wall seconds of ``omnisynth validate`` in a fresh process, and report.json's timings."""
    args = [str(OMNISYNTH), "validate", str(dataset), "--out", str(out)]
    for name in calibrators:
        args += ["--calibrator", name]
    start = time.perf_counter()
    subprocess.run(args, check=True, capture_output=True)
    wall = time.perf_counter() - start
    report = json.loads((out / "report.json").read_text())
    return wall, report


def calibrators_alone(dataset: Path, names: list[str]) -> dict[str, float]:
    """Each calibrator's own seconds, run alone in this process on the classic corners."""
    from omnisynth.validate.calibrators import registry
    from omnisynth.validate.calibrators.base import CalibrationInput
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.detection.observe import observe

    ds = load_dataset(dataset)
    views, _ = observe(ds, "classic", detectors=())
    given = CalibrationInput(views, ds.camera.width, ds.camera.height, dataset=ds)
    return {name: registry.run(name, given).seconds for name in names}


def _old_checkerboard(commit: str = BASELINE) -> object | None:
    """validate/detection/checkerboard.py as of ``commit``, loaded as its own module (None
    where git cannot show it)."""
    try:
        text = subprocess.run(["git", "-C", str(ROOT), "show",
                               f"{commit}:validate/detection/checkerboard.py"],
                              check=True, capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    name = f"checkerboard_{''.join(c for c in commit if c.isalnum())}"
    path = Path(tempfile.mkdtemp()) / f"{name}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _opencv_loop(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, (cols, rows), flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria).reshape(-1, 2)


def detector_figures(dataset: Path, repeats: int, commits: tuple[str, ...] = ()
                     ) -> dict[str, object]:
    """Per-view seconds (median of ``repeats`` passes over every view, one thread) of
    OpenCV's loop and of ours (now, as of BASELINE and as of each of ``commits``), with and
    without reading the PNG, and the per-bin errors."""
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.detection import checkerboard
    from omnisynth.validate.detection.observe import off_axis_deg
    from omnisynth.validate.detection.registry import find_corners

    ds = load_dataset(dataset)
    views = [v for v in ds.views if v.inner_corners is not None]
    images = {v.view_id: cv2.imread(str(v.image), cv2.IMREAD_GRAYSCALE) for v in views}
    old = _old_checkerboard()

    def ours(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
        return find_corners(gray, cols, rows, "classic")

    def as_of(module: object) -> object:
        def find(gray: np.ndarray, cols: int, rows: int) -> np.ndarray | None:
            return module.checked_grid(module.find_classic(gray, cols, rows), cols, rows)
        return find

    methods = {"opencv loop": _opencv_loop, "classic": ours}
    for commit in commits:
        module = _old_checkerboard(commit)
        if module is None:
            print(f"--compare-commit: git cannot show validate/detection/checkerboard.py "
                  f"as of {commit!r}; left out")
        else:
            methods[f"classic @{commit}"] = as_of(module)
    if old is not None:
        methods[f"classic @{BASELINE}"] = as_of(old)
    times: dict[str, dict[str, list[float]]] = {m: {"read": [], "memory": []} for m in methods}
    errors: dict[str, list[tuple[float, float]]] = {m: [] for m in methods}
    found_boards = dict.fromkeys(methods, 0)
    for rep in range(repeats):
        for name, method in methods.items():
            with_read = in_memory = 0.0
            for v in views:
                cols, rows = v.inner_corners
                start = time.perf_counter()
                gray = cv2.imread(str(v.image), cv2.IMREAD_GRAYSCALE)
                read = time.perf_counter() - start
                start = time.perf_counter()
                corners = method(images[v.view_id], cols, rows)
                found = time.perf_counter() - start
                with_read += read + found
                in_memory += found
                if rep == 0 and corners is not None:
                    found_boards[name] += 1
                    ordered = checkerboard.order_against_truth(corners, v.corners_px, cols,
                                                               rows)
                    err = np.linalg.norm(ordered - v.corners_px, axis=1)
                    seen = np.isfinite(err)
                    errors[name] += list(zip(off_axis_deg(v)[seen], err[seen], strict=True))
                del gray
            times[name]["read"].append(with_read / len(views))
            times[name]["memory"].append(in_memory / len(views))
    medians = {m: {k: statistics.median(t) for k, t in d.items()} for m, d in times.items()}
    return {"views": len(views), "seconds_per_view": medians, "errors": errors,
            "found": found_boards}


def error_table(errors: dict[str, list[tuple[float, float]]]) -> list[str]:
    """Mean / max corner error (px) per off-axis bin for each method."""
    top = max((a for e in errors.values() for a, _ in e), default=0.0)
    edges = np.arange(0.0, top + BIN_DEG, BIN_DEG)
    lines = ["| bin (deg) | " + " | ".join(f"{m} mean / max (n)" for m in errors) + " |",
             "|---" * (len(errors) + 1) + "|"]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        cells = []
        for e in errors.values():
            vals = np.array([err for a, err in e if lo <= a < hi])
            cells.append(f"{vals.mean():.4f} / {vals.max():.4f} ({len(vals)})" if len(vals)
                         else "-")
        lines.append(f"| {lo:.0f}-{hi:.0f} | " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, help="a rendered calibration dataset "
                        "(default: render scenes/orifl190_calib.toml into a temporary folder)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-render", action="store_true",
                        help="leave out verify and the frame's pixel (speed_verify_pixel.py)")
    parser.add_argument("--detector-only", action="store_true",
                        help="only the classic detector against OpenCV's loop (part 2)")
    parser.add_argument("--compare-commit", action="append", default=[], metavar="REV",
                        help="also time the classic detector as of this commit (repeatable)")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="omnisynth-speed-"))
    dataset = args.dataset
    if dataset is None:
        dataset = work / "orifl190_calib"
        subprocess.run([str(OMNISYNTH), "render", str(SPEC), "--out", str(dataset)],
                       check=True, capture_output=True)
    print(f"# omnisynth speed, {load_average()}\n")
    if not args.detector_only:
        validate_figures(dataset, work, args.repeats)
    detector_report(dataset, args.repeats, tuple(args.compare_commit))
    if not args.skip_render and not args.detector_only:
        sys.path.insert(0, str(ROOT / "bench"))
        import speed_verify_pixel

        print("\n## verify and a frame's pixel (bench/speed_verify_pixel.py)\n")
        print("| what | seconds | floor seconds | ratio |")
        print("|---|---|---|---|")
        for name, seconds, floor_s in speed_verify_pixel.rows():
            print(f"| {name} | {seconds:.4g} | {floor_s:.4g} | {seconds / floor_s:.2f} |")
    print(f"\n{load_average()}")


def validate_figures(dataset: Path, work: Path, repeats: int) -> None:
    """Part 1: validate's wall against its floor (printed)."""
    from omnisynth.validate.validation import DEFAULT_CALIBRATORS

    defaults = list(DEFAULT_CALIBRATORS)
    alone = calibrators_alone(dataset, defaults)
    rows = []
    for rep in range(repeats):
        wall, report = validate_wall(dataset, work / f"report-{rep}", defaults)
        rows.append((wall, report["timings"]))
    wall, timings = sorted(rows, key=lambda r: r[0])[len(rows) // 2]
    floor = 1.5 * sum(alone.values()) + 1.0
    print("## validate (four default calibrators)\n")
    print("- calibrators alone: " + ", ".join(f"{n} {s:.2f} s" for n, s in alone.items())
          + f"; sum {sum(alone.values()):.2f} s")
    print(f"- validate wall {wall:.2f} s (median of {repeats}); floor 1.5 x sum + 1 s = "
          f"{floor:.2f} s; ratio {wall / floor:.2f} (target <= 1)")
    print(f"- where it went: {json.dumps(timings)}")
    solo = [validate_wall(dataset, work / f"solo-{rep}", ["omnisynth"])[0]
            for rep in range(repeats)]
    print(f"- validate --calibrator omnisynth: {statistics.median(solo):.2f} s wall "
          f"(target < 3 s)\n")


def detector_report(dataset: Path, repeats: int, commits: tuple[str, ...]) -> None:
    """Part 2: the classic detector against OpenCV's loop, and the per-bin errors (printed)."""
    figures = detector_figures(dataset, repeats, commits)
    per_view = figures["seconds_per_view"]
    loop = per_view["opencv loop"]
    print(f"## classic detector against OpenCV's loop ({figures['views']} views, one thread)\n")
    print("| method | ms per view (read + detect) | ratio | ms per view (in memory) | ratio |")
    print("|---|---|---|---|---|")
    for name, t in per_view.items():
        print(f"| {name} | {1e3 * t['read']:.2f} | {t['read'] / loop['read']:.2f} | "
              f"{1e3 * t['memory']:.2f} | {t['memory'] / loop['memory']:.2f} |")
    print("\nCorner error against the truth (px):\n")
    print("\n".join(error_table(figures["errors"])))
    found = ", ".join(f"{name} {n}" for name, n in figures["found"].items())
    print(f"\nBoards found (of {figures['views']}): {found}")


if __name__ == "__main__":
    main()
