"""The leaderboard's plots (matplotlib, Agg), one figure per file:

* ``projection_difference.png``: the headline, per scenario and calibrator (px, log scale):
  the board-aligned projection difference over the pixels the corners covered (where the data
  constrained the model, in the frame the boards' poses give: a splined model's frame is free
  to turn), and beside it the whole-image difference (which also judges extrapolation);
  missing where no seed succeeded;
* ``success.png``: success rate per scenario and calibrator (a grid);
* ``honesty.png``: for calibrators with an uncertainty, the share of seen pixels within 1 and
  2 predicted sigmas per scenario beside the Gaussian rates (markers only: the scenarios are
  unrelated, so no line joins them);
* ``time.png``: calibration time per scenario and calibrator (s, log scale);
* ``realism_<axis>.png``: per realism axis, against its strengths ("none" first, in the
  suite's order): each detector's corner error (mean: filled, max: open, px, log scale), its
  radial bias (px; negative: towards the centre), its found rate, and each calibrator's
  board-aligned projection difference over the seen pixels (px, log scale).

Every figure gives a calibrator the same colour (:func:`colours`: its place in the
leaderboard's calibrator list).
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


def colours(board: dict[str, Any]) -> dict[str, Any]:
    """One colour per calibrator, the same in every figure: tab10 (tab20 beyond ten) by the
    calibrator's place in the leaderboard's list."""
    plt = pyplot()
    names = list(board["calibrators"])
    cmap = plt.get_cmap("tab10" if len(names) <= 10 else "tab20")
    return {name: cmap(k % cmap.N) for k, name in enumerate(names)}


def _markers(ax: Any, board: dict[str, Any], key: str, colour: dict[str, Any],
             filled: bool = True, label: bool = True) -> list[str]:
    """Per scenario, one marker per calibrator (offset side by side); the scenarios."""
    scenarios, calibrators, values = _grid(board, key)
    x = np.arange(len(scenarios))
    width = 0.8 / max(len(calibrators), 1)
    for k, name in enumerate(calibrators):
        ax.plot(x + (k - (len(calibrators) - 1) / 2) * width, values[k], "o", ls="none",
                color=colour[name], mfc=colour[name] if filled else "none",
                label=name if label else None)
    ax.set_xticks(x, scenarios, rotation=35, ha="right")
    ax.grid(True, which="both", alpha=0.3)
    return scenarios


def _log_scale(ax: Any, board: dict[str, Any], keys: tuple[str, ...]) -> None:
    """A log y axis where some value to plot is positive (matplotlib refuses a log axis with
    none: a suite whose every calibration failed); a linear one otherwise."""
    values = np.concatenate([_grid(board, key)[2].ravel() for key in keys])
    if np.any(np.isfinite(values) & (values > 0)):
        ax.set_yscale("log")


def _per_scenario(path: Path, board: dict[str, Any], key: str, ylabel: str, title: str,
                  log: bool) -> str:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(7.0, 0.8 * len(board["scenarios"]) + 3), 4.8))
    _markers(ax, board, key, colours(board))
    if log:
        _log_scale(ax, board, (key,))
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def projection_figure(path: Path, board: dict[str, Any]) -> str:
    """The headline: board-aligned difference over the covered pixels, and the whole-image
    difference beside it, on one log scale."""
    plt = pyplot()
    colour = colours(board)
    fig, (left, right) = plt.subplots(1, 2, sharey=True, figsize=(
        2 * max(6.0, 0.7 * len(board["scenarios"]) + 2.5), 5.0))
    _markers(left, board, "board_aligned_seen_mean_px", colour)
    _markers(right, board, "projection_diff_mean_px", colour, filled=False, label=False)
    _log_scale(left, board, ("board_aligned_seen_mean_px", "projection_diff_mean_px"))
    left.set_ylabel("projection difference mean (px)")
    left.set_title("over the covered pixels, board-aligned (where the data constrained it)",
                   fontsize=9)
    right.set_title("over the whole image (extrapolation included)", fontsize=9)
    left.legend(fontsize=7, ncol=2)
    fig.suptitle("lift with the recovered model, project with the truth")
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
    colour = colours(board)
    fig, ax = plt.subplots(figsize=(max(7.0, 0.8 * len(scenarios) + 3), 4.8))
    x = np.arange(len(scenarios))
    width = 0.8 / max(len(keep), 1)
    for j, k in enumerate(keep):
        at = x + (j - (len(keep) - 1) / 2) * width
        c = colour[calibrators[k]]
        ax.plot(at, 100 * one[k], "o", ls="none", color=c,
                label=f"{calibrators[k]}: within 1 sigma")
        ax.plot(at, 100 * two[k], "s", ls="none", color=c, mfc="none",
                label=f"{calibrators[k]}: within 2 sigma")
    ax.axhline(100 * board["gaussian_within_1_sigma"], color="k", lw=1, ls=":")
    ax.axhline(100 * board["gaussian_within_2_sigma"], color="k", lw=1, ls="-.")
    ax.set_xticks(x, scenarios, rotation=35, ha="right")
    ax.set_ylim(0, 104)  # room for the markers at 100 %
    ax.set_ylabel("seen pixels within k predicted sigmas (%)")
    ax.set_title("is the predicted uncertainty honest? (black: Gaussian rates)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def _series(rows: list[dict[str, Any]], who: str, name: str, key: str,
            strengths: list[str]) -> np.ndarray:
    """``key`` of the rows of ``who`` = ``name`` by strength (NaN where missing)."""
    values = np.full(len(strengths), np.nan)
    for row in rows:
        if row[who] == name and row.get(key) is not None:
            values[strengths.index(row["strength"])] = row[key]
    return values


def realism_figure(path: Path, board: dict[str, Any], axis: dict[str, Any]) -> str:
    """The detectors' corner error and found rate and the calibrators' projection
    difference against the strengths of one realism axis."""
    plt = pyplot()
    strengths = [s["name"] for s in axis["strengths"]]
    x = np.arange(len(strengths))
    fig, (err, radial, found, proj) = plt.subplots(1, 4, figsize=(
        4 * max(4.0, 0.6 * len(strengths) + 2.2), 4.6))
    detectors = list(dict.fromkeys(r["detector"] for r in axis["detectors"]))
    cmap = plt.get_cmap("Dark2")
    for k, name in enumerate(detectors):
        c = cmap(k % cmap.N)
        err.plot(x, _series(axis["detectors"], "detector", name, "error_mean_px", strengths),
                 "o-", color=c, label=f"{name} mean")
        err.plot(x, _series(axis["detectors"], "detector", name, "error_max_px", strengths),
                 "o--", color=c, mfc="none", label=f"{name} max")
        radial.plot(x, _series(axis["detectors"], "detector", name, "radial_bias_px",
                               strengths), "o-", color=c, label=name)
        found.plot(x, 100 * _series(axis["detectors"], "detector", name, "found_rate",
                                    strengths), "o-", color=c, label=name)
    colour = colours(board)
    for name in board["calibrators"]:
        proj.plot(x, _series(axis["calibrators"], "calibrator", name,
                             "board_aligned_seen_mean_px", strengths), "o-",
                  color=colour[name], label=name)
    for ax, values in ((err, [r.get("error_max_px") for r in axis["detectors"]]),
                       (proj, [r.get("board_aligned_seen_mean_px")
                               for r in axis["calibrators"]])):
        if any(v is not None and v > 0 for v in values):
            ax.set_yscale("log")
    radial.axhline(0.0, color="k", lw=0.8)
    radial.set_ylabel("radial bias (px, < 0: towards the centre)")
    radial.set_title("detectors: radial bias", fontsize=9)
    for ax in (err, radial, found, proj):
        ax.set_xticks(x, strengths, rotation=30, ha="right")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    err.set_ylabel("corner error |detected - true| (px)")
    err.set_title("detectors: corner error", fontsize=9)
    found.set_ylim(0, 104)
    found.set_ylabel("views found (%)")
    found.set_title("detectors: found rate", fontsize=9)
    proj.set_ylabel("projection difference, board-aligned, seen (px)")
    proj.set_title("calibrators", fontsize=9)
    fig.suptitle(f"realism axis {axis['name']} (around {board.get('realism_scenario')})")
    return save_figure(fig, path)


def figures(out: Path, board: dict[str, Any]) -> list[str]:
    """Write the module docstring's figures into ``out``; returns their file names."""
    written = [
        projection_figure(out / "projection_difference.png", board),
        success_figure(out / "success.png", board),
        _per_scenario(out / "time.png", board, "seconds", "calibration time (s)",
                      "time per calibration", True),
    ]
    if (honest := honesty_figure(out / "honesty.png", board)) is not None:
        written.append(honest)
    for axis in board.get("realism") or []:
        written.append(realism_figure(out / f"realism_{axis['name']}.png", board, axis))
    return written
