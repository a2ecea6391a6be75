"""The uncertainty part of the validation report: for every calibrator that reports a
projection uncertainty (:class:`omnisynth.validate.records.UncertaintyMap`), its summary, where
 the calibration is constrained by data and where it extrapolates, whether the
prediction is honest against the true error, a markdown section and ``uncertainty.png``
(predicted sigma beside the true error, one row per calibrator).

"Seen" pixels lie inside the convex hull of some view's observed corners
(:func:`omnisynth.validate.metrics.uncertainty.seen_mask`); elsewhere the calibration extrapolates.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.reporting import fmt, markdown_table, pyplot, save_figure
from omnisynth.validate.dataset.load import Dataset
from omnisynth.validate.metrics.uncertainty import (
    GAUSSIAN_WITHIN_1_SIGMA,
    GAUSSIAN_WITHIN_2_SIGMA,
    TRUSTED_SIGMA_PX,
    UncertaintyFields,
)
from omnisynth.validate.records import CalibrationResult, View


def markdown_section(entries: dict[str, Any]) -> list[str]:
    """The report's "Projection uncertainty" section; empty when no calibrator has one."""
    with_map = {n: e["uncertainty"] for n, e in entries.items() if e.get("uncertainty")}
    if not with_map:
        return []
    rows = []
    for name, u in with_map.items():
        s, h = u["sigma_px"], u["honesty"]
        rows.append([name, fmt(s["mean"], 3), fmt(s["max"], 3), fmt(s["centre"], 3),
                     fmt(s["at_90_deg"], 3), fmt(100 * u["seen_fraction"], 1),
                     fmt(u["true_error_mean_px"]["seen"], 3),
                     fmt(u["true_error_mean_px"]["extrapolated"], 3),
                     fmt(100 * h["seen"]["within_1_sigma"], 1),
                     fmt(100 * h["seen"]["within_2_sigma"], 1),
                     fmt(100 * u["trusted_fraction"], 1)])
    lines = ["## Projection uncertainty", "",
             "Predicted: the worst-direction standard deviation (px) of where the ray seen at "
             "a pixel lands, from the calibrator's own covariance. Seen: inside the convex hull "
             "of some view's corners; elsewhere the calibration extrapolates. Honest: the share "
             "of seen pixels whose true error lies within 1 and 2 predicted sigmas "
             f"(Gaussian: {100 * GAUSSIAN_WITHIN_1_SIGMA:.1f} % and "
             f"{100 * GAUSSIAN_WITHIN_2_SIGMA:.1f} %; far lower means the error is mostly bias "
             "the covariance does not know about, such as the detector's). Trusted: seen, and "
             f"predicted sigma at most {TRUSTED_SIGMA_PX} px.", "",
             *markdown_table(["calibrator", "sigma mean", "sigma max", "sigma centre",
                              "sigma 90 deg", "seen %", "true err seen", "true err extrap.",
                              "within 1 sigma %", "within 2 sigma %", "trusted %"], rows), ""]
    for name, u in with_map.items():
        lines.append(f"- **{name}**: trustworthy over {100 * u['trusted_fraction']:.0f} % of "
                     f"the image circle (the pixels it lifts); "
                     f"{100 * (1 - u['seen_fraction']):.0f} % is extrapolated (no corners seen "
                     "there).")
    return lines


CONTOUR_LEVELS_PX = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
"""Contour levels drawn over both maps (px)."""


def uncertainty_figure(path: Path, dataset: Dataset, results: dict[str, CalibrationResult],
                       fields: dict[str, UncertaintyFields], views: list[View]) -> str | None:
    """Predicted sigma and true error (same colour scale, px) per calibrator with a map
    (``fields``: :func:`~omnisynth.validate.metrics.uncertainty.uncertainty_fields` by name),
    with contours at
    :data:`CONTOUR_LEVELS_PX` and the covered region (the pixels inside some view's corners,
    where the calibration does not extrapolate) outlined in white; u, v in OpenCV pixels."""
    rows = {n: (r, fields[n]) for n, r in results.items() if n in fields}
    if not rows:
        return None
    plt = pyplot()
    truth = dataset.camera
    fig, axes = plt.subplots(len(rows), 2, figsize=(11.5, 4.4 * len(rows)), squeeze=False)
    for (name, (result, (sigma, errors, seen))), (a1, a2) in zip(rows.items(), axes,
                                                                 strict=True):
        pix = result.uncertainty.pixels
        err = np.linalg.norm(errors, axis=1)
        top = float(np.nanpercentile(np.concatenate([sigma, err]), 99))
        for ax, values, title in ((a1, sigma, "predicted sigma"), (a2, err, "true error")):
            sc = ax.scatter(pix[:, 0], pix[:, 1], c=values, s=9, marker="s", cmap="magma",
                            vmin=0.0, vmax=max(top, 1e-9))
            finite = np.isfinite(values)
            levels = [v for v in CONTOUR_LEVELS_PX if v < np.nanmax(values[finite], initial=0)]
            if finite.sum() >= 3 and levels:
                lines = ax.tricontour(pix[finite, 0], pix[finite, 1], values[finite],
                                      levels=levels, colors="0.75", linewidths=0.6)
                ax.clabel(lines, fontsize=6, fmt="%g")
            if seen.any() and not seen.all():
                ax.tricontour(pix[:, 0], pix[:, 1], seen.astype(float), levels=[0.5],
                              colors="white", linewidths=1.2, linestyles="--")
            fig.colorbar(sc, ax=ax, label=f"{title} (px)")
            ax.set_title(f"{name}: {title}; dashed: covered region", fontsize=9)
            ax.set_xlabel("u (px)")
            ax.set_ylabel("v (px)")
            ax.set_xlim(-0.5, truth.width - 0.5)
            ax.set_ylim(truth.height - 0.5, -0.5)
            ax.set_aspect("equal")
    return save_figure(fig, path)
