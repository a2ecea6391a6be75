"""render/occlusion.py: the shadow-ray test, and the truth it gives checked against the
rendered ``position`` / ``distance`` layers of the furnished default calibration scene."""

from __future__ import annotations

import numpy as np
import pytest

from omnisynth.core.geometry import transform_points
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.geometry_pass import geometry_layers
from omnisynth.render.occlusion import SEGMENT_MARGIN, blocked_segments
from omnisynth.render.overrides import Overrides, apply_overrides
from omnisynth.render.scene import build_frames, centre_sampler, omnidir_sensor_dict
from omnisynth.render.spec import load_spec
from tests.conftest import SCENES


def _wall_and_cube() -> dict:
    """A 2 x 2 m rectangle at z = 1 (the 'board') and a 0.2 m cube centred at (0.5, 0, 0.5)."""
    import mitsuba as mi

    cube = mi.ScalarTransform4f().translate([0.5, 0.0, 0.5]).scale(0.1)
    return {"type": "scene", "board": {"type": "rectangle",
                                       "to_world": mi.ScalarTransform4f().translate([0, 0, 1])},
            "cube": {"type": "cube", "to_world": cube}}


def test_a_segment_is_blocked_only_by_what_lies_before_its_end(mitsuba_llvm):
    origins = np.zeros((4, 3))
    ends = np.array([[1.0, 0.0, 1.0],   # through the cube's centre: blocked
                     [-0.5, 0.0, 1.0],  # ends on the rectangle, nothing before: free
                     [0.5, 0.0, 0.5],   # ends inside the cube, its face 0.1 m before: blocked
                     [0.0, 0.0, 0.0]])  # no length: free
    assert blocked_segments(_wall_and_cube, origins, ends).tolist() == [True, False, True, False]
    # the end point on the surface itself is not a hit: the margin leaves the board out, and
    # a segment stopping 10 margins short of the cube's face is free, 10 margins past it not
    face = np.array([[0.4, 0.0, 0.4]]) / np.sqrt(2) * np.sqrt(2)
    short = face * (1 - 10 * SEGMENT_MARGIN)
    past = face * (1 + 10 * SEGMENT_MARGIN)
    assert not blocked_segments(_wall_and_cube, np.zeros((1, 3)), short)[0]
    assert blocked_segments(_wall_and_cube, np.zeros((1, 3)), past)[0]
    assert mitsuba_llvm.variant() == "llvm_ad_rgb"  # the caller's variant is restored


@pytest.fixture(scope="module")
def occluded_frames():
    """The default calibration spec at 320 x 240, its frames with hidden corners."""
    spec = apply_overrides(load_spec(SCENES / "orifl190_calib.toml"),
                           Overrides(resolution=(320, 240)))
    frames = build_frames(spec)
    return spec, frames


def test_the_default_calibration_scene_hides_corners_in_some_views(occluded_frames):
    _, frames = occluded_frames
    hidden = [int(f.targets[0].corners_hidden.sum()) for f in frames]
    # some views lose corners to the easel, most keep them all (a calibration set)
    assert 1 <= sum(h > 0 for h in hidden) <= len(frames) // 4, hidden
    for f in frames:
        t = f.targets[0]
        assert not (t.corners_hidden & t.corners_valid).any()  # hidden corners are not seen


def _sees_board(spec, frame, layers, pixels: np.ndarray) -> np.ndarray:
    """(M,) +1 where the ray through each pixel centre (M, 2) hits the board's plane where the
    position layer says (to float32 on metres: 1e-4 m), -1 where the layer's hit is nearer
    than that plane by more than 1 mm (something in front), 0 otherwise."""
    placed = spec.targets[0]
    rays, _ = spec.camera.unproject(pixels.astype(float))
    rays_world = rays @ frame.T_world_cam[:3, :3].T
    centre = frame.T_world_cam[:3, 3]
    normal, point = placed.T_world_target[:3, 2], placed.T_world_target[:3, 3]
    depth = ((point - centre) @ normal) / (rays_world @ normal)
    on_plane = centre + depth[:, None] * rays_world
    u, v = pixels[:, 0], pixels[:, 1]
    hit = np.stack([layers[f"position.{a}"][v, u] for a in "XYZ"], axis=-1).astype(float)
    board = np.linalg.norm(hit - on_plane, axis=1) < 1e-4
    nearer = (layers["distance"][v, u] > 0) & (layers["distance"][v, u] < depth - 1e-3)
    return np.where(board, 1, np.where(nearer, -1, 0))


def test_the_truth_agrees_with_the_rendered_position_layer(occluded_frames, mitsuba_llvm):
    """A seen corner's nearest pixel centre sees the board, a hidden corner's sees something
    nearer. The corner's ray and that pixel's differ by up to 0.71 px, so a corner within a
    pixel of an occluder's edge may disagree with its pixel: such a corner must have both kinds
    of pixel among its 3 x 3 neighbours (the edge is there), and be rare."""
    spec, frames = occluded_frames
    renderer = FrameRenderer(spec)
    placed = spec.targets[0]
    counts = {"seen": 0, "hidden": 0, "at an edge": 0}
    offsets = np.array([(du, dv) for dv in (-1, 0, 1) for du in (-1, 0, 1)])
    for frame in [f for f in frames if f.targets[0].corners_hidden.any()]:
        sensor = mitsuba_llvm.load_dict(omnidir_sensor_dict(spec.camera, frame.T_world_cam,
                                                            centre_sampler()))
        layers = geometry_layers(mitsuba_llvm, renderer.scene, sensor)
        truth = frame.targets[0]
        for k in np.flatnonzero(truth.corners_valid | truth.corners_hidden):
            pixel = np.round(truth.corners_px[k]).astype(int)
            around = _sees_board(spec, frame, layers, pixel + offsets)
            expected = 1 if truth.corners_valid[k] else -1
            counts["seen" if expected == 1 else "hidden"] += 1
            if around[4] != expected:
                assert 1 in around and -1 in around, (frame.id, k, around)
                counts["at an edge"] += 1
        corners = transform_points(placed.T_world_target, truth.object_points)
        seen = _sees_board(spec, frame, layers, np.round(
            truth.corners_px[truth.corners_valid]).astype(int))
        assert (seen == 1).mean() > 0.9 and len(corners) == len(truth.corners_valid)
    assert counts["seen"] > 50 and counts["hidden"] >= 8, counts
    assert counts["at an edge"] <= counts["hidden"] // 4, counts


def test_the_closed_forms_decide_as_mitsubas_ray_test(mitsuba_llvm):
    """Sphere lights and a box room's walls are tested without Mitsuba: on 4000 random
    segments (inside and outside the box, through and past the spheres, some ending inside a
    sphere) the closed forms and Mitsuba's ray test of the same shapes agree on every one
    that is not within 1e-5 m of a tangent or a surface (float32's reach at these sizes)."""
    from omnisynth.render.occlusion import blocked_by_box_walls, blocked_by_spheres

    mi = mitsuba_llvm
    rng = np.random.default_rng(5)
    centres = np.array([[0.3, -0.2, 0.4], [-0.6, 0.5, -0.1]])
    radii = np.array([0.25, 0.4])
    box_centre, box_size = np.array([0.1, 0.0, 0.2]), np.array([3.0, 2.0, 2.5])
    origins = rng.uniform(-2.2, 2.2, (4000, 3))
    ends = rng.uniform(-2.2, 2.2, (4000, 3))
    ends[:200] = centres[0] + rng.normal(0, 0.1, (200, 3))  # some end inside a sphere

    def shapes() -> dict:
        scene = {"type": "scene", "room": {"type": "cube", "to_world": mi.ScalarTransform4f()
                                           .translate(box_centre.tolist())
                                           .scale((box_size / 2).tolist())}}
        for k, (c, r) in enumerate(zip(centres, radii, strict=True)):
            scene[f"s{k}"] = {"type": "sphere", "center": c.tolist(), "radius": float(r)}
        return scene

    mitsuba = blocked_segments(shapes, origins, ends)
    closed = (blocked_by_spheres(origins, ends, centres, radii)
              | blocked_by_box_walls(origins, ends, box_centre, box_size))
    # segments whose decision float32 cannot make: a near-tangent or an end on a surface
    unit = (ends - origins) / np.linalg.norm(ends - origins, axis=1)[:, None]
    t_max = np.linalg.norm(ends - origins, axis=1) * (1 - SEGMENT_MARGIN)
    edge = np.zeros(len(origins), bool)
    for c, r in zip(centres, radii, strict=True):
        rel = origins - c
        b = np.einsum("ij,ij->i", unit, rel)
        closest = np.sqrt(np.maximum(np.einsum("ij,ij->i", rel, rel) - b * b, 0))
        edge |= np.abs(closest - r) < 1e-5
        for p in (origins, origins + unit * t_max[:, None]):
            edge |= np.abs(np.linalg.norm(p - c, axis=1) - r) < 1e-5
    for p in (origins, origins + unit * t_max[:, None]):
        edge |= np.any(np.abs(np.abs(p - box_centre) - box_size / 2) < 1e-5, axis=1)
    assert mitsuba[~edge].tolist() == closed[~edge].tolist()
    assert 0.2 < closed.mean() < 0.95 and edge.sum() < 10  # both answers occur; few edge cases
