"""A furnished room (``[scene.room] style = "furnished"``): Mitsuba shape and emitter dicts.

Everything is built from Mitsuba's own primitives (rectangles, cubes, cylinders, spheres) and
BSDFs, with procedural textures generated here in numpy (no asset files): a wooden plank floor,
papered walls, a tiled ceiling, a window in the -x wall through which a seeded sky (an
``envmap`` from a small generated HDR bitmap) is seen, a table, a chair, shelves with boxes,
a floor lamp (a glowing shade and a point light inside it) and a ceiling lamp (a point light,
whose irradiance falls as 1/d^2). Each target stands on an easel: legs behind the board, a tray
rail in front of its lower edge and a clamp over the middle of its upper border, which hide
corners in oblique views (render/occlusion.py finds which).

World frame as the rest of render/: y down, so the floor is the room's +y face. Every draw
comes from ``numpy.random.default_rng(room.texture_seed)``, so a spec gives the same room.
Mitsuba is imported only inside the functions that build Mitsuba objects.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from omnisynth.render.spec_types import PlacedTarget, Room

TEXTURE_PX = 256
"""Edge of every generated texture (px): the room's surfaces are seen at a few px per cm."""
WINDOW = (1.4, 1.1)
"""The window's width along z and height (m), centred on the -x wall, its sill 0.9 m up."""
CEILING_LAMP_W_PER_SR = 3.0
"""The ceiling lamp's intensity (rgb, W/sr): irradiance I cos / d^2 on a surface at d."""
FLOOR_LAMP_W_PER_SR = 1.5
SHADE_RADIANCE = 1.5
"""The floor lamp's glowing shade (sphere, radius 0.12 m), an area emitter (radiance)."""


def _transform(matrix: np.ndarray):
    import mitsuba as mi

    return mi.ScalarTransform4f(np.asarray(matrix, dtype=np.float64).tolist())


def _bitmap(image: np.ndarray) -> dict:
    """A bilinear, repeating bitmap texture of an (H, W, 3) albedo array."""
    import mitsuba as mi

    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image, np.float32)),
            "raw": True, "filter_type": "bilinear", "wrap_mode": "repeat"}


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """(size, size) value noise in [0, 1]: a (cells+1)^2 random grid, bilinearly upsampled."""
    grid = rng.uniform(0.0, 1.0, size=(cells + 1, cells + 1))
    idx = np.linspace(0, cells, size, endpoint=False)
    i0 = np.floor(idx).astype(int)
    f = idx - i0
    rows = grid[i0] * (1 - f[:, None]) + grid[i0 + 1] * f[:, None]
    return rows[:, i0] * (1 - f[None, :]) + rows[:, i0 + 1] * f[None, :]


def wood_texture(rng: np.random.Generator, size: int = TEXTURE_PX, planks: int = 6
                 ) -> np.ndarray:
    """Floor planks along the texture's u axis: per plank a seeded brown, a grain of
    sin(2 pi (8 v + 3 noise)) rings, dark 2-px gaps between planks and at staggered ends."""
    img = np.zeros((size, size, 3))
    base = np.array([0.45, 0.28, 0.14])
    noise = _smooth_noise(rng, size, 8)
    v = np.arange(size)[None, :] / size
    rows = size // planks
    for k in range(planks):
        tone = base * rng.uniform(0.7, 1.25) + rng.uniform(-0.03, 0.03, 3)
        grain = 0.85 + 0.15 * np.sin(2 * np.pi * (8 * v + 3 * noise[k * rows:(k + 1) * rows]))
        img[k * rows:(k + 1) * rows] = tone * grain[..., None]
        img[k * rows:k * rows + 2] = 0.05  # gap between planks
        end = int(rng.integers(0, size - 2))
        img[k * rows:(k + 1) * rows, end:end + 2] = 0.05  # a plank's end
    return np.clip(img, 0.0, 1.0)


def tile_texture(rng: np.random.Generator, size: int = TEXTURE_PX, tiles: int = 4) -> np.ndarray:
    """Square tiles (a seeded light tone each, slightly mottled) with 3-px grey grout."""
    step = size // tiles
    tone = rng.uniform(0.6, 0.85, size=(tiles, tiles, 1)) * np.array([1.0, 0.98, 0.93])
    img = np.kron(tone, np.ones((step, step, 1)))
    img *= (0.92 + 0.08 * _smooth_noise(rng, size, 16))[..., None]
    grout = (np.arange(size) % step) < 3
    img[grout] = 0.3
    img[:, grout] = 0.3
    return np.clip(img, 0.0, 1.0)


def wallpaper_texture(rng: np.random.Generator, size: int = TEXTURE_PX) -> np.ndarray:
    """Vertical stripes of two seeded colours with a diamond lattice of dots over them."""
    a, b = rng.uniform(0.35, 0.8, size=(2, 3))
    u = np.arange(size)
    stripe = ((u // (size // 8)) % 2).astype(float)
    img = a * (1 - stripe)[None, :, None] + b * stripe[None, :, None] * np.ones((size, 1, 1))
    cell = size // 8
    yy, xx = np.mgrid[0:size, 0:size]
    dy = (yy % cell) - cell / 2
    dx = ((xx + (yy // cell % 2) * cell // 2) % cell) - cell / 2
    img[dx * dx + dy * dy < (cell / 6) ** 2] = rng.uniform(0.1, 0.9, 3)
    return img


def spines_texture(rng: np.random.Generator, size: int = 64) -> np.ndarray:
    """Book spines or a box's print: vertical bands of random width and colour."""
    img = np.zeros((size, size, 3))
    x = 0
    while x < size:
        w = int(rng.integers(3, 12))
        img[:, x:x + w] = rng.uniform(0.05, 0.85, 3)
        x += w
    return img


def sky_bitmap(rng: np.random.Generator, width: int = 64) -> np.ndarray:
    """A latitude-longitude HDR sky (width x width/2, Mitsuba's envmap layout: row 0 at the
    envmap's +y pole): a blue gradient brightening to the horizon, a grey ground half and a
    seeded sun (a Gaussian blob, peak 40 times the sky), normalised to mean radiance 1."""
    h = width // 2
    theta = (np.arange(h) + 0.5) / h * np.pi  # from the envmap's +y axis
    phi = (np.arange(width) + 0.5) / width * 2 * np.pi
    up = np.cos(theta)[:, None] * np.ones((1, width))
    sky = np.where(up[..., None] > 0, np.array([0.35, 0.5, 0.9]) * (1.2 - 0.6 * up[..., None]),
                   np.array([0.35, 0.33, 0.3]))
    sun_theta, sun_phi = rng.uniform(0.25, 0.45) * np.pi, rng.uniform(0, 2 * np.pi)
    d = (np.sin(theta)[:, None] * np.sin(sun_theta) * np.cos(phi[None, :] - sun_phi)
         + np.cos(theta)[:, None] * np.cos(sun_theta))
    sky = sky + 40.0 * np.exp(-(1 - d[..., None]) / 0.002) * np.array([1.0, 0.95, 0.85])
    weights = np.sin(theta)[:, None, None]  # the sphere's area element per texel
    return (sky / (np.sum(sky.mean(axis=2, keepdims=True) * weights) / np.sum(
        weights * np.ones_like(sky[..., :1])))).astype(np.float32)


def _frame(center: np.ndarray, u: np.ndarray, v: np.ndarray, n: np.ndarray) -> np.ndarray:
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u, v, n, center
    return m


def _rect(center: Sequence[float], u: np.ndarray, v: np.ndarray, bsdf: dict,
          facing: Sequence[float] | None = None) -> dict:
    """A rectangle spanning center +- u +- v (half-edge vectors), normal u x v, turned (u
    negated) so that the normal points towards ``facing`` where given: Mitsuba's BSDFs are
    one-sided, a wall's back is black."""
    n = np.cross(u, v)
    if facing is not None and n @ (np.asarray(facing, float) - np.asarray(center, float)) < 0:
        u, n = -u, -n
    return {"type": "rectangle", "bsdf": bsdf,
            "to_world": _transform(_frame(np.asarray(center, float), u, v, n / np.linalg.norm(n)))}


def _box(center: Sequence[float], half: Sequence[float], bsdf: dict) -> dict:
    """An axis-aligned cube of half extents ``half`` (m) at ``center``."""
    m = np.diag([*half, 1.0])
    m[:3, 3] = center
    return {"type": "cube", "to_world": _transform(m), "bsdf": bsdf}


def _rod(p0: Sequence[float], p1: Sequence[float], radius: float, bsdf: dict) -> dict:
    return {"type": "cylinder", "p0": [float(x) for x in p0], "p1": [float(x) for x in p1],
            "radius": radius, "bsdf": bsdf}


def _diffuse(value: np.ndarray | Sequence[float] | dict) -> dict:
    if isinstance(value, dict):
        return {"type": "diffuse", "reflectance": value}
    return {"type": "diffuse", "reflectance": {"type": "rgb", "value": [float(x) for x in value]}}


def _walls(room: Room, rng: np.random.Generator) -> dict[str, dict]:
    """Floor (planks), ceiling (tiles), four papered walls, the -x wall cut round a window."""
    c = np.asarray(room.center, float)
    hx, hy, hz = (s / 2 for s in room.size)
    ex, ey, ez = np.eye(3)
    floor_y, ceil_y = c[1] + hy, c[1] - hy
    reps = 2.0 / np.array([1.0, 1.0])  # texture repeats per metre along u, v
    wood = {"type": "diffuse", "reflectance": {**_bitmap(wood_texture(rng)),
                                               "to_uv": _uv_scale(hx * reps[0], hz * reps[1])}}
    tiles = _diffuse({**_bitmap(tile_texture(rng)), "to_uv": _uv_scale(hx * 1.5, hz * 1.5)})
    paper = _bitmap(wallpaper_texture(rng))
    shapes = {
        "room_floor": _rect([c[0], floor_y, c[2]], hx * ex, hz * ez, wood, c),
        "room_ceiling": _rect([c[0], ceil_y, c[2]], hx * ex, hz * ez, tiles, c),
        "room_wall_px": _rect(c + hx * ex, hz * ez, hy * ey, _diffuse(
            {**paper, "to_uv": _uv_scale(hz, hy)}), c),
        "room_wall_pz": _rect(c + hz * ez, hy * ey, hx * ex, _diffuse(
            {**paper, "to_uv": _uv_scale(hy, hx)}), c),
        "room_wall_nz": _rect(c - hz * ez, hx * ex, hy * ey, _diffuse(
            {**paper, "to_uv": _uv_scale(hx, hy)}), c),
    }
    # -x wall: four panels round the window (normal +x into the room)
    ww, wh = min(WINDOW[0], hz), min(WINDOW[1], hy)
    sill = floor_y - min(0.9, 2 * hy - wh - 0.05)
    top = sill - wh
    x = c[0] - hx
    wall = _diffuse({**paper, "to_uv": _uv_scale(hz, hy)})
    z0, z1 = c[2] - ww / 2, c[2] + ww / 2
    for name, (ya, yb, za, zb) in {"below": (sill, floor_y, c[2] - hz, c[2] + hz),
                                   "above": (ceil_y, top, c[2] - hz, c[2] + hz),
                                   "left": (top, sill, c[2] - hz, z0),
                                   "right": (top, sill, z1, c[2] + hz)}.items():
        if yb - ya > 1e-6 and zb - za > 1e-6:
            shapes[f"room_wall_nx_{name}"] = _rect(
                [x, (ya + yb) / 2, (za + zb) / 2], (yb - ya) / 2 * ey, (zb - za) / 2 * ez, wall, c)
    frame = _diffuse([0.9, 0.9, 0.88])
    shapes["window_bar"] = _box([x + 0.02, (top + sill) / 2, c[2]], [0.02, wh / 2, 0.02], frame)
    shapes["window_sill"] = _box([x + 0.08, sill + 0.02, c[2]], [0.08, 0.02, ww / 2 + 0.05],
                                 frame)
    return shapes


def _uv_scale(su: float, sv: float) -> object:
    """A ``to_uv`` transform repeating a texture su times along u and sv along v."""
    import mitsuba as mi

    return mi.ScalarTransform4f().scale([max(su, 1e-3), max(sv, 1e-3), 1.0])


def _furniture(room: Room, rng: np.random.Generator) -> dict[str, dict]:
    """A table and chair by the +x wall, shelves of boxes along the +z wall, a floor lamp in
    the (-x, -z) corner; every piece at least 0.05 m inside the walls."""
    c = np.asarray(room.center, float)
    hx, hy, hz = (s / 2 for s in room.size)
    floor = c[1] + hy
    wood = {"type": "roughplastic", "alpha": 0.2,
            "diffuse_reflectance": _bitmap(wood_texture(rng, planks=3))}
    shapes: dict[str, dict] = {}
    # table: top 1.2 x 0.7 m at 0.75 m, four legs
    tx, tz = c[0] + hx - 0.45, c[2] + rng.uniform(-0.3, 0.3) * hz
    shapes["table_top"] = _box([tx, floor - 0.75, tz], [0.35, 0.02, 0.6], wood)
    leg = _diffuse([0.15, 0.1, 0.06])
    for k, (sx, sz) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
        shapes[f"table_leg_{k}"] = _rod([tx + sx * 0.3, floor, tz + sz * 0.55],
                                        [tx + sx * 0.3, floor - 0.73, tz + sz * 0.55], 0.025, leg)
    shapes["table_vase"] = {"type": "sphere", "center": [tx, floor - 0.85, tz - 0.3],
                            "radius": 0.08,
                            "bsdf": {"type": "roughconductor", "material": "Cu", "alpha": 0.3}}
    shapes["table_book"] = _box([tx - 0.05, floor - 0.79, tz + 0.25], [0.12, 0.02, 0.16],
                                _diffuse(rng.uniform(0.1, 0.8, 3)))
    # chair: seat, back, four legs, a seeded colour
    cx, cz = tx - 0.6, tz + 0.1
    paint = _diffuse(rng.uniform(0.1, 0.7, 3))
    shapes["chair_seat"] = _box([cx, floor - 0.45, cz], [0.22, 0.02, 0.22], paint)
    shapes["chair_back"] = _box([cx - 0.2, floor - 0.75, cz], [0.02, 0.28, 0.22], paint)
    for k, (sx, sz) in enumerate([(-1, -1), (-1, 1), (1, -1), (1, 1)]):
        shapes[f"chair_leg_{k}"] = _rod([cx + sx * 0.19, floor, cz + sz * 0.19],
                                        [cx + sx * 0.19, floor - 0.44, cz + sz * 0.19], 0.02, leg)
    # shelves along the +z wall: two uprights, four boards, boxes of printed spines
    sz0 = c[2] + hz - 0.2
    sx0 = c[0] + rng.uniform(-0.3, 0.1) * hx
    board = _diffuse([0.55, 0.4, 0.25])
    for k, dx in enumerate((-0.8, 0.8)):
        shapes[f"shelf_side_{k}"] = _box([sx0 + dx, floor - 0.9, sz0], [0.02, 0.9, 0.15], board)
    for level in range(4):
        y = floor - 0.1 - 0.5 * level
        shapes[f"shelf_{level}"] = _box([sx0, y, sz0], [0.78, 0.015, 0.15], board)
        x = sx0 - 0.74
        k = 0
        while True:
            w, h = rng.uniform(0.06, 0.2), rng.uniform(0.15, 0.4)
            if x + w > sx0 + 0.76:
                break
            shapes[f"shelf_{level}_box_{k}"] = _box(
                [x + w / 2, y - 0.015 - h / 2, sz0], [w / 2, h / 2, rng.uniform(0.08, 0.13)],
                _diffuse(_bitmap(spines_texture(rng))))
            x += w + rng.uniform(0.0, 0.08)
            k += 1
    # floor lamp in the (-x, -z) corner: a metal pole, a glowing shade, a point light in it
    lx, lz = c[0] - hx + 0.35, c[2] - hz + 0.35
    shapes["lamp_base"] = {"type": "disk", "bsdf": {"type": "conductor", "material": "Al"},
                           "to_world": _transform(_frame(np.array([lx, floor - 0.01, lz]),
                                                         np.array([0.15, 0, 0]),
                                                         np.array([0, 0, 0.15]),
                                                         np.array([0, -1.0, 0])))}
    shapes["lamp_pole"] = _rod([lx, floor, lz], [lx, floor - 1.45, lz], 0.015,
                               {"type": "roughconductor", "material": "Al", "alpha": 0.2})
    shapes["lamp_shade"] = {"type": "sphere", "center": [lx, floor - 1.6, lz], "radius": 0.12,
                            "emitter": {"type": "area", "radiance": {
                                "type": "rgb",
                                "value": [SHADE_RADIANCE, SHADE_RADIANCE * 0.85,
                                          SHADE_RADIANCE * 0.6]}}}
    shapes["lamp_light"] = {"type": "point", "position": [lx + 0.2, floor - 1.6, lz + 0.2],
                            "intensity": {"type": "rgb", "value": [FLOOR_LAMP_W_PER_SR,
                                                                   FLOOR_LAMP_W_PER_SR * 0.85,
                                                                   FLOOR_LAMP_W_PER_SR * 0.6]}}
    shapes["ceiling_light"] = {"type": "point", "position": [c[0], c[1] - hy + 0.3, c[2] - 0.5],
                               "intensity": {"type": "rgb", "value": CEILING_LAMP_W_PER_SR}}
    return shapes


TRAY_FRONT_M = 0.08
TRAY_RADIUS_M = 0.015
TRAY_GAP_M = 0.06
CLAMP_WIDTH_M = 0.06
CLAMP_DEPTH_M = 0.035
CLAMP_REACH = 0.8
"""How far the clamp reaches down the board's white margin (``border``), as a share of it: a
board is held by its margin, so 0.8 leaves a fifth of it white between the clamp and the
printed pattern (10 mm on the default checkerboard's 50 mm, 6 mm on the ChArUco's 30 mm).
Reaching 15 mm short of the first corner row put the clamp on the first squares, and the
classic detector then put a corner beside it 1-6 px off in most views."""
CLAMP_REACH_NO_BORDER = 0.45
"""Without a ``border`` (a target type that has none): that share of the distance from the
sheet's top edge to its first corner row."""


def easel_shapes(placed: PlacedTarget, floor_y: float, name: str) -> dict[str, dict]:
    """A board's easel in the target's frame (printed face towards -z, the camera's side):
    three legs from the lower edge's back to the floor (behind the board), the tray's front
    rail (radius TRAY_RADIUS_M, TRAY_FRONT_M in front of the print, TRAY_GAP_M below the last
    corner row: it hides the last row from views below the board) and a clamp block over the
    middle of the upper border (CLAMP_WIDTH_M wide, CLAMP_DEPTH_M deep, over the margin only
    (CLAMP_REACH): it hides corners only from views well above)."""
    board = placed.board
    x0, x1, y0, y1 = board.bounds()
    t = placed.T_world_target

    def world(p: Sequence[float]) -> np.ndarray:
        return t[:3, :3] @ np.asarray(p, float) + t[:3, 3]

    metal = {"type": "roughconductor", "material": "Al", "alpha": 0.3}
    dark = _diffuse([0.08, 0.08, 0.08])
    xm = (x0 + x1) / 2
    shapes: dict[str, dict] = {}
    corners = board.object_points()
    top_row = float(corners[:, 1].min())
    drop = max(floor_y - float(world([xm, y1, 0.0])[1]), 0.0)
    for k, (dx, dz) in enumerate([(-0.35, 0.2), (0.35, 0.2), (0.0, -0.15)]):
        foot = world([xm + dx * (x1 - x0), y1, 0.02 + dz])
        foot[1] = floor_y
        if drop > 0.0:
            shapes[f"{name}_leg_{k}"] = _rod(world([xm, y1, 0.02]), foot, 0.012, metal)
    bottom_row = float(corners[:, 1].max())
    tray_y = bottom_row + TRAY_GAP_M
    shapes[f"{name}_tray"] = _rod(world([x0, tray_y, -TRAY_FRONT_M]),
                                  world([x1, tray_y, -TRAY_FRONT_M]), TRAY_RADIUS_M, metal)
    border = float(getattr(board, "border", 0.0) or 0.0)
    reach = y0 + (CLAMP_REACH * border if border > 0 else CLAMP_REACH_NO_BORDER * (top_row - y0))
    half = np.array([CLAMP_WIDTH_M / 2, (reach - (y0 - 0.02)) / 2, CLAMP_DEPTH_M / 2])
    centre = world([xm, (reach + y0 - 0.02) / 2, -CLAMP_DEPTH_M / 2 - 0.002])
    m = np.eye(4)
    m[:3, :3] = t[:3, :3] @ np.diag(half)
    m[:3, 3] = centre
    shapes[f"{name}_clamp"] = {"type": "cube", "to_world": _transform(m), "bsdf": dark}
    return shapes


def furnished_room(room: Room, targets: Sequence[PlacedTarget], environment: float
                   ) -> dict[str, dict]:
    """The whole furnished room: walls, furniture, lamps, each target's easel and the sky
    (an ``envmap`` of mean radiance ``environment``, none when it is 0)."""
    rng = np.random.default_rng(room.texture_seed)
    shapes = _walls(room, rng)
    shapes.update(_furniture(room, rng))
    floor_y = room.center[1] + room.size[1] / 2
    for k, placed in enumerate(targets):
        shapes.update(easel_shapes(placed, floor_y, f"easel_{k}"))
    if environment > 0:
        import mitsuba as mi

        shapes["environment"] = {"type": "envmap", "scale": float(environment),
                                 "bitmap": mi.Bitmap(sky_bitmap(rng))}
    return shapes


def _mean_rgb(value: object) -> float:
    """The mean of an rgb ``value`` entry (a number or three)."""
    return float(np.mean(np.asarray(value, float)))


def emitter_irradiance(entry: dict, point: np.ndarray, room: Room) -> float | None:
    """About how much irradiance (W/m^2, up to a common factor) one scene entry's emitter
    sends to ``point`` (world, m), or None when the entry emits nothing. Point light:
    I / d^2; sphere light of radiance L and radius r: L pi r^2 / d^2. The sky (``envmap``)
    counts 0, so it gets the least share (MIN_SAMPLING_SHARE): seen through one window, most
    directions its importance sampling draws hit a wall, so its light samples are mostly
    wasted, and the board's sky light (about 1 % of its irradiance here) comes almost all
    through the BSDF's samples, which MIS then weighs fully. Occlusion and the receiver's
    cosine are left out."""
    kind = entry.get("type")
    if kind == "point":
        d2 = float(np.sum((np.asarray(entry["position"], float) - point) ** 2))
        return _mean_rgb(entry["intensity"]["value"]) / max(d2, 1e-6)
    if kind == "envmap":
        return 0.0
    emitter = entry.get("emitter") if isinstance(entry, dict) else None
    if kind == "sphere" and isinstance(emitter, dict) and emitter.get("type") == "area":
        d2 = float(np.sum((np.asarray(entry["center"], float) - point) ** 2))
        radius = float(entry["radius"])
        return _mean_rgb(emitter["radiance"]["value"]) * np.pi * radius ** 2 / max(d2, 1e-6)
    return None


MIN_SAMPLING_SHARE = 0.02
"""The least share of emitter samples any emitter gets (so a light the irradiance estimate
underrates still gets samples: sampling weights change the noise, never the expectation)."""


def weight_emitters(scene: dict, point: np.ndarray, room: Room) -> None:
    """Give each emitter of ``scene`` a Mitsuba ``sampling_weight`` proportional to its
    :func:`emitter_irradiance` at ``point`` (the boards' centre), with at least
    MIN_SAMPLING_SHARE of the samples each. Mitsuba picks one emitter per light sample with
    probability weight / sum of weights and divides by it, so the image's expectation is
    unchanged; with probabilities proportional to each light's share of the irradiance the
    choice of emitter adds (almost) no variance on the board, where uniform choice among five
    lights of unequal strength made the board's Monte Carlo noise about 35 % of its contrast at
    16 spp (measured; the void's constant sky gave 5.5 % at 32 spp)."""
    found = {}
    for key, entry in scene.items():
        if isinstance(entry, dict):
            value = emitter_irradiance(entry, point, room)
            if value is not None:
                found[key] = value
    total = sum(found.values())
    if not found or total <= 0:
        return
    floor = MIN_SAMPLING_SHARE * total
    for key, value in found.items():
        weight = max(value, floor) / total
        target = scene[key]["emitter"] if scene[key].get("type") == "sphere" else scene[key]
        target["sampling_weight"] = float(weight)
