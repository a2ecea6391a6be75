"""The omnidir plugin against independent references: the model's own projection of the
rendered hit points, Mitsuba's perspective sensor at xi = 0, the printed pattern."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

from omnisynth.core.geometry import invert, rigid, rotation_about, transform_points
from omnisynth.render.cameras import (
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    PinholeRadtan8Camera,
    UcmCamera,
    UnifiedCamera,
)
from omnisynth.render.cameras.scaling import scaled
from omnisynth.render.exr import read_exr
from omnisynth.render.poses import mitsuba_to_world
from omnisynth.render.scene import (
    build_frames,
    centre_sampler,
    film_dict,
    omnidir_sensor_dict,
    scene_dict,
)
from omnisynth.render.sensor import camera_from_properties, plugin_properties
from tests.conftest import with_render
from tests.render.cameras.test_cameras import CASES as CAMERA_CASES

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


# ---------------------------------------------------------------------------------------------
# Every model of the registry through the plugin (issue 22): the hits of its rays against
# projections written here from the papers and OpenCV, its zero-weight pixels against numpy
# ---------------------------------------------------------------------------------------------


def ucm_reference(cam, points):
    """UCM in basalt's alpha form (Usenko, Demmel, Cremers 2018, eq. 9-10):
    u = fx x / (alpha |X| + (1 - alpha) z) + cx."""
    x, y, z = points.T
    m = cam.alpha * np.linalg.norm(points, axis=1) + (1.0 - cam.alpha) * z
    return np.stack([cam.fx * x / m + cam.cx, cam.fy * y / m + cam.cy], axis=1)


def eucm_reference(cam, points):
    """EUCM (Khomenko, Mesquita, Borges, Meinhardt 2016, eq. 2-3): d = sqrt(beta (x^2 + y^2)
    + z^2), u = fx x / (alpha d + (1 - alpha) z) + cx."""
    x, y, z = points.T
    d = np.sqrt(cam.beta * (x * x + y * y) + z * z)
    m = cam.alpha * d + (1.0 - cam.alpha) * z
    return np.stack([cam.fx * x / m + cam.cx, cam.fy * y / m + cam.cy], axis=1)


def ds_reference(cam, points):
    """Double sphere (Usenko, Demmel, Cremers 2018, eq. 40-43): d1 = |X|, d2 = |(x, y, xi d1 +
    z)|, u = fx x / (alpha d2 + (1 - alpha) (xi d1 + z)) + cx."""
    x, y, z = points.T
    shifted = cam.xi * np.linalg.norm(points, axis=1) + z
    d2 = np.sqrt(x * x + y * y + shifted * shifted)
    m = cam.alpha * d2 + (1.0 - cam.alpha) * shifted
    return np.stack([cam.fx * x / m + cam.cx, cam.fy * y / m + cam.cy], axis=1)


def kb4_reference(cam, points):
    """Kannala and Brandt (2006), equidistant polynomial with 4 terms: theta = atan2(r, z) (also
    beyond 90 degrees), theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8),
    u = fx theta_d x / r + cx. Checked against cv2.fisheye where that applies (z > 0)."""
    x, y, z = points.T
    r = np.hypot(x, y)
    theta = np.arctan2(r, z)
    theta_d = theta * (1 + cam.k1 * theta**2 + cam.k2 * theta**4 + cam.k3 * theta**6
                       + cam.k4 * theta**8)
    uv = np.stack([cam.fx * theta_d * x / r + cam.cx, cam.fy * theta_d * y / r + cam.cy], axis=1)
    front = z > 0
    K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
    D = np.array([cam.k1, cam.k2, cam.k3, cam.k4])
    cv, _ = cv2.fisheye.projectPoints(points[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                      K, D)
    assert np.abs(cv.reshape(-1, 2) - uv[front]).max() < 1e-6  # float64, the same formula
    return uv


def radtan8_reference(cam, points):
    """OpenCV's rational model: cv2.projectPoints with D = k1 k2 p1 p2 k3 k4 k5 k6."""
    K = np.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
    D = np.array([cam.k1, cam.k2, cam.p1, cam.p2, cam.k3, cam.k4, cam.k5, cam.k6])
    assert (points[:, 2] > 0).all()  # its valid region ends before 90 degrees
    uv, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    return uv.reshape(-1, 2)


MODEL_W, MODEL_H = 160, 120
_PP = (MODEL_W / 2 - 0.5 + 0.7, MODEL_H / 2 - 0.5 - 0.4)
MODEL_CASES = {
    # name: (camera, reference projection, least rays past 90 degrees (None: none there),
    #        least invalid pixels in the image: where its valid region's edge crosses it)
    "ucm": (UcmCamera(MODEL_W, MODEL_H, 46.0, 45.8, *_PP, alpha=0.64), ucm_reference, 3000, 500),
    "eucm": (EucmCamera(MODEL_W, MODEL_H, 50.5, 50.2, *_PP, alpha=0.62, beta=1.15),
             eucm_reference, 2500, 50),
    "ds": (DoubleSphereCamera(MODEL_W, MODEL_H, 42.0, 41.8, *_PP, xi=-0.18, alpha=0.6),
           ds_reference, 2000, 100),
    # kb4 up to its fold at 108 degrees, and a lens that keeps increasing to 176 degrees
    "kb4-turnover": (KannalaBrandtCamera(MODEL_W, MODEL_H, 52.0, 51.8, *_PP, -0.013, -0.006,
                                         0.004, -0.0012), kb4_reference, 1500, 1000),
    "kb4-wide": (KannalaBrandtCamera(MODEL_W, MODEL_H, 30.0, 29.9, *_PP, 0.0083, 0.0012,
                                     -0.0004, 0.00003), kb4_reference, 10000, 0),
    # radial-tangential (k3 .. k6 = 0) whose fold at 45 degrees crosses the image, and mrcal's
    # OPENCV8 lens with all eight terms
    "radtan-fold": (PinholeRadtan8Camera(MODEL_W, MODEL_H, 92.0, 91.7, *_PP, k1=-0.35, k2=0.02),
                    radtan8_reference, None, 5000),
    "radtan8-rational": (PinholeRadtan8Camera(MODEL_W, MODEL_H, 62.0, 61.9, *_PP, 0.4791613797,
                                              0.0266824914, 2e-4, -1.5e-4, 8.959722542e-05,
                                              0.7666912469, 0.09633561231, 0.001407513313),
                         radtan8_reference, None, 0),
}
T_WORLD_MODEL_CAM = rigid(rotation_about(np.array([0.3, 1.0, 0.2]) / math.hypot(0.3, 1.0, 0.2),
                                         0.7), np.array([0.4, -0.3, 0.6]))
"""The camera inside the box, turned and moved off its centre (frame errors show)."""


def _box(mi):
    """A closed box, 10 x 8 x 12 m, around the origin: every valid ray hits it."""
    return mi.load_dict({"type": "scene", "box": {
        "type": "cube", "to_world": mi.ScalarTransform4f().scale([5.0, 4.0, 6.0])}})


def _pixel_centre_weights(mi, sensor):
    """The sensor's sample weight at each pixel centre (H, W) (the film sample of
    render/geometry_pass.py: (pixel + 0.5) / size)."""
    import drjit as dr

    width, height = (int(n) for n in sensor.film().size())
    index = dr.arange(mi.UInt32, width * height)
    row = index // width
    column = index - row * width
    sample = (mi.Point2f(mi.Float(column), mi.Float(row)) + 0.5) / mi.ScalarVector2f(width,
                                                                                     height)
    _, weight = sensor.sample_ray(0.0, 0.5, sample, mi.Point2f(0.5))
    return np.array(weight[0]).reshape(height, width)


EDGE_CLEARANCE_PX = 1e-4
"""float32 rounding moves a valid region's edge by ~1e-5 px (1e-7 of the pixel's radius), so a
pixel centre that close to the edge may lift validly in one precision only; the cameras here
have none within EDGE_CLEARANCE_PX (checked), and there the masks must agree exactly."""


def assert_edge_clear_of_pixel_centres(camera):
    """numpy's mask is the same with every pixel centre moved by EDGE_CLEARANCE_PX along
    either axis (or both), so no centre lies within float32 rounding of the edge."""
    grid = camera.pixel_grid()
    valid = camera.unproject(grid)[1]
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            moved = camera.unproject(grid + EDGE_CLEARANCE_PX * np.array([du, dv]))[1]
            assert np.array_equal(moved, valid), (
                f"{int((moved != valid).sum())} pixel centres within {EDGE_CLEARANCE_PX} px of "
                "the valid region's edge: choose other parameters")


def _model_hits(mi, camera, scene=None):
    """(geometry layers, pixel-centre weights, camera-frame hit points, hit mask) of
    ``camera`` at T_WORLD_MODEL_CAM in the box."""
    from omnisynth.render.geometry_pass import geometry_layers

    sensor = mi.load_dict(omnidir_sensor_dict(camera, T_WORLD_MODEL_CAM, centre_sampler()))
    layers = geometry_layers(mi, scene or _box(mi), sensor)
    hit = layers["distance"] > 0
    world = np.stack([layers[f"position.{a}"] for a in "XYZ"], axis=-1)[hit]
    cam_pts = transform_points(invert(T_WORLD_MODEL_CAM), world.astype(np.float64))
    return layers, _pixel_centre_weights(mi, sensor), cam_pts, hit


@pytest.mark.parametrize("name", MODEL_CASES)
def test_every_model_renders_the_rays_of_its_closed_form(mitsuba_llvm, name):
    """The hit point of each pixel centre's ray projects back onto that centre through the
    model's published projection (within MEAN_PX / MAX_PX: float32 rays and hits), rays past
    90 degrees included; the zero-weight pixels are exactly the pixels numpy's unproject
    marks invalid (no pixel centre lies within float32 rounding of the edge: checked), and
    every other ray hits the closed box."""
    camera, reference, past_90, edge_pixels = MODEL_CASES[name]
    layers, weight, cam_pts, hit = _model_hits(mitsuba_llvm, camera)
    valid = camera.unproject(camera.pixel_grid())[1]
    assert (~valid).sum() >= edge_pixels  # the valid region's edge crosses the image
    assert_edge_clear_of_pixel_centres(camera)
    assert set(np.unique(weight)) <= {0.0, 1.0}
    assert np.array_equal(weight > 0, valid), (
        f"{int(((weight > 0) != valid).sum())} pixels' weights disagree with numpy's mask")
    assert np.array_equal(hit, valid)
    err = np.linalg.norm(reference(camera, cam_pts) - camera.pixel_grid()[hit], axis=1)
    assert err.mean() < MEAN_PX and err.max() < MAX_PX, (err.mean(), err.max())
    theta = np.degrees(np.arccos(np.clip(cam_pts[:, 2] / np.linalg.norm(cam_pts, axis=1), -1, 1)))
    if past_90 is None:
        assert theta.max() < 90
    else:
        assert (theta > 90).sum() > max(past_90, 500)
        assert err[theta > 90].max() < MAX_PX


def test_model_parameters_change_through_traverse(mitsuba_llvm):
    """An eucm sensor's alpha, beta and cx set through mi.traverse: the rays and the image
    circle (r2 < 1 / (beta (2 alpha - 1)), a constant of the lift, recomputed) are the changed
    camera's; a value out of range is refused by name."""
    mi = mitsuba_llvm
    camera, reference, _, _ = MODEL_CASES["eucm"]
    sensor = mi.load_dict(omnidir_sensor_dict(camera, T_WORLD_MODEL_CAM, centre_sampler()))
    params = mi.traverse(sensor)
    for name in camera.PARAMETER_NAMES:  # float32 copies of the camera's values
        assert params[name][0] == pytest.approx(getattr(camera, name), rel=1e-7)
    params["alpha"] = 0.67
    params["beta"] = 1.3
    params["cx"] = 74.3
    params.update()
    changed = dataclasses.replace(camera, alpha=0.67, beta=1.3, cx=74.3)
    assert_edge_clear_of_pixel_centres(changed)
    valid = changed.unproject(changed.pixel_grid())[1]
    assert (~valid).sum() - (~camera.unproject(camera.pixel_grid())[1]).sum() > 500
    from omnisynth.render.geometry_pass import geometry_layers

    layers = geometry_layers(mi, _box(mi), sensor)
    hit = layers["distance"] > 0
    assert np.array_equal(hit, valid)
    assert np.array_equal(_pixel_centre_weights(mi, sensor) > 0, valid)
    world = np.stack([layers[f"position.{a}"] for a in "XYZ"], axis=-1)[hit]
    cam_pts = transform_points(invert(T_WORLD_MODEL_CAM), world.astype(np.float64))
    err = np.linalg.norm(reference(changed, cam_pts) - changed.pixel_grid()[hit], axis=1)
    assert err.max() < MAX_PX
    params["beta"] = -1.0
    with pytest.raises(ValueError, match=r"^omnidir sensor \(model 'eucm'\): beta: must be > 0, "
                                         r"got -1\.0$"):
        params.update()


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CAMERA_CASES])
def test_plugin_properties_rebuild_the_camera(case):
    """plugin_properties names the model and every parameter; the plugin's reading of them
    (camera_from_properties, which validates through the model's class) gives the camera
    back."""
    camera = case.camera
    props = plugin_properties(camera)
    assert props == {"type": "omnidir", "model": camera.MODEL,
                     **{n: float(getattr(camera, n)) for n in camera.PARAMETER_NAMES}}
    assert camera_from_properties(props, camera.width, camera.height) == camera


def test_without_model_the_plugin_is_the_unified_camera_centred():
    """A sensor without ``model`` is ``omnidir`` (every scene written before the models were
    added); a principal point left out is the image centre, for every model."""
    camera = camera_from_properties({"fu": 300.0, "fv": 301.0, "xi": 1.2}, 64, 48)
    assert camera == UnifiedCamera(width=64, height=48, fu=300.0, fv=301.0, u0=31.5, v0=23.5,
                                   xi=1.2)
    kb4 = camera_from_properties({"model": "kb4", "fx": 90.0, "fy": 91.0}, 64, 48)
    assert kb4 == KannalaBrandtCamera(64, 48, 90.0, 91.0, 31.5, 23.5)


@pytest.mark.parametrize("props, message", [
    ({"model": "kb5", "fx": 100.0, "fy": 100.0},
     "omnidir sensor: model: unknown 'kb5'; known: omnidir, ucm, ds, kb4, eucm, pinhole_radtan8"),
    ({"model": "ucm", "fx": 100.0, "fy": 100.0, "alpha": 1.5},
     "omnidir sensor (model 'ucm'): alpha: must be in [0, 1), got 1.5"),
    ({"model": "ds", "fx": 100.0, "fy": 100.0, "xi": -1.2, "alpha": 0.5},
     "omnidir sensor (model 'ds'): xi: must be in (-1, 1], got -1.2"),
    ({"model": "eucm", "fx": 100.0, "fy": 100.0, "alpha": 0.6, "beta": 0.0},
     "omnidir sensor (model 'eucm'): beta: must be > 0, got 0.0"),
    ({"model": "kb4", "fx": -100.0, "fy": 100.0},
     "omnidir sensor (model 'kb4'): fx: focal length must be > 0 pixels, got -100.0"),
    ({"model": "kb4", "fx": 100.0, "fy": 100.0, "alpha": 0.5},
     "omnidir sensor (model 'kb4'): parameter(s) alpha not of this model; its parameters: fx, "
     "fy, cx, cy, k1, k2, k3, k4"),
    ({"model": "pinhole_radtan8", "fy": 100.0},
     "omnidir sensor (model 'pinhole_radtan8'): missing parameter(s) fx (required: fx, fy)"),
    ({"model": "ucm", "fx": 100.0, "fy": 100.0, "alpha": "0.5"},
     "omnidir sensor (model 'ucm'): alpha: expected a number, got '0.5'"),
    ({"fu": 100.0, "fv": 100.0, "xi": -0.5},
     "omnidir sensor (model 'omnidir'): xi: must be >= 0, got -0.5"),
], ids=["model", "range", "ds-xi", "beta", "focal", "foreign", "missing", "string", "omnidir"])
def test_a_bad_model_or_parameter_is_one_clear_line(mitsuba_llvm, props, message):
    with pytest.raises(Exception) as info:
        mitsuba_llvm.load_dict({"type": "omnidir", "film": {"type": "hdrfilm", "width": 32,
                                                            "height": 24}, **props})
    lines = [line for line in str(info.value).splitlines() if "omnidir sensor" in line]
    assert lines == [f"ValueError: {message}"]


def test_scalar_variant_renders_every_model_the_same():
    """Every model's lift on Python floats (scalar_rgb: one film sample at a time) and on
    Dr.Jit arrays gives the same hits (1e-4 m: float32 in both, different evaluation order)."""
    import mitsuba as mi

    from omnisynth import render

    results = []
    for variant in ("scalar_rgb", "llvm_ad_rgb"):
        mi.set_variant(variant)
        render.register()
        box = _box(mi)
        results.append([
            _geometry(mi, box, mi.load_dict(omnidir_sensor_dict(
                scaled(camera, 40, 30), T_WORLD_MODEL_CAM, centre_sampler())))
            for camera, _, _, _ in MODEL_CASES.values()])
    for name, a, b in zip(MODEL_CASES, *results, strict=True):
        assert (np.abs(a).sum(axis=-1) > 0).sum() > 600, name  # most of the 1200 rays hit
        assert np.abs(a - b).max() < 1e-4, name
