"""``omnisynth validate DATASET``: detect, calibrate, compare with the truth, write a report."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from tqdm import tqdm

from validate import calibrate as backends
from validate.errors import ValidationError

DEFAULT_CALIBRATORS = ("omnisynth", "omnisynth-free", "opencv-omnidir", "opencv-omnidir-fixed")


def add_validate_parser(sub) -> None:
    v = sub.add_parser("validate", help="detect, calibrate and compare a dataset with its truth")
    v.add_argument("dataset", type=Path, help="dataset folder (holds dataset.json)")
    v.add_argument("--calibrator", action="append", choices=backends.names(),
                   help="calibration back end (repeat for several; default: all of "
                        f"{', '.join(DEFAULT_CALIBRATORS)})")
    v.add_argument("--result", action="append", type=Path, default=[],
                   help="a calibration made elsewhere to validate (OpenCV FileStorage YAML, "
                        "Kalibr camchain YAML, omnisynth JSON); repeatable")
    v.add_argument("--detector", choices=("classic", "sb"), default="classic",
                   help="corner detector whose corners are calibrated (both are reported)")
    v.add_argument("--noise", type=float, metavar="SIGMA",
                   help="calibrate ground-truth corners plus Gaussian noise of SIGMA pixels "
                        "instead of detected corners")
    v.add_argument("--seed", type=int, default=0, help="seed of --noise")
    v.add_argument("--loss", choices=backends.LOSSES, default="linear",
                   help="robust loss of our solver (scipy names; OpenCV has none)")
    v.add_argument("--loss-scale", type=float, default=1.0, metavar="PX",
                   help="inlier scale of --loss in pixels")
    v.add_argument("--out", type=Path, help="report folder (default: DATASET/report)")
    v.add_argument("--expect-xi", type=float, help="exit non-zero unless the checked "
                   "calibrator's xi is within --xi-tol of this value")
    v.add_argument("--xi-tol", type=float, default=0.05)
    v.add_argument("--check", help="calibrator checked by --expect-xi (default: the first)")


def _check(report: dict[str, Any], name: str, expect: float, tol: float) -> dict[str, Any]:
    entry = report["calibrations"].get(name)
    if entry is None:
        raise ValidationError(f"--check: {name!r} is not among the calibrators run")
    if entry["status"] != "ok":
        return {"calibrator": name, "expect_xi": expect, "tolerance": tol, "xi": None,
                "passed": False, "reason": f"calibration failed: {entry.get('reason')}"}
    xi = entry["xi"]
    return {"calibrator": name, "expect_xi": expect, "tolerance": tol, "xi": xi,
            "passed": bool(abs(xi - expect) <= tol)}


def run_validate(args: argparse.Namespace) -> int:
    from validate.compare import parameter_errors, projection_difference
    from validate.data import load_dataset
    from validate.observe import observe
    from validate.report import calibration_entry, camera_fields, plots, write_report
    from validate.results import read_result

    if args.loss_scale <= 0:
        raise ValidationError(f"--loss-scale: must be > 0 pixels, got {args.loss_scale}")
    if args.xi_tol <= 0:
        raise ValidationError(f"--xi-tol: must be > 0, got {args.xi_tol}")
    if args.noise is not None and not args.noise >= 0:
        raise ValidationError(f"--noise: must be >= 0 pixels, got {args.noise}")
    dataset = load_dataset(args.dataset)
    calibrators = args.calibrator or (list(DEFAULT_CALIBRATORS) if not args.result else [])
    out = args.out or args.dataset / "report"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValidationError(f"--out {out}: cannot write there ({err.strerror})") from None
    cam = dataset.camera
    external = {str(p): read_result(p, cam.width, cam.height) for p in args.result}

    source = "truth" if args.noise is not None else args.detector
    with tqdm(total=len(dataset.views), desc="detecting", unit="view", file=sys.stderr) as bar:
        views, stats = observe(dataset, source, noise_sigma=args.noise or 0.0, seed=args.seed,
                               progress=lambda _vid: bar.update(1))

    results, entries, diffs = {}, {}, {}
    with tqdm(calibrators, desc="calibrating", unit="calibrator", file=sys.stderr) as bar:
        for name in bar:
            bar.set_postfix_str(f"{name} ({len(views)} views)")
            result = backends.run(name, views, cam.width, cam.height, loss=args.loss,
                                  f_scale=args.loss_scale)
            results[name] = result
            entries[name], diff = calibration_entry(result, dataset, views)
            if result.camera is not None:
                path = out / f"calibration_{name}.json"
                path.write_text(json.dumps({"calibrator": name, "camera": result.camera.to_dict(),
                                            "opencv": result.camera.to_opencv()}, indent=1))
                entries[name]["file"] = path.name
            if diff is not None:
                diffs[name] = diff
            tqdm.write(f"{name}: {result.status}"
                       + (f", xi = {result.camera.xi:.4f}, rms {result.rms_px:.3f} px"
                          if result.camera else f" ({result.reason})"), file=sys.stderr)

    external_entries = {}
    for path, camera in external.items():
        diff = projection_difference(camera, cam)
        diffs[f"result: {Path(path).name}"] = diff
        external_entries[path] = {
            "status": "ok", "seconds": 0.0, **camera_fields(camera),
            "errors": parameter_errors(camera, cam), "rms_px": None,
            "projection_diff_px": {k: v for k, v in diff.items() if not k.startswith("_")}}
        results[f"result: {Path(path).name}"] = backends.CalibrationResult(
            name=path, status="ok", camera=camera)

    report: dict[str, Any] = {
        "dataset": {"name": dataset.name, "path": str(args.dataset), "views": len(dataset.views)},
        "truth": {"xi": cam.xi, "fu": cam.fu, "fv": cam.fv, "u0": cam.u0, "v0": cam.v0,
                  "s": cam.s, "D": cam.D.tolist()},
        "observations": {"source": source if source != "truth"
                         else f"ground truth + N(0, {args.noise}^2) px noise",
                         "views": len(views)},
        "detection": {name: {**s.summary(), "per_view": s.per_view} for name, s in stats.items()},
        "calibrations": entries,
        "results": external_entries,
    }
    if args.expect_xi is not None:
        name = args.check or (calibrators[0] if calibrators else None)
        if name is None:
            raise ValidationError("--expect-xi needs a calibrator (--calibrator or --check)")
        report["check"] = _check(report, name, args.expect_xi, args.xi_tol)
    report["plots"] = plots(out, dataset, results, diffs, views)
    write_report(out, report)
    print(f"report: {out / 'report.md'}")
    if "check" in report:
        c = report["check"]
        print(f"check {'passed' if c['passed'] else 'FAILED'}: {c['calibrator']} xi = "
              f"{c['xi']} (expected {c['expect_xi']} +- {c['tolerance']})")
        return 0 if c["passed"] else 1
    return 0
