"""The report of ``omnisynth fit``: the unified model against other fisheye mappings (the
paper's Section IV-B, Tables I and II, Fig. 5 and 6) and a camera converted to ucm,
Kannala-Brandt and double sphere (:mod:`omnisynth.validate.models.conversion`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.reporting import markdown_table, pyplot, save_figure, write_json
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.validate.models.conversion import to_double_sphere, to_kannala_brandt, to_ucm
from omnisynth.validate.models.equivalence import (
    PIXELS_PER_UNIT,
    T1_MAPPINGS,
    T2_MAPPINGS,
    Fit,
    fit_t1,
    fit_t2,
)


def fit_figure(path: Path, fits: list[Fit], degrees: bool, xlabel: str, ylabel: str,
               title: str, ylim: tuple[float, float] | None = None) -> str:
    """Each mapping (solid) and its unified fit (dashed, same colour), as in Fig. 5 / 6."""
    plt = pyplot()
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
    return save_figure(fig, path)


def conversions(camera: UnifiedCamera) -> dict[str, dict[str, Any]]:
    """The camera converted to ucm (exact), kb and ds (fitted), or why it cannot be."""
    out = {}
    for name, fn in (("ucm", to_ucm), ("kb", to_kannala_brandt), ("ds", to_double_sphere)):
        try:
            params, err = fn(camera)
            out[name] = {"status": "ok", "params": params, **err}
        except ValueError as e:  # e.g. ucm of a camera with distortion
            out[name] = {"status": "failed", "reason": str(e)}
    return out


def fit_report(out: Path, camera: UnifiedCamera, source: str, max_rp: float = 3.0
               ) -> dict[str, Any]:
    """Fit every mapping, convert ``camera``, write fit.json, fit.md and the two figures."""
    t2 = []
    for name in T2_MAPPINGS:
        ranges = (80.0,) if name == "perspective" else (90.0, 95.0)
        t2 += [fit_t2(name, r) for r in ranges]
    t1 = [fit_t1(name, max_rp) for name in T1_MAPPINGS]
    report: dict[str, Any] = {
        "pixels_per_unit": PIXELS_PER_UNIT, "captured_rays": [f.summary() for f in t2],
        "pinhole_based": [f.summary() for f in t1], "camera": source,
        "camera_resolution": [camera.width, camera.height],
        "conversions": conversions(camera)}
    wide = [f for f in t2 if abs(math.degrees(f.samples[-1]) - 95) < 1e-6
            or f.mapping == "perspective"]
    report["plots"] = [
        fit_figure(out / "fig6_captured_rays.png", wide, True, "theta (deg)", "r (f = 1)",
                   "captured-rays mappings (solid) and their unified fits (dashed)",
                   ylim=(0, 3)),
        fit_figure(out / "fig5_pinhole_based.png", t1, False, "r_p (f_p = 1)", "r_f",
                   "pinhole-based mappings (solid) and their unified fits (dashed)")]
    write_json(out / "fit.json", report)
    (out / "fit.md").write_text(fit_markdown(report))
    return report


def _rows(rows: list[dict[str, Any]], keys: list[str]) -> list[str]:
    return markdown_table(keys, ([r.get(k) for k in keys] for r in rows))


def fit_markdown(report: dict[str, Any]) -> str:
    """fit.md: the two tables of fits and the conversions."""
    lines = ["# The unified model against other fisheye mappings", "",
             f"Residuals in pixels for an image scale of {report['pixels_per_unit']:g} px per "
             "unit radius (f = 1 mappings scaled by it). Cost: sum of absolute radius errors.",
             "", "## Captured-rays mappings r(theta) (Table II, Fig. 6)", ""]
    lines += _rows(report["captured_rays"], ["mapping", "range", "xi", "f", "max_residual_px",
                                             "rms_residual_px"])
    lines += ["", "Stereographic is xi = 1, f = 2 exactly, perspective xi = 0; orthographic is "
              "the limit xi -> infinity (the fit stops at its bound).", "",
              "## Pinhole-based mappings r_f(r_p) (Table I, Fig. 5)", ""]
    lines += _rows(report["pinhole_based"], ["mapping", "range", "xi", "f_f", "f_p",
                                             "max_residual_px", "rms_residual_px"])
    size = "x".join(str(v) for v in report.get("camera_resolution", ()))
    lines += ["", f"## Conversions of {report['camera']}" + (f" ({size} images)" if size else ""),
              ""]
    rows = [{"model": k, **v, "params": ", ".join(f"{p}={x:.6g}" for p, x in
                                                 v.get("params", {}).items())}
            for k, v in report["conversions"].items()]
    lines += _rows(rows, ["model", "status", "max_px", "mean_px", "params"])
    lines.append("")
    return "\n".join(lines)
