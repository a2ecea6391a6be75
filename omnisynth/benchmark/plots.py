"""The leaderboard's plots (matplotlib, Agg), one figure per file:

* ``projection_difference.png``: projection difference mean (px, log scale) per scenario, one
  marker per calibrator (missing where no seed succeeded);
* ``success.png``: success rate per scenario and calibrator (a grid);
* ``honesty.png``: for calibrators with an uncertainty, the share of seen pixels within 1 and
  2 predicted sigmas per scenario beside the Gaussian rates;
* ``time.png``: calibration time per scenario and calibrator (s, log scale).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.reporting import pyplot, save_figure


def _grid(board: dict[str, Any], key: str) -> tuple[list[str], list[str], np.ndarray]:
    scenarios = [s["name"] for s in board["scenarios"]]
    calibrators = list(board["calibrators"])
    values = np.full((len(calibrators), len(scenarios)), np.nan)
    for row in board["rows"]:
        v = row.get(key)
        if v is not None:
            values[calibrators.index(row["calibrator"]), scenarios.index(row["scenario"])] = v
    return scenarios, calibrators, values


def _per_scenario(path: Path, board: dict[str, Any], key: str, ylabel: str, title: str,
                  log: bool) -> str:
    plt = pyplot()
    scenarios, calibrators, values = _grid(board, key)
    fig, ax = plt.subplots(figsize=(max(7.0, 0.8 * len(scenarios) + 3), 4.8))
    x = np.arange(len(scenarios))
    width = 0.8 / max(len(calibrators), 1)
    for k, name in enumerate(calibrators):
        ax.plot(x + (k - (len(calibrators) - 1) / 2) * width, values[k], "o", label=name)
    if log:
        ax.set_yscale("log")
    ax.set_xticks(x, scenarios, rotation=35, ha="right")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def success_figure(path: Path, board: dict[str, Any]) -> str:
    plt = pyplot()
    scenarios, calibrators, values = _grid(board, "success_rate")
    fig, ax = plt.subplots(figsize=(max(7.0, 0.8 * len(scenarios) + 3),
                                    0.45 * len(calibrators) + 2))
    im = ax.imshow(values, vmin=0.0, vmax=1.0, cmap="RdYlGn", aspect="auto")
    for (i, j), v in np.ndenumerate(values):
        ax.text(j, i, "-" if np.isnan(v) else f"{v:.0%}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(scenarios)), scenarios, rotation=35, ha="right")
    ax.set_yticks(range(len(calibrators)), calibrators)
    ax.set_title("success rate over seeds")
    fig.colorbar(im, ax=ax)
    return save_figure(fig, path)


def honesty_figure(path: Path, board: dict[str, Any]) -> str | None:
    plt = pyplot()
    scenarios, calibrators, one = _grid(board, "within_1_sigma")
    _, _, two = _grid(board, "within_2_sigma")
    keep = [k for k in range(len(calibrators)) if np.isfinite(one[k]).any()]
    if not keep:
        return None
    fig, ax = plt.subplots(figsize=(max(7.0, 0.8 * len(scenarios) + 3), 4.8))
    x = np.arange(len(scenarios))
    for k in keep:
        line, = ax.plot(x, 100 * one[k], "o-", label=f"{calibrators[k]}: within 1 sigma")
        ax.plot(x, 100 * two[k], "s--", color=line.get_color(),
                label=f"{calibrators[k]}: within 2 sigma")
    ax.axhline(100 * board["gaussian_within_1_sigma"], color="k", lw=1, ls=":")
    ax.axhline(100 * board["gaussian_within_2_sigma"], color="k", lw=1, ls="-.")
    ax.set_xticks(x, scenarios, rotation=35, ha="right")
    ax.set_ylim(0, 100)
    ax.set_ylabel("seen pixels within k predicted sigmas (%)")
    ax.set_title("is the predicted uncertainty honest? (black: Gaussian rates)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def figures(out: Path, board: dict[str, Any]) -> list[str]:
    """Write the module docstring's figures into ``out``; returns their file names."""
    written = [
        _per_scenario(out / "projection_difference.png", board, "projection_diff_mean_px",
                      "projection difference mean (px)",
                      "lift with the recovered model, project with the truth", True),
        success_figure(out / "success.png", board),
        _per_scenario(out / "time.png", board, "seconds", "calibration time (s)",
                      "time per calibration", True),
    ]
    if (honest := honesty_figure(out / "honesty.png", board)) is not None:
        written.append(honest)
    return written
