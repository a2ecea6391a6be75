"""An EXR's geometry layers as colour images (``distance``, ``normal``, ``valid``) and the
distance layer's colour bar.

Every map shows the pixels outside the camera's image circle (``valid`` = 0) in
:data:`OUTSIDE_RGB` and, for ``distance`` and ``normal``, the pixels inside it whose ray hit
nothing (``distance`` = 0: the environment) in :data:`NO_HIT_RGB`, a colour none of the maps
use otherwise. ``distance`` is viridis over one range for the whole dataset (so frames compare),
``normal`` the world normal as ``(n + 1) / 2`` in R, G, B, ``valid`` light grey where 1.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from omnisynth.core.reporting import pyplot

DISTANCE_COLORMAP = "viridis"
OUTSIDE_RGB = (0, 0, 0)
"""Outside the image circle (``valid`` = 0): black."""
NO_HIT_RGB = (255, 0, 255)
"""Inside the image circle, no surface hit (``distance`` = 0): magenta, in no colour map here."""
VALID_RGB = (232, 232, 232)
"""``valid`` = 1: light grey."""


def hits(layers: dict[str, np.ndarray]) -> np.ndarray:
    """True where the pixel's ray is valid and hit a surface (``distance`` > 0)."""
    return (layers["valid"] > 0) & (layers["distance"] > 0)


def distance_range(layers: dict[str, np.ndarray]) -> tuple[float, float] | None:
    """(min, max) of ``distance`` over the hits, metres; None when nothing was hit."""
    d = layers["distance"][hits(layers)]
    return (float(d.min()), float(d.max())) if d.size else None


@functools.cache
def _lut(name: str) -> np.ndarray:
    """A matplotlib colour map as a (256, 3) uint8 table."""
    from matplotlib import colormaps

    return (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255 + 0.5).astype(np.uint8)


def _classes(layers: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) uint8: 0 outside the image circle, 1 no hit, 2 a hit; and the hit mask."""
    valid = layers["valid"] > 0
    hit = valid & (layers["distance"] > 0)
    return valid.view(np.uint8) + hit.view(np.uint8), hit


BACKGROUND = np.array([OUTSIDE_RGB, NO_HIT_RGB], np.uint8)


def distance_rgb(layers: dict[str, np.ndarray], lo: float, hi: float) -> np.ndarray:
    """``distance`` as RGB (H, W, 3) uint8: viridis from ``lo`` to ``hi`` metres (clipped)."""
    classes, hit = _classes(layers)
    span = hi - lo if hi > lo else 1.0
    level = np.rint(np.clip((layers["distance"] - lo) / span, 0.0, 1.0) * 255).astype(np.intp)
    index = np.where(hit, level + 2, classes)  # 0, 1: the background; 2..257: the colour map
    return np.concatenate([BACKGROUND, _lut(DISTANCE_COLORMAP)])[index]


def normal_rgb(layers: dict[str, np.ndarray]) -> np.ndarray:
    """The world normal as RGB (H, W, 3) uint8: ``(n + 1) / 2`` of x, y, z in R, G, B."""
    classes, hit = _classes(layers)
    n = np.stack([layers[f"normal.{c}"] for c in "XYZ"], axis=-1)
    code = np.clip(np.rint((n + 1.0) * 127.5), 0, 255).astype(np.uint8)
    return np.where(hit[..., None], code, BACKGROUND[np.minimum(classes, 1)])


def valid_rgb(layers: dict[str, np.ndarray]) -> np.ndarray:
    """``valid`` as RGB (H, W, 3) uint8: VALID_RGB where 1, OUTSIDE_RGB where 0."""
    return np.array([OUTSIDE_RGB, VALID_RGB], np.uint8)[(layers["valid"] > 0).view(np.uint8)]


def normal_swatches() -> dict[str, str]:
    """The normal map's colour of each axis direction, as CSS hex: ``{"+x": "#ff8080", ...}``."""
    out = {}
    for k, axis in enumerate("xyz"):
        for sign in (1, -1):
            n = np.zeros(3)
            n[k] = sign
            rgb = np.clip(np.rint((n + 1.0) * 127.5), 0, 255).astype(int)
            out[f"{'+' if sign > 0 else '-'}{axis}"] = "#" + "".join(f"{c:02x}" for c in rgb)
    return out


def css(rgb: tuple[int, int, int]) -> str:
    """An RGB triple as CSS hex."""
    return "#" + "".join(f"{c:02x}" for c in rgb)


def distance_colour_bar(path: Path, lo: float, hi: float) -> str:
    """The distance map's colour bar with its units and the two special colours, as a PNG at
    ``path``; returns the file's name."""
    from matplotlib.colors import Normalize
    from matplotlib.patches import Patch

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(4.6, 1.25))
    bar = fig.colorbar(plt.cm.ScalarMappable(norm=Normalize(lo, hi if hi > lo else lo + 1.0),
                                             cmap=DISTANCE_COLORMAP),
                       cax=ax, orientation="horizontal")
    bar.set_label("distance along the ray (m)")
    handles = [Patch(facecolor=np.array(NO_HIT_RGB) / 255, edgecolor="0.3",
                     label="no hit (distance 0)"),
               Patch(facecolor=np.array(OUTSIDE_RGB) / 255, edgecolor="0.3",
                     label="outside image (valid 0)")]
    fig.legend(handles=handles, loc="upper center", ncol=2, fontsize=8, frameon=False)
    fig.subplots_adjust(left=0.05, right=0.95, top=0.62, bottom=0.42)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path).name


__all__ = ["NO_HIT_RGB", "OUTSIDE_RGB", "VALID_RGB", "css", "distance_colour_bar",
           "distance_range", "distance_rgb", "hits", "normal_rgb", "normal_swatches",
           "valid_rgb"]
