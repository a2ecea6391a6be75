"""``omnisynth fit``: the unified model fitted to other fisheye mappings (the paper's Section
IV-B, Tables I and II, Fig. 5 and 6), and conversions of a camera to ucm, Kannala-Brandt and
double sphere."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from validate.errors import ValidationError


def add_fit_parser(sub) -> None:
    f = sub.add_parser("fit", help="fit the unified model to other fisheye mappings; convert "
                                   "a camera to ucm / Kannala-Brandt / double sphere")
    f.add_argument("--out", type=Path, default=Path("outputs/fit"), help="output folder")
    f.add_argument("--camera", type=Path, help="camera to convert (a calibration file as for "
                   "validate --result, or a dataset.json); default: the paper's ORIFL190-3")
    f.add_argument("--max-rp", type=float, default=3.0,
                   help="largest perspective radius of the T1 fits (f_p = 1 units)")


def _camera(path: Path | None):
    from render.camera import ORIFL190
    from validate.results import read_result

    if path is None:
        return ORIFL190, "ORIFL190-3 (the paper's calibration)"
    if path.name == "dataset.json" or path.is_dir():
        from validate.data import load_dataset

        return load_dataset(path.parent if path.is_file() else path).camera, str(path)
    return read_result(path, 640, 480), str(path)


def _fit_plot(path: Path, fits: list, degrees: bool, xlabel: str, ylabel: str, title: str,
              ylim: tuple[float, float] | None = None) -> None:
    """Each mapping (solid) and its unified fit (dashed, same colour), as in Fig. 5 / 6."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 5))
    for fit in fits:
        x = np.degrees(fit.samples) if degrees else fit.samples
        line, = ax.plot(x, fit.target, lw=2, label=fit.mapping)
        ax.plot(x, fit.fitted, "--", color=line.get_color(), lw=1.2,
                label=f"unified xi={fit.params['xi']:.3g}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plots(out: Path, t2: list, t1: list) -> list[str]:
    """Fig. 6 (captured rays, to 95 degrees; perspective to 80) and Fig. 5 (pinhole-based)."""
    wide = [f for f in t2 if abs(math.degrees(f.samples[-1]) - 95) < 1e-6
            or f.mapping == "perspective"]
    _fit_plot(out / "fig6_captured_rays.png", wide, True, "theta (deg)", "r (f = 1)",
              "captured-rays mappings (solid) and their unified fits (dashed)", ylim=(0, 3))
    _fit_plot(out / "fig5_pinhole_based.png", t1, False, "r_p (f_p = 1)", "r_f",
              "pinhole-based mappings (solid) and their unified fits (dashed)")
    return ["fig6_captured_rays.png", "fig5_pinhole_based.png"]


def _table(rows: list[dict[str, Any]], keys: list[str]) -> list[str]:
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}" if math.isfinite(v) else "-"
        return str(v)

    return (["| " + " | ".join(keys) + " |", "|---" * len(keys) + "|"]
            + ["| " + " | ".join(fmt(r.get(k)) for k in keys) + " |" for r in rows])


def run_fit(args: argparse.Namespace) -> int:
    from validate.conversion import to_double_sphere, to_kannala_brandt, to_ucm
    from validate.equivalence import (
        PIXELS_PER_UNIT,
        T1_MAPPINGS,
        T2_MAPPINGS,
        fit_t1,
        fit_t2,
    )

    if not args.max_rp > 0:
        raise ValidationError(f"--max-rp: must be > 0, got {args.max_rp}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValidationError(f"--out {args.out}: cannot write there ({err.strerror})") from None
    t2 = []
    for name in T2_MAPPINGS:
        ranges = (80.0,) if name == "perspective" else (90.0, 95.0)
        t2 += [fit_t2(name, r) for r in ranges]
    t1 = [fit_t1(name, args.max_rp) for name in T1_MAPPINGS]
    camera, source = _camera(args.camera)
    conversions = {}
    for name, fn in (("ucm", to_ucm), ("kb", to_kannala_brandt), ("ds", to_double_sphere)):
        try:
            params, err = fn(camera)
            conversions[name] = {"status": "ok", "params": params, **err}
        except ValueError as e:  # e.g. ucm of a camera with distortion
            conversions[name] = {"status": "failed", "reason": str(e)}
    report = {"pixels_per_unit": PIXELS_PER_UNIT, "captured_rays": [f.summary() for f in t2],
              "pinhole_based": [f.summary() for f in t1], "camera": source,
              "conversions": conversions}
    report["plots"] = _plots(args.out, t2, t1)
    (args.out / "fit.json").write_text(json.dumps(report, indent=1) + "\n")
    lines = ["# The unified model against other fisheye mappings", "",
             f"Residuals in pixels for an image scale of {PIXELS_PER_UNIT:g} px per unit "
             "radius (f = 1 mappings scaled by it). Cost: sum of absolute radius errors.", "",
             "## Captured-rays mappings r(theta) (Table II, Fig. 6)", ""]
    lines += _table(report["captured_rays"], ["mapping", "range", "xi", "f", "max_residual_px",
                                               "rms_residual_px"])
    lines += ["", "Stereographic is xi = 1, f = 2 exactly, perspective xi = 0; orthographic is "
              "the limit xi -> infinity (the fit stops at its bound).", "",
              "## Pinhole-based mappings r_f(r_p) (Table I, Fig. 5)", ""]
    lines += _table(report["pinhole_based"], ["mapping", "range", "xi", "f_f", "f_p",
                                               "max_residual_px", "rms_residual_px"])
    lines += ["", f"## Conversions of {source}", ""]
    rows = [{"model": k, **v, "params": ", ".join(f"{p}={x:.6g}" for p, x in
                                                 v.get("params", {}).items())}
            for k, v in conversions.items()]
    lines += _table(rows, ["model", "status", "max_px", "mean_px", "params"])
    lines.append("")
    (args.out / "fit.md").write_text("\n".join(lines))
    print((args.out / "fit.md").read_text())
    return 0
