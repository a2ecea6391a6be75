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


def uncertainty_figure(path: Path, dataset: Dataset, results: dict[str, CalibrationResult],
                       fields: dict[str, UncertaintyFields], views: list[View]) -> str | None:
    """Predicted sigma and true error (same colour scale, px) per calibrator with a map
    (``fields``: :func:`uncertainty_fields` by name); the seen region's pixels are outlined by
    the observed corners (grey dots)."""
    rows = {n: (r, fields[n]) for n, r in results.items() if n in fields}
    if not rows:
        return None
    plt = pyplot()
    truth = dataset.camera
    fig, axes = plt.subplots(len(rows), 2, figsize=(11.5, 4.3 * len(rows)), squeeze=False)
    for (name, (result, (sigma, errors, _seen))), (a1, a2) in zip(rows.items(), axes,
                                                                  strict=True):
        pix = result.uncertainty.pixels
        err = np.linalg.norm(errors, axis=1)
        top = float(np.nanpercentile(np.concatenate([sigma, err]), 99))
        corners = np.concatenate([v.image_points for v in views if v.id in result.poses])
        for ax, values, title in ((a1, sigma, "predicted sigma"), (a2, err, "true error")):
            sc = ax.scatter(pix[:, 0], pix[:, 1], c=values, s=9, marker="s", cmap="magma",
                            vmin=0.0, vmax=max(top, 1e-9))
            ax.scatter(corners[:, 0], corners[:, 1], s=0.5, c="0.6", alpha=0.5)
            fig.colorbar(sc, ax=ax, label="px")
            ax.set_title(f"{name}: {title}")
            ax.set_xlim(-0.5, truth.width - 0.5)
            ax.set_ylim(truth.height - 0.5, -0.5)
            ax.set_aspect("equal")
    return save_figure(fig, path)
