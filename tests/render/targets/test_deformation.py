"""A deformed checkerboard (render/targets/deformation.py): its statistics, its spec errors,
a render whose corners are where the deformed truth says and not where the flat board's are,
and a spec without deformation unchanged."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import PlacedTarget
from omnisynth.render.targets import Checkerboard
from omnisynth.render.targets.deformation import (
    Deformation,
    board_mesh,
    deform,
    deformed_points,
    realise,
)

BOARD = Checkerboard("b", inner_corners=(7, 5), square_size=0.04, border=0.02)


def placed(**fields) -> PlacedTarget:
    return PlacedTarget(BOARD, np.eye(4), Deformation(**fields) if fields else None)


def test_print_error_has_its_rms_and_a_seed_is_one_board():
    # over 200 seeds x 35 corners the RMS of the offset length estimates print_error_mm to
    # about 1 / sqrt(2 x 7000) = 0.85 % (chi-square with 14000 degrees of freedom); 3 %
    offsets = np.concatenate([deformed_points(placed(print_error_mm=0.5, seed=s))
                              - BOARD.object_points() for s in range(200)])
    assert np.all(offsets[:, 2] == 0)
    rms = np.sqrt(np.mean(np.sum(offsets[:, :2] ** 2, axis=1))) * 1e3
    assert rms == pytest.approx(0.5, rel=0.03)
    a, b = (deformed_points(placed(print_error_mm=0.5, seed=3)) for _ in range(2))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, deformed_points(placed(print_error_mm=0.5, seed=4)))
    assert deformed_points(placed()) is not None
    assert np.array_equal(deformed_points(placed()), BOARD.object_points())


def test_stretch_and_bend_have_their_amplitude():
    p = placed(print_stretch=0.01, seed=1)
    real = realise(BOARD, p.deformation)
    s = real.stretch
    # S = s R diag(1, -1) R^T: symmetric, trace 0, eigenvalues +-s
    assert np.allclose(s, s.T) and abs(np.trace(s)) < 1e-15
    assert np.allclose(sorted(np.linalg.eigvalsh(s)), [-0.01, 0.01])
    # a given axis: the long one along stretch_deg
    axis = realise(BOARD, Deformation(print_stretch=0.01, stretch_deg=30.0)).stretch
    along = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    assert np.allclose(axis @ along, 0.01 * along)
    bent = placed(bend_mm=3.0, seed=2)
    real = realise(BOARD, bent.deformation)
    cols, rows = BOARD.inner_corners
    lattice = np.stack(np.meshgrid(np.arange(-1, cols + 1) * 0.04,
                                   np.arange(-1, rows + 1) * 0.04), -1).reshape(-1, 2)
    z = deform(real, lattice)[:, 2]
    assert np.max(np.abs(z)) == pytest.approx(3e-3, rel=1e-12)
    assert np.allclose(deform(real, lattice)[:, :2], lattice, atol=0)  # no in-plane part
    assert deform(real, real.centre[None])[0, 2] == 0.0


def test_the_mesh_holds_every_inner_corner_as_a_vertex_with_its_texture_coordinate():
    p = placed(print_error_mm=1.0, bend_mm=2.0, print_stretch=0.005, seed=5)
    vertices, faces, uv = board_mesh(p)
    corners = deformed_points(p)
    x0, x1, y0, y1 = BOARD.bounds()
    for k, (x, y, _) in enumerate(BOARD.object_points()):
        hit = np.flatnonzero(np.all(np.isclose(uv, [(x - x0) / (x1 - x0),
                                                    (y1 - y) / (y1 - y0)], atol=1e-12), 1))
        assert len(hit) == 1 and np.allclose(vertices[hit[0]], corners[k], atol=1e-15)
    # every triangle's normal is the printed face's (target -z) on a gently bent board
    n = np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                 vertices[faces[:, 2]] - vertices[faces[:, 0]])
    assert np.all(n[:, 2] < 0)


@pytest.mark.parametrize("field, value, message", [
    ("print_error_mm", -1.0, "print_error_mm: must be a number in [0, 5]"),
    ("bend_mm", "x", "bend_mm: must be a number in [-100, 100]"),
    ("print_stretch", 0.5, "print_stretch: must be a number in [0, 0.05]"),
    ("seed", 1.5, "seed: must be an integer"),
    ("stretch_deg", 200, "stretch_deg: must be a number in [-180, 180]"),
    ("wobble", 1.0, "unknown field 'wobble'"),
])
def test_bad_deformation_fields_name_the_field(field, value, message):
    raw = spec_table()
    raw["targets"][0]["deformation"] = {field: value}
    with pytest.raises(SpecError, match=r"targets\[0\]\.deformation"):
        parse_spec(raw)
    try:
        parse_spec(raw)
    except SpecError as err:
        assert message in str(err) and "\n" not in str(err)


def test_only_a_checkerboard_is_deformed():
    raw = spec_table()
    raw["targets"][0] = {"id": "g", "type": "aprilgrid", "tag_cols": 4, "tag_rows": 3,
                         "tag_size": 0.04, "tag_spacing": 0.3,
                         "deformation": {"bend_mm": 1.0}}
    raw["views"]["frames"][0]["target"] = [0.0, 0.0, 0.0]
    with pytest.raises(SpecError, match=r"targets\[0\]\.deformation: only checkerboards"):
        parse_spec(raw)


def spec_table(deformation: dict | None = None) -> dict:
    """A one-view spec: the board 0.3 m in front of a 320x240 unified camera."""
    target = {"id": "b", "inner_corners": [7, 5], "square_size": 0.04, "border": 0.02,
              "position": [0.0, 0.0, 0.0]}
    if deformation is not None:
        target["deformation"] = deformation
    return {"name": "deformed", "seed": 1,
            "camera": {"width": 320, "height": 240, "fu": 260.0, "fv": 260.0, "u0": 160.0,
                       "v0": 120.0, "xi": 0.6},
            "render": {"spp": 32, "variant": "llvm_ad_rgb", "max_depth": 2},
            "response": {"exposure": 1.0, "curve": "linear"},
            "scene": {"environment": 1.0},
            "targets": [target],
            "views": {"mode": "list", "frames": [
                {"origin": [0.12, 0.08, -0.3], "target": [0.12, 0.08, 0.0],
                 "up": [0.0, -1.0, 0.0]}]}}


DEFORMED = {"print_error_mm": 3.0, "print_stretch": 0.01, "bend_mm": 8.0, "seed": 11}
"""Large enough that the flat board's corners lie pixels away (0.3 m at 260 px a radian: a
3 mm offset is about 2.6 px; the 8 mm bend moves corners off the axis by up to about 2 px)."""
DETECTED_TOL_PX = 0.3
"""OpenCV's cornerSubPix (after a 1 px Gaussian against the render's noise) on this 32-spp
render: at most 0.20 px from the deformed truth (median 0.06; on a flat board the same
detector is within about 0.1 px). Each corner's four edges meet at angles the print offsets
change, which biases the refinement a little; 0.3 px leaves a third as margin."""
FLAT_MISS_PX = 1.0
"""The median distance to the flat board's corners must exceed this (measured 1.8 px)."""


def detected(image_path) -> np.ndarray:
    gray = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    gray = cv2.GaussianBlur(gray, (0, 0), 1.0)  # the render's Monte Carlo noise at 8 spp
    found, corners = cv2.findChessboardCorners(gray, (7, 5))
    assert found
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
    return corners.reshape(-1, 2)


def test_a_deformed_board_renders_where_its_truth_says(tmp_path, mitsuba_llvm):
    from omnisynth.render.cameras import UnifiedCamera
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.exr import read_exr
    from omnisynth.validate.dataset.verify import verify_dataset

    spec = parse_spec(spec_table(DEFORMED))
    write_dataset(spec, tmp_path)
    assert verify_dataset(tmp_path) == []  # verify re-derives the deformed truth
    record = json.loads((tmp_path / "dataset.json").read_text())
    entry = record["targets"][0]["deformation"]
    assert {k: entry[k] for k in DEFORMED} == DEFORMED
    frame = record["frames"][0]["targets"][0]
    truth = np.array(frame["corners_px"], float)
    assert np.array_equal(np.array(frame["object_points"]), BOARD.object_points())
    cam = UnifiedCamera.from_dict(spec.camera.to_dict())
    t_cam_target = np.array(frame["T_cam_target"])
    flat = cam.project(BOARD.object_points() @ t_cam_target[:3, :3].T + t_cam_target[:3, 3])[0]
    found = detected(tmp_path / record["frames"][0]["image"])
    if np.linalg.norm(found[0] - truth[0]) > np.linalg.norm(found[0] - truth[-1]):
        found = found[::-1]  # the board's half-turn symmetry: two orders
    to_truth = np.linalg.norm(found - truth, axis=1)
    to_flat = np.linalg.norm(found - flat, axis=1)
    assert to_truth.max() < DETECTED_TOL_PX, to_truth
    assert np.median(to_flat) > FLAT_MISS_PX, to_flat
    # the EXR's world positions lie on the bent surface: their target-frame z is the bend
    # at their (x, y) (to the float32 mesh, 1e-6 m, plus the slope times the in-plane print
    # offset: 8 mm over 0.1 m x 3 mm, about 2e-4 m; and the flat mesh cells' chord, 2e-5 m)
    layers = read_exr(tmp_path / record["frames"][0]["exr"])
    hit = layers["distance"] > 0
    world = np.stack([layers[f"position.{a}"][hit] for a in "XYZ"], 1)
    local = world @ spec.targets[0].T_world_target[:3, :3] - \
        spec.targets[0].T_world_target[:3, :3].T @ spec.targets[0].T_world_target[:3, 3]
    inside = (np.abs(local[:, 0] - 0.12) < 0.12) & (np.abs(local[:, 1] - 0.08) < 0.08)
    bend = deform(realise(BOARD, spec.targets[0].deformation), local[inside, :2])[:, 2]
    assert np.abs(local[inside, 2]).max() > 4e-3  # the board is bent by millimetres
    assert np.abs(local[inside, 2] - bend).max() < 4e-4


def test_no_deformation_keeps_the_rectangle_the_record_and_the_key():
    from omnisynth.render.dataset_format import run_key
    from omnisynth.render.scene import build_frames, target_shape

    plain = parse_spec(spec_table())
    assert plain.targets[0].deformation is None
    assert target_shape(plain.targets[0])["type"] == "rectangle"
    frames = build_frames(plain)
    # the truth of a board without deformation: its object points projected as before
    t = frames[0].targets[0]
    pts = BOARD.object_points() @ t.T_cam_target[:3, :3].T + t.T_cam_target[:3, 3]
    assert np.array_equal(t.corners_px, plain.camera.project(pts)[0])
    from omnisynth.render.targets.deformation import deformation_record
    assert deformation_record(plain.targets[0]) == {}
    # the run key hashes the spec as written: the same key as a spec that never knew the
    # field, different once the table is there
    versions = {"v": "1"}
    assert run_key(plain, versions) == run_key(parse_spec(spec_table()), versions)
    assert run_key(plain, versions) != run_key(parse_spec(spec_table(DEFORMED)), versions)
