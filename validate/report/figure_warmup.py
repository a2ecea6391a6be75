"""Importing this module fills matplotlib's caches by drawing one small figure in memory.

The worker processes that draw the report's figures are forked from a server that imports
this module (:data:`omnisynth.validate.report.validation.FIGURE_PRELOAD`), so each starts
with the fonts loaded and the mathtext of the usual log-axis tick labels parsed (pyparsing:
about 16 ms a label in a fresh process, a third of a report figure's time; cached by
matplotlib per label, font and resolution). Nothing is written; the figure is closed.
"""

from __future__ import annotations

import io

import numpy as np

from omnisynth.core.reporting import pyplot

WARM_DPI = 110
"""The resolution the report's figures are drawn at (:func:`omnisynth.core.reporting.save_figure`):
mathtext is cached per resolution."""


def draw_warm_up_figure() -> None:
    """A figure with what the report's figures use (log axes over twelve decades, a legend,
    a colour bar, a scatter, a quiver and a triangulated contour), laid out and drawn at
    :data:`WARM_DPI` into memory."""
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(6, 3))
    fig.set_dpi(WARM_DPI)
    x = np.logspace(-6, 6, 13)
    a1.semilogy(x, x, marker=".", label="warm")
    a1.legend(fontsize=8)
    a1.grid(True, which="both")
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 1, (60, 2))
    sc = a2.scatter(pts[:, 0], pts[:, 1], c=pts[:, 0], s=4)
    a2.quiver(pts[:, 0], pts[:, 1], pts[:, 1], pts[:, 0], pts[:, 0])
    a2.tricontour(pts[:, 0], pts[:, 1], pts[:, 0] * pts[:, 1], levels=[0.1, 0.5])
    fig.colorbar(sc, ax=a2, label="warm (px)")
    fig.tight_layout()
    fig.savefig(io.BytesIO(), dpi="figure", format="png")
    plt.close(fig)


draw_warm_up_figure()
