"""A printed board that is not the ideal one: print errors in its plane and a bend out of it.

A target table may hold ``deformation = {print_error_mm = .., print_stretch = ..,
stretch_deg = .., bend_mm = .., seed = ..}`` (checkerboards; every field optional, all 0 by
default, which is the ideal board: a spec without the table renders, records and keys as
before). The board is then rendered as a triangle mesh whose texture coordinates are the
ideal sheet's, so the printed pattern travels with the vertices, and its corners' truth is
the deformed corners projected exactly. One realisation, drawn from ``seed``, holds for
every view (a board is printed once; a rigid board keeps its bend).

The deformed position of the sheet point (x, y, 0) (target frame, metres) is

    (x, y, 0) + (e(x, y), 0) + S (x - c, y - c) + (0, 0, z(x, y))

* **print error** e: an offset of every corner of the square lattice (the inner corners and
  the pattern's outer ones), i.i.d. normal with RMS length ``print_error_mm`` (each
  component sigma = print_error_mm / sqrt(2)), bilinear inside each square (so every edge
  stays straight between its two printed corners) and held at the nearest lattice value in
  the white border;
* **print stretch** S = s R(phi) diag(1, -1) R(phi)^T, the printer's anisotropic scale: the
  sheet is longer by the fraction s along the direction phi and shorter by s across it
  (a uniform scale is the same as a farther board, so no camera sees one), c the pattern's
  centre, phi = ``stretch_deg`` (degrees from target +x) or, without it, uniform from the
  seed;
* **bend** z = b q(u, v) / max|q| over the pattern's lattice, q = u^2 + k v^2 in axes (u, v)
  rotated by psi about c, k uniform in [-1, 1] and psi uniform (a bowl, a cylinder or a
  saddle), b = ``bend_mm`` (the sag at the pattern's farthest corner from c; + is away from
  the printed face); z(c) = 0.

The mesh has a vertex at every lattice point and ``SUBDIVISIONS`` cells per square edge
(a bend's chord error over a cell: b (1 / (2 n_sq SUBDIVISIONS))^2, under 1e-3 b on a 6x4
board), and the sheet's border; the inner corners are vertices, so the rendered corner is
the truth to float32 precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from omnisynth.render.targets.base import TargetError
from omnisynth.render.targets.checkerboard import Checkerboard

SUBDIVISIONS = 4
"""Cells per square edge in the mesh."""
MAX_PRINT_ERROR_MM = 5.0
MAX_PRINT_STRETCH = 0.05
MAX_BEND_MM = 100.0
FIELDS = ("print_error_mm", "print_stretch", "stretch_deg", "bend_mm", "seed")


@dataclass(frozen=True)
class Deformation:
    """One board's print error, stretch and bend (module docstring); lengths in mm."""

    print_error_mm: float = 0.0
    print_stretch: float = 0.0
    bend_mm: float = 0.0
    seed: int = 0
    stretch_deg: float | None = None  # the long axis from target +x; None: drawn (phi)

    @property
    def active(self) -> bool:
        """Whether the board differs from the ideal one at all."""
        return bool(self.print_error_mm or self.print_stretch or self.bend_mm)

    def record(self) -> dict[str, Any]:
        """dataset.json's ``deformation`` entry of a target (its fields)."""
        return {"print_error_mm": self.print_error_mm, "print_stretch": self.print_stretch,
                "bend_mm": self.bend_mm, "seed": self.seed,
                **({} if self.stretch_deg is None else {"stretch_deg": self.stretch_deg})}


def parse_deformation(raw: Any, where: str, board: Any) -> Deformation | None:
    """A target's ``deformation`` table -> :class:`Deformation`, None when absent; TargetError
    naming ``where.<field>`` and its range on bad input."""
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise TargetError(f"{where}: must be a table {{{', '.join(FIELDS)}}}, got "
                          f"{type(raw).__name__}")
    unknown = sorted(set(raw) - set(FIELDS))
    if unknown:
        raise TargetError(f"{where}: unknown field {unknown[0]!r}; allowed: "
                          f"{', '.join(FIELDS)}")
    if not isinstance(board, Checkerboard):
        raise TargetError(f"{where}: only checkerboards can be deformed, not "
                          f"{getattr(board, 'TYPE', '?')}")
    values = {}
    for name, hi in (("print_error_mm", MAX_PRINT_ERROR_MM),
                     ("print_stretch", MAX_PRINT_STRETCH), ("bend_mm", MAX_BEND_MM)):
        v = raw.get(name, 0.0)
        lo = 0.0 if name != "bend_mm" else -hi
        if isinstance(v, bool) or not isinstance(v, int | float) or not (
                math.isfinite(v) and lo <= v <= hi):
            raise TargetError(f"{where}.{name}: must be a number in [{lo:g}, {hi:g}], got "
                              f"{v!r}")
        values[name] = float(v)
    angle = raw.get("stretch_deg")
    if angle is not None and (isinstance(angle, bool) or not isinstance(angle, int | float)
                              or not (math.isfinite(angle) and -180 <= angle <= 180)):
        raise TargetError(f"{where}.stretch_deg: must be a number in [-180, 180], got "
                          f"{angle!r}")
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 63:
        raise TargetError(f"{where}.seed: must be an integer in [0, 2^63), got {seed!r}")
    return Deformation(**values, seed=seed,
                       stretch_deg=None if angle is None else float(angle))


@dataclass(frozen=True)
class Realisation:
    """The drawn deformation of one board: lattice offsets (rows + 2, cols + 2, 2) m of the
    square corners x_i = i sq, y_j = j sq (i = -1 .. cols, j = -1 .. rows), the stretch matrix
    S (2, 2), the bend's q (k, psi), its scale b / max|q| (1/m^2 ... m) and the centre c."""

    offsets: np.ndarray
    stretch: np.ndarray
    bend_k: float
    bend_psi: float
    bend_scale: float
    centre: np.ndarray
    square: float


def realise(board: Checkerboard, deformation: Deformation) -> Realisation:
    """Draw the deformation's random parts from its seed (the same seed, the same board)."""
    cols, rows = board.inner_corners
    sq = board.square_size
    rng = np.random.default_rng(np.random.SeedSequence([deformation.seed, 0xB0A2D]))
    sigma = deformation.print_error_mm * 1e-3 / math.sqrt(2.0)
    offsets = rng.normal(0.0, 1.0, size=(rows + 2, cols + 2, 2)) * sigma
    phi, k, psi = rng.uniform(0.0, math.pi), rng.uniform(-1.0, 1.0), rng.uniform(0.0, math.pi)
    if deformation.stretch_deg is not None:  # the printer's axes, where they are known
        phi = math.radians(deformation.stretch_deg)
    r = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    stretch = deformation.print_stretch * (r @ np.diag([1.0, -1.0]) @ r.T)
    centre = np.array([(cols - 1) * sq / 2, (rows - 1) * sq / 2])
    lattice = np.stack(np.meshgrid(np.arange(-1, cols + 1) * sq, np.arange(-1, rows + 1) * sq),
                       axis=-1).reshape(-1, 2)
    q = _bend_q(lattice, centre, k, psi)
    scale = deformation.bend_mm * 1e-3 / max(float(np.abs(q).max()), 1e-300)
    return Realisation(offsets, stretch, k, psi, scale, centre, sq)


def _bend_q(xy: np.ndarray, centre: np.ndarray, k: float, psi: float) -> np.ndarray:
    """q = u^2 + k v^2, (u, v) = R(-psi) (xy - c) (m^2)."""
    d = xy - centre
    u = math.cos(psi) * d[:, 0] + math.sin(psi) * d[:, 1]
    v = -math.sin(psi) * d[:, 0] + math.cos(psi) * d[:, 1]
    return u * u + k * v * v


def deform(real: Realisation, xy: np.ndarray) -> np.ndarray:
    """Deformed target-frame positions (M, 3) of ideal sheet points ``xy`` (M, 2), metres
    (module docstring: bilinear lattice offsets, clamped in the border; stretch; bend)."""
    xy = np.asarray(xy, dtype=np.float64)
    rows2, cols2 = real.offsets.shape[:2]
    gx = np.clip(xy[:, 0] / real.square + 1.0, 0.0, cols2 - 1.0)
    gy = np.clip(xy[:, 1] / real.square + 1.0, 0.0, rows2 - 1.0)
    i0 = np.minimum(np.floor(gx).astype(int), cols2 - 2)
    j0 = np.minimum(np.floor(gy).astype(int), rows2 - 2)
    fx, fy = (gx - i0)[:, None], (gy - j0)[:, None]
    o = real.offsets
    e = ((1 - fx) * (1 - fy) * o[j0, i0] + fx * (1 - fy) * o[j0, i0 + 1]
         + (1 - fx) * fy * o[j0 + 1, i0] + fx * fy * o[j0 + 1, i0 + 1])
    inplane = xy + e + (xy - real.centre) @ real.stretch.T
    z = real.bend_scale * _bend_q(xy, real.centre, real.bend_k, real.bend_psi)
    return np.concatenate([inplane, z[:, None]], axis=1)


def deformed_points(placed: Any) -> np.ndarray:
    """The target's corners (N, 3) in its frame where it is printed and bent: its
    ``object_points()`` where the placed target has no deformation."""
    obj = placed.board.object_points()
    deformation = getattr(placed, "deformation", None)
    if deformation is None or not deformation.active:
        return obj
    return deform(realise(placed.board, deformation), obj[:, :2])


def _grid_lines(lo: float, hi: float, first: float, last: float, sq: float) -> np.ndarray:
    """Mesh coordinates along one axis: the sheet's edges lo, hi and the lattice first..last
    (every square cut into SUBDIVISIONS)."""
    n = round((last - first) / sq) * SUBDIVISIONS
    inner = first + (last - first) * np.arange(n + 1) / n
    out = [lo] if lo < first - 1e-12 else []
    return np.array(out + inner.tolist() + ([hi] if hi > last + 1e-12 else []))


def board_mesh(placed: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices (V, 3) in the target frame, faces (F, 3), texture coordinates (V, 2)) of a
    deformed checkerboard: the ideal sheet's (u, v) = ((x - x0) / (x1 - x0), (y1 - y) /
    (y1 - y0)) (the rectangle's, :meth:`Checkerboard.local_to_target`: texel row 0 at y1),
    triangles wound so that their normal is the printed face's (target -z)."""
    board = placed.board
    real = realise(board, placed.deformation)
    cols, rows = board.inner_corners
    sq = board.square_size
    x0, x1, y0, y1 = board.bounds()
    xs = _grid_lines(x0, x1, -sq, cols * sq, sq)
    ys = _grid_lines(y0, y1, -sq, rows * sq, sq)
    gx, gy = np.meshgrid(xs, ys)
    xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
    vertices = deform(real, xy)
    uv = np.stack([(xy[:, 0] - x0) / (x1 - x0), (y1 - xy[:, 1]) / (y1 - y0)], axis=1)
    nx = len(xs)
    j, i = np.meshgrid(np.arange(len(ys) - 1), np.arange(nx - 1), indexing="ij")
    a = (j * nx + i).ravel()
    b, c, d = a + 1, a + nx + 1, a + nx
    # (a, b, c): +x then +y, normal +z in the target frame; reversed, towards -z
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([a, d, c], 1)])
    return vertices, faces.astype(np.uint32), uv


def mesh_shape(placed: Any, bsdf: dict) -> Any:
    """The deformed board as a Mitsuba mesh in the world (in memory, ``bsdf`` its
    material); needs a variant set."""
    import mitsuba as mi

    vertices, faces, uv = board_mesh(placed)
    world = vertices @ placed.T_world_target[:3, :3].T + placed.T_world_target[:3, 3]
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(f"target_{placed.board.id}", len(world), len(faces), props=props,
                   has_vertex_normals=False, has_vertex_texcoords=True)
    params = mi.traverse(mesh)
    for key, value in (("vertex_positions", world.astype(np.float32)),
                       ("faces", faces), ("vertex_texcoords", uv.astype(np.float32))):
        params[key] = type(params[key])(np.ascontiguousarray(value).ravel())
    params.update()
    return mesh


def deformation_record(placed: Any) -> dict[str, Any]:
    """The ``deformation`` entry of a target in dataset.json: its fields and the deformed
    corners (N, 3) m in the target frame (row k: corner id k; the frames' ``object_points``
    stay the ideal board, what a calibration is given); {} for an ideal board (its entry
    keeps its bytes)."""
    deformation = getattr(placed, "deformation", None)
    if deformation is None:
        return {}
    return {"deformation": {**deformation.record(),
                            "corner_points": deformed_points(placed).tolist()}}
