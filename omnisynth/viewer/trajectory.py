"""The camera centres of a dataset drawn from above and from the front, as inline SVG.

World frame (omnisynth's scenes: y down, so the floor is at the largest y). The *top view*
looks down the world's +y axis: x to the right, z up the page. The *front view* looks along
the world's +z axis: x to the right, y down the page (a calibration set's board, in its z = 0
plane, faces the cameras there). Every frame is a group ``<g class="cam" data-frame="K">``
(a dot at the camera centre and a tick along its optical axis) that the page highlights and
clicks; targets are drawn as the outline of their corners, a sequence's centres joined in
order.
"""

from __future__ import annotations

from dataclasses import dataclass
from html import escape

import numpy as np

WIDTH, HEIGHT = 380, 300
MARGIN_LEFT, MARGIN_RIGHT, MARGIN_TOP, MARGIN_BOTTOM = 46, 12, 22, 36
AXIS_TICK_PX = 18
"""Length of a camera's optical-axis tick, in SVG units (a full-length axis in the plot's
plane; shorter as the axis leaves it)."""


@dataclass(frozen=True)
class Projection:
    """One view of the world: which world axes run right and up the page."""

    name: str
    title: str
    right: int  # world axis index shown to the right
    up: int  # world axis index shown up the page
    up_sign: float  # +1: larger values up; -1: larger values down
    label_right: str
    label_up: str


TOP = Projection("top", "top view (looking down +y)", 0, 2, 1.0, "x (m)", "z (m)")
FRONT = Projection("front", "front view (looking along +z)", 0, 1, -1.0, "x (m)", "y (m, down)")


def _ticks(lo: float, hi: float) -> list[float]:
    from matplotlib.ticker import MaxNLocator

    return [float(t) for t in MaxNLocator(nbins=5).tick_values(lo, hi) if lo <= t <= hi]


def _fmt(value: float) -> str:
    return f"{value:.3g}" if abs(value) >= 1e-9 else "0"


def svg(projection: Projection, centres: np.ndarray, axes: np.ndarray,
        outlines: list[tuple[str, np.ndarray]], joined: bool) -> str:
    """The view as an ``<svg>`` element: ``centres`` (N, 3) and optical ``axes`` (N, 3) in the
    world frame, ``outlines`` (name, (M, 3) world points) of the targets, the centres
    ``joined`` by a line in order (a sequence)."""
    r, u, s = projection.right, projection.up, projection.up_sign
    pts = [centres] + [o for _, o in outlines]
    every = np.concatenate([p for p in pts if len(p)]) if any(len(p) for p in pts) \
        else np.zeros((1, 3))
    xs, ys = every[:, r], every[:, u] * s
    span = max(float(xs.max() - xs.min()), float(ys.max() - ys.min()), 1e-3)
    pad = 0.08 * span
    x0, x1 = float(xs.min()) - pad, float(xs.max()) + pad
    y0, y1 = float(ys.min()) - pad, float(ys.max()) + pad
    plot_w = WIDTH - MARGIN_LEFT - MARGIN_RIGHT
    plot_h = HEIGHT - MARGIN_TOP - MARGIN_BOTTOM
    scale = min(plot_w / (x1 - x0), plot_h / (y1 - y0))  # equal aspect: metres are metres
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    x0, x1 = cx - plot_w / scale / 2, cx + plot_w / scale / 2
    y0, y1 = cy - plot_h / scale / 2, cy + plot_h / scale / 2

    def px(p: np.ndarray) -> tuple[float, float]:
        return (MARGIN_LEFT + (p[r] - x0) * scale, MARGIN_TOP + (y1 - p[u] * s) * scale)

    out = [f'<svg class="trajectory" id="trajectory-{projection.name}" viewBox="0 0 {WIDTH} '
           f'{HEIGHT}" xmlns="http://www.w3.org/2000/svg" role="img" '
           f'aria-label="{escape(projection.title)}">',
           f'<text class="title" x="{WIDTH / 2:.1f}" y="14" text-anchor="middle">'
           f'{escape(projection.title)}</text>',
           f'<rect class="frame" x="{MARGIN_LEFT}" y="{MARGIN_TOP}" width="{plot_w}" '
           f'height="{plot_h}"/>']
    for t in _ticks(x0, x1):
        x = MARGIN_LEFT + (t - x0) * scale
        out.append(f'<line class="grid" x1="{x:.1f}" y1="{MARGIN_TOP}" x2="{x:.1f}" '
                   f'y2="{MARGIN_TOP + plot_h}"/><text class="tick" x="{x:.1f}" '
                   f'y="{MARGIN_TOP + plot_h + 13}" text-anchor="middle">{_fmt(t)}</text>')
    for t in _ticks(y0, y1):
        y = MARGIN_TOP + (y1 - t) * scale
        out.append(f'<line class="grid" x1="{MARGIN_LEFT}" y1="{y:.1f}" '
                   f'x2="{MARGIN_LEFT + plot_w}" y2="{y:.1f}"/><text class="tick" '
                   f'x="{MARGIN_LEFT - 4}" y="{y + 3:.1f}" text-anchor="end">{_fmt(t * s)}'
                   '</text>')
    out.append(f'<text class="label" x="{MARGIN_LEFT + plot_w / 2:.1f}" y="{HEIGHT - 6}" '
               f'text-anchor="middle">{escape(projection.label_right)}</text>'
               f'<text class="label" x="12" y="{MARGIN_TOP + plot_h / 2:.1f}" '
               f'text-anchor="middle" transform="rotate(-90 12 {MARGIN_TOP + plot_h / 2:.1f})">'
               f'{escape(projection.label_up)}</text>')
    for name, outline in outlines:
        points = " ".join(f"{a:.1f},{b:.1f}" for a, b in map(px, outline))
        out.append(f'<polygon class="target" points="{points}"><title>{escape(name)}</title>'
                   '</polygon>')
    if joined and len(centres) > 1:
        points = " ".join(f"{a:.1f},{b:.1f}" for a, b in map(px, centres))
        out.append(f'<polyline class="path" points="{points}"/>')
    for k, (c, a) in enumerate(zip(centres, axes, strict=True)):
        x, y = px(c)
        d = np.array([a[r], -a[u] * s])  # page direction of the optical axis (y down)
        x2, y2 = x + d[0] * AXIS_TICK_PX, y + d[1] * AXIS_TICK_PX
        out.append(f'<g class="cam" data-frame="{k}"><line x1="{x:.1f}" y1="{y:.1f}" '
                   f'x2="{x2:.1f}" y2="{y2:.1f}"/><circle cx="{x:.1f}" cy="{y:.1f}" r="3.2"/>'
                   '</g>')
    out.append("</svg>")
    return "".join(out)


def target_outline(T_world_target: np.ndarray, object_points: np.ndarray) -> np.ndarray:
    """The rectangle around a target's corners (its own x-y extent), in the world (5, 3)."""
    p = np.asarray(object_points, float)
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    z = float(np.median(p[:, 2]))
    corners = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z],
                        [lo[0], hi[1], z], [lo[0], lo[1], z]])
    pose = np.asarray(T_world_target, float)
    return corners @ pose[:3, :3].T + pose[:3, 3]


def views(raw: dict) -> dict[str, str]:
    """Both views of dataset.json ``raw`` (``{"top": svg, "front": svg}``)."""
    frames = raw["frames"]
    poses = np.array([f["T_world_cam"] for f in frames], float).reshape(-1, 4, 4)
    centres, axes = poses[:, :3, 3], poses[:, :3, 2]
    points = {}
    for frame in frames:
        for t in frame["targets"]:
            points.setdefault(t["id"], t["object_points"])
    outlines = [(t["id"], target_outline(t["T_world_target"], points[t["id"]]))
                for t in raw["targets"] if t["id"] in points]
    joined = any("timestamp_ns" in f for f in frames)
    return {p.name: svg(p, centres, axes, outlines, joined) for p in (TOP, FRONT)}
