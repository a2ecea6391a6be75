"""The omnidir plugin against independent references: the model's own projection of the
rendered hit points, Mitsuba's perspective sensor at xi = 0, the printed pattern."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from omnisynth.core.geometry import invert, transform_points
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.exr import read_exr
from omnisynth.render.poses import mitsuba_to_world
from omnisynth.render.scene import (
    build_frames,
    centre_sampler,
    film_dict,
    omnidir_sensor_dict,
    scene_dict,
)
from tests.conftest import with_render

# Float32 hit positions carry a relative error of ~1e-7 (1e-7 rad of angle, 1e-4 px at
# f = 870 px): the bounds of the issue (0.01 px mean, 0.05 px max) leave a wide margin that any
# pixel-convention or frame error (0.5 px or more) would still break.
MEAN_PX, MAX_PX = 0.01, 0.05


def _position_errors(dataset, frame):
    camera = UnifiedCamera.from_dict(dataset["camera"]["parameters"])
    layers = read_exr(dataset["_root"] / frame["exr"])
    hit = (layers["distance"] > 0) & (layers["valid"] > 0)
    world = np.stack([layers[f"position.{a}"] for a in "XYZ"], axis=-1)[hit]
    cam_pts = transform_points(np.array(frame["T_cam_world"]), world.astype(np.float64))
    uv, ok = camera.project(cam_pts)
    centres = camera.pixel_grid()[hit]
    err = np.linalg.norm(uv - centres, axis=1)
    theta = np.degrees(np.arccos(np.clip(cam_pts[:, 2] / np.linalg.norm(cam_pts, axis=1), -1, 1)))
    return err, ok, theta, layers, hit, cam_pts


def _load(root):
    data = json.loads((root / "dataset.json").read_text())
    data["_root"] = root
    return data


def assert_hits_reproject(data, frame, beyond_90: int) -> None:
    """A frame's hit points project back to their pixel centres within MEAN_PX / MAX_PX,
    rays behind the image plane included (more than ``beyond_90`` of them past 90 degrees),
    and a closed scene's hits fill the valid image circle."""
    err, ok, theta, layers, hit, _ = _position_errors(data, frame)
    assert ok.all()
    assert hit.sum() == (layers["valid"] > 0).sum()
    assert err.mean() < MEAN_PX and err.max() < MAX_PX
    assert (theta > 90).sum() > beyond_90
    assert err[theta > 90].max() < MAX_PX


def test_rendered_hit_points_project_to_their_pixel_centres(room_dataset):
    data = _load(room_dataset)
    for frame in data["frames"]:
        assert_hits_reproject(data, frame, beyond_90=5000)  # the closed room


def test_geometry_layers_agree_with_each_other(room_dataset, room_spec):
    data = _load(room_dataset)
    frame = data["frames"][0]
    _, _, _, layers, hit, cam_pts = _position_errors(data, frame)
    distance = layers["distance"][hit]
    assert np.abs(np.linalg.norm(cam_pts, axis=1) - distance).max() < 1e-4 * distance.max()
    normals = np.stack([layers[f"normal.{a}"] for a in "XYZ"], axis=-1)[hit]
    world = np.stack([layers[f"position.{a}"] for a in "XYZ"], axis=-1)[hit]
    assert np.abs(np.linalg.norm(normals, axis=1) - 1).max() < 1e-5
    # the spherical light: normal = (p - c) / r; the walls and the board: a coordinate axis
    light = room_spec.scene.lights[0]
    offset = world - np.array(light.position)
    on_light = np.linalg.norm(offset, axis=1) < light.radius * 1.001
    assert 100 < on_light.sum() < 0.05 * len(world)
    assert np.abs(normals[on_light] - offset[on_light] / light.radius).max() < 1e-3
    assert np.abs(np.abs(normals[~on_light]).max(axis=1) - 1).max() < 1e-5


def test_pixels_outside_the_image_circle_are_black_and_hit_nothing(room_dataset):
    data = _load(room_dataset)
    camera = UnifiedCamera.from_dict(data["camera"]["parameters"])
    layers = read_exr(room_dataset / data["frames"][0]["exr"])
    model_valid = camera.unproject(camera.pixel_grid())[1]
    assert np.array_equal(layers["valid"] > 0, model_valid)
    outside = ~model_valid
    assert outside.sum() > 10000
    for name in ("distance", "position.X", "normal.Z"):  # sampled at the pixel centre
        assert np.all(layers[name][outside] == 0), name
    # radiance integrates the pixel's footprint: zero where all four pixel corners are outside
    grid = camera.pixel_grid()
    footprint_outside = np.ones(model_valid.shape, bool)
    for du in (-0.5, 0.5):
        for dv in (-0.5, 0.5):
            footprint_outside &= ~camera.unproject(grid + np.array([du, dv]))[1]
    assert footprint_outside.sum() > 0.9 * outside.sum()
    for name in ("R", "G", "B"):
        assert np.all(layers[name][footprint_outside] == 0), name
        assert np.all(layers[name][model_valid] >= 0), name


def test_xi_zero_equals_mitsuba_perspective(mitsuba_llvm, room_spec):
    mi = mitsuba_llvm
    width, height, fov = 320, 240, 90.0
    f = width / (2 * math.tan(math.radians(fov) / 2))
    pinhole = UnifiedCamera(width=width, height=height, fu=f, fv=f, u0=width / 2 - 0.5,
                            v0=height / 2 - 0.5, xi=0.0)
    spec = with_render(room_spec, spp=16)
    scene = mi.load_dict(scene_dict(spec))
    t_world_cam = build_frames(spec)[1].T_world_cam
    sampler = {"type": "independent", "sample_count": 16}
    ours = mi.load_dict(omnidir_sensor_dict(pinhole, t_world_cam, sampler))
    theirs = mi.load_dict({
        "type": "perspective", "fov": fov, "fov_axis": "x", "film": film_dict(pinhole),
        "to_world": mi.ScalarTransform4f(mitsuba_to_world(t_world_cam).tolist()),
        "sampler": sampler})
    a = np.array(mi.render(scene, sensor=ours, seed=7))
    b = np.array(mi.render(scene, sensor=theirs, seed=7))
    assert np.abs(a - b).mean() < 1e-3 * b.mean()
    # and a different seed is really different (the comparison can fail)
    c = np.array(mi.render(scene, sensor=theirs, seed=8))
    assert np.abs(c - b).mean() > 1e-2 * b.mean()


def _geometry(mi, scene, sensor):
    integrator = mi.load_dict({"type": "aov", "aovs": "pp:position"})
    return np.array(mi.render(scene, sensor=sensor, integrator=integrator))


def test_crop_window_renders_the_same_rays(mitsuba_llvm, room_spec):
    mi = mitsuba_llvm
    camera = room_spec.camera.scaled(160, 120)
    scene = mi.load_dict(scene_dict(room_spec))
    t_world_cam = build_frames(room_spec)[0].T_world_cam
    full = _geometry(mi, scene, mi.load_dict(omnidir_sensor_dict(camera, t_world_cam,
                                                                 centre_sampler())))
    cropped_dict = omnidir_sensor_dict(camera, t_world_cam, centre_sampler())
    cropped_dict["film"].update({"crop_offset_x": 37, "crop_offset_y": 21, "crop_width": 50,
                                 "crop_height": 40})
    crop = _geometry(mi, scene, mi.load_dict(cropped_dict))
    assert crop.shape[:2] == (40, 50)
    assert np.abs(crop - full[21:61, 37:87]).max() < 1e-5


def test_intrinsics_change_through_traverse(mitsuba_llvm, room_spec):
    mi = mitsuba_llvm
    camera = room_spec.camera.scaled(160, 120)
    scene = mi.load_dict(scene_dict(room_spec))
    frame = build_frames(room_spec)[0]
    sensor = mi.load_dict(omnidir_sensor_dict(camera, frame.T_world_cam, centre_sampler()))
    params = mi.traverse(sensor)
    params["xi"] = 1.5
    params["u0"] = 70.0
    params.update()
    changed = camera.with_params({"xi": 1.5, "u0": 70.0})
    pos = _geometry(mi, scene, sensor).reshape(-1, 3)
    hit = np.abs(pos).sum(axis=1) > 0
    uv, ok = changed.project(transform_points(invert(frame.T_world_cam), pos[hit]))
    assert ok.all()
    assert np.linalg.norm(uv - changed.pixel_grid().reshape(-1, 2)[hit], axis=1).max() < MAX_PX


def test_printed_squares_are_where_the_model_puts_them(mitsuba_llvm, calib_spec):
    """Square centres of the board project onto dark or light pixels as printed."""
    from omnisynth.render.frame_renderer import FrameRenderer

    spec = with_render(calib_spec, spp=8)
    renderer = FrameRenderer(spec)
    for frame in build_frames(spec)[:3]:
        layers = renderer.render(frame)
        gray = (layers["R"] + layers["G"] + layers["B"]) / 3
        board = spec.targets[0].board
        cols, rows = board.inner_corners
        ii, jj = np.meshgrid(np.arange(-1, cols), np.arange(-1, rows))
        centres = np.stack([(ii.ravel() + 0.5) * board.square_size,
                            (jj.ravel() + 0.5) * board.square_size, np.zeros(ii.size)], axis=1)
        uv, ok = spec.camera.project(transform_points(frame.targets[0].T_cam_target, centres))
        values = gray[np.round(uv[:, 1]).astype(int), np.round(uv[:, 0]).astype(int)]
        dark = board.albedo_at(centres[:, 0], centres[:, 1]) < 0.5
        assert values[dark].max() < 0.3 * values[~dark].min()


def test_scalar_variant_renders_the_same_rays(room_spec):
    import mitsuba as mi

    from omnisynth import render

    camera = room_spec.camera.scaled(32, 24)
    frame = build_frames(room_spec)[0]
    results = []
    for variant in ("scalar_rgb", "llvm_ad_rgb"):
        mi.set_variant(variant)
        render.register()
        scene = mi.load_dict(scene_dict(room_spec))
        sensor = mi.load_dict(omnidir_sensor_dict(camera, frame.T_world_cam, centre_sampler()))
        results.append(_geometry(mi, scene, sensor))
    assert np.abs(results[0] - results[1]).max() < 1e-4


def test_missing_parameter_is_a_clear_error(mitsuba_llvm):
    with pytest.raises(Exception, match="missing parameter.*xi"):
        mitsuba_llvm.load_dict({"type": "omnidir", "fu": 100.0, "fv": 100.0})


DISTORTED_SKEWED = UnifiedCamera(width=640, height=480, fu=870.6, fv=868.34, s=1.5, u0=327.37,
                                 v0=231.87, xi=2.916, k1=-0.08, k2=0.02, p1=0.002, p2=-0.0015)


def test_sensor_zero_weight_pixels_are_the_exr_valid_layer(tmp_path, mitsuba_llvm, room_spec):
    """One validity rule: the sensor lifts with the function the numpy side uses, so its
    zero-weight pixels (black under a constant unit sky, sampled at the pixel centres) are
    exactly the pixels the dataset's EXR marks invalid, for a camera with skew and all four
    distortion terms whose image circle crosses the image."""
    import dataclasses

    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.exr import read_exr

    mi = mitsuba_llvm
    spec = dataclasses.replace(with_render(room_spec, spp=1), camera=DISTORTED_SKEWED)
    data = write_dataset(spec, tmp_path, frame_limit=1)
    valid_layer = read_exr(tmp_path / data["frames"][0]["exr"])["valid"] > 0

    sky = mi.load_dict({"type": "scene", "sky": {"type": "constant", "radiance": 1.0},
                        "integrator": {"type": "path", "max_depth": 2}})
    sensor = mi.load_dict(omnidir_sensor_dict(DISTORTED_SKEWED, np.eye(4), centre_sampler()))
    seen = np.array(mi.render(sky, sensor=sensor))[..., 0]
    assert set(np.unique(seen)) <= {0.0, 1.0}  # weight 0 or 1, nothing in between
    weighted = seen > 0
    # the edge runs through the image: many pixels on both sides of it
    assert 20000 < (~valid_layer).sum() < 0.5 * valid_layer.size
    # and the distortion moves the edge: without it, hundreds of pixels would change side
    plain = DISTORTED_SKEWED.with_params({"k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0})
    assert (plain.unproject(plain.pixel_grid())[1] != valid_layer).sum() > 500
    assert np.array_equal(weighted, valid_layer), (
        f"{int((weighted != valid_layer).sum())} pixels disagree")
