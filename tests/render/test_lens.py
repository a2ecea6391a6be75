"""render/lens.py: the vignetting, thin-lens and PSF formulas (numpy), their truth helpers, and
rendered through the omnidir sensor: vignetting on a uniform white scene against its layer,
the aperture's edge spread at a known depth against the circle of confusion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from omnisynth.render.cameras import KannalaBrandtCamera
from omnisynth.render.cameras.base import NUMPY_OPS
from omnisynth.render.lens import (
    Lens,
    blur_angle,
    board_blur,
    concentric_disk,
    field_angle,
    gaussian_pair,
    lens_from_properties,
    lens_properties,
    local_scale,
    orthonormal_basis,
    psf_sigma,
    thin_lens,
    vignetting,
    vignetting_layer,
)

OPS = NUMPY_OPS


def _unit_rays(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_vignetting_formulas():
    theta = np.array([0.0, 0.3, 1.0, math.pi / 2 + 0.1])
    assert np.array_equal(vignetting(theta, "none", (), OPS), np.ones(4))
    cos4 = vignetting(theta, "cos4", (), OPS)
    assert np.allclose(cos4[:3], np.cos(theta[:3]) ** 4, rtol=1e-14) and cos4[3] == 0.0
    poly = vignetting(theta, "polynomial", (-0.2, 0.01), OPS)
    assert np.allclose(poly, 1 - 0.2 * theta**2 + 0.01 * theta**4, rtol=1e-14)
    assert vignetting(np.array([3.0]), "polynomial", (-1.0,), OPS)[0] == 0.0  # clipped at 0
    with pytest.raises(ValueError, match="lens.vignetting"):
        vignetting(theta, "cos3", (), OPS)


def test_psf_sigma_polynomial_and_clip():
    theta = np.array([0.0, 0.5, 1.5])
    assert np.allclose(psf_sigma(theta, (0.5, 2.0), OPS), 0.5 + 2.0 * theta**2)
    assert psf_sigma(np.array([2.0]), (0.0, 100.0), OPS)[0] == 20.0  # MAX_PSF_SIGMA_PX
    assert psf_sigma(np.array([1.0]), (0.1, -5.0), OPS)[0] == 0.0


def test_gaussian_pair_is_standard_normal():
    rng = np.random.default_rng(1)
    n = 200_000
    x, y = gaussian_pair(rng.random(n), rng.random(n), np.log, OPS)
    # the sample mean's standard error is 1/sqrt(n) = 0.0022, the variance's sqrt(2/n) = 0.0032:
    # 5 standard errors
    for g in (x, y):
        assert abs(g.mean()) < 0.011 and abs(g.var() - 1) < 0.016
    assert abs(np.mean(x * y)) < 0.011


def test_concentric_disk_is_uniform_on_the_disc():
    s = (np.arange(400) + 0.5) / 400
    sx, sy = (a.ravel() for a in np.meshgrid(s, s))
    x, y = concentric_disk(sx, sy, OPS)
    r2 = x * x + y * y
    assert r2.max() <= 1 + 1e-12
    # uniform on the unit disc: E[r^2] = 1/2, a quarter of the points in each quadrant
    assert abs(r2.mean() - 0.5) < 1e-3
    assert abs(np.mean((x > 0) & (y > 0)) - 0.25) < 1e-3
    assert concentric_disk(np.array([0.5]), np.array([0.5]), OPS) == (0.0, 0.0)


def test_orthonormal_basis():
    d = np.vstack([_unit_rays(500), [[0, 0, 1], [0, 0, -1], [1, 0, 0]]])
    t1, t2 = (np.stack(t, axis=-1) for t in orthonormal_basis(d[:, 0], d[:, 1], d[:, 2], OPS))
    for a, b in ((t1, t1), (t2, t2)):
        assert np.allclose(np.sum(a * b, axis=1), 1, atol=1e-12)
    for a, b in ((t1, t2), (t1, d), (t2, d)):
        assert np.allclose(np.sum(a * b, axis=1), 0, atol=1e-12)


def test_thin_lens_rays_meet_at_the_focus_sphere():
    d = _unit_rays(300, seed=2)
    rng = np.random.default_rng(3)
    sx, sy = rng.random(300), rng.random(300)
    radius, focus = 0.004, 1.7
    o, w = (np.stack(a, axis=-1) for a in thin_lens(d[:, 0], d[:, 1], d[:, 2], sx, sy, radius,
                                                    focus, OPS))
    assert np.allclose(np.linalg.norm(w, axis=1), 1, atol=1e-12)
    assert np.all(np.linalg.norm(o, axis=1) <= radius * (1 + 1e-12))
    assert np.allclose(np.sum(o * d, axis=1), 0, atol=1e-15)  # the pupil is perpendicular to d
    # the ray from o along w passes through F d: (F d - o) parallel to w
    assert np.allclose(np.cross(focus * d - o, w), 0, atol=1e-12)
    # the centre of the pupil is the chief ray, exactly
    o0, w0 = thin_lens(d[:, 0], d[:, 1], d[:, 2], 0.5, 0.5, radius, focus, OPS)
    assert all(np.all(a == 0) for a in o0)
    assert all(np.array_equal(a, b) for a, b in zip(w0, d.T, strict=True))


def test_blur_angle_is_the_traced_spread():
    """Rays from the pupil's rim towards F d cross the plane at depth D along d at the angle
    beta = R |1/F - 1/D| from d (to first order in R / D: tolerance 1e-3 relative for
    R / D = 2.5e-3)."""
    d = np.array([0.3, -0.2, 0.9])
    d /= np.linalg.norm(d)
    radius, focus = 0.005, 1.0
    phi = np.linspace(0, 1, 64, endpoint=False)
    sx, sy = 0.5 + 0.5 * np.cos(2 * np.pi * phi) * 0.999999, 0.5 + 0.5 * np.sin(2 * np.pi * phi)
    rim = (np.abs(2 * sx - 1) > 0.99) | (np.abs(2 * sy - 1) > 0.99)
    for depth in (0.5, 2.0, 4.0):
        o, w = (np.stack(a, axis=-1) for a in thin_lens(*np.broadcast_arrays(*d, sx, sy),
                                                        radius, focus, OPS))
        s = (depth - o @ d) / (w @ d)
        hit = o + s[:, None] * w
        angle = np.arccos(np.clip(hit @ d / np.linalg.norm(hit, axis=1), -1, 1))
        assert np.isclose(angle[rim].max(), blur_angle(radius, focus, depth), rtol=1e-3)
    assert blur_angle(0.0, 1.0, 3.0) == 0.0


def _kb4(width=96, height=72, f=30.0):
    return KannalaBrandtCamera(width=width, height=height, fx=f, fy=f, cx=width / 2 - 0.5,
                               cy=height / 2 - 0.5)


def test_local_scale_of_an_equidistant_fisheye():
    """Equidistant r = f theta: radial scale f, tangential f theta / sin theta; the mean of the
    four turns is f (1 + theta / sin theta) / 2 (to the step's second order, 1e-6)."""
    camera = _kb4()
    assert np.isclose(local_scale(camera, np.array([0, 0, 1.0])), 30.0, rtol=1e-6)
    theta = 0.8
    d = np.array([math.sin(theta), 0, math.cos(theta)])
    assert np.isclose(local_scale(camera, d), 30.0 * (1 + theta / math.sin(theta)) / 2,
                      rtol=1e-6)


def test_vignetting_layer_is_v_of_the_centre_ray():
    camera = _kb4()
    layer = vignetting_layer(camera, Lens(vignetting="cos4"))
    rays, valid = camera.unproject(camera.pixel_grid())
    assert layer.shape == (72, 96) and layer.dtype == np.float32
    assert np.all(layer[~valid] == 0)
    theta = field_angle(rays[..., 0], rays[..., 1], rays[..., 2], OPS)
    expected = np.where(theta < math.pi / 2, np.cos(theta) ** 4, 0.0)  # 0 beyond 90 degrees
    assert np.allclose(layer[valid], expected[valid], atol=1e-7)
    assert (theta[valid] > math.pi / 2).any()  # the 96x72 f = 30 fisheye sees beyond 90


def test_board_blur():
    camera = _kb4()
    lens = Lens(aperture_radius=0.01, focus_distance=1.0, psf_sigma=(0.5,))
    corners = np.array([[x, y, 2.0] for x in (-0.1, 0.1) for y in (-0.1, 0.1)])
    blur = board_blur(camera, lens, corners)
    distance = float(np.mean(np.linalg.norm(corners, axis=1)))
    assert np.isclose(blur["distance_m"], distance)
    assert np.isclose(blur["coc_radius_px"], 0.01 * (1 - 1 / distance) * 30.0, rtol=1e-4)
    assert blur["psf_sigma_px"] == 0.5
    assert board_blur(camera, Lens(vignetting="cos4"), corners) is None
    assert board_blur(camera, lens, np.full((4, 3), np.nan)) is None


@pytest.mark.parametrize("lens", [
    Lens(), Lens(vignetting="cos4"),
    Lens(vignetting="polynomial", vignetting_coefficients=(-0.1, 0.02), aperture_radius=0.002,
         focus_distance=0.8, psf_sigma=(0.3, 0.5)),
])
def test_properties_round_trip(lens):
    props = lens_properties(lens)
    assert all(k.startswith("lens_") for k in props)
    assert lens_from_properties(props) == lens
    assert (props == {}) == lens.trivial


def test_bad_properties_are_one_line():
    with pytest.raises(ValueError, match="lens_vignetting"):
        lens_from_properties({"lens_vignetting": "cos3"})
    with pytest.raises(ValueError, match="lens_focus_distance"):
        lens_from_properties({"lens_aperture_radius": 0.01})


# -- rendered through the omnidir sensor ----------------------------------------------------------

def _sensor(mi, camera, lens, spp, sampler="independent"):
    from omnisynth.render.poses import mitsuba_to_world
    from omnisynth.render.scene import film_dict
    from omnisynth.render.sensor import plugin_properties

    d = plugin_properties(camera, lens)
    d.update({"to_world": mi.ScalarTransform4f(mitsuba_to_world(np.eye(4)).tolist()),
              "film": film_dict(camera), "sampler": {"type": sampler, "sample_count": spp}})
    return mi.load_dict(d)


@pytest.mark.parametrize("lens", [
    Lens(vignetting="cos4"),
    Lens(vignetting="polynomial", vignetting_coefficients=(-0.3, 0.05)),
])
def test_vignetting_on_a_uniform_white_scene_is_its_layer(mitsuba_llvm, lens):
    """A constant environment of radiance 1 and nothing else: each pixel is the mean of V over
    its samples, its layer V at the pixel centre. 16 x 16 stratified samples: the mean of a
    smooth V over the pixel differs from its centre value by about V''/24 (<= 0.1 % here, the
    96x72 equidistant fisheye of f = 40 px, pixels with V > 0.05), well inside the 1 % bound."""
    mi = mitsuba_llvm
    camera = KannalaBrandtCamera(width=96, height=72, fx=40.0, fy=40.0, cx=47.5, cy=35.5)
    white = mi.load_dict({"type": "scene", "integrator": {"type": "path", "max_depth": 2},
                          "env": {"type": "constant",
                                  "radiance": {"type": "rgb", "value": 1.0}}})
    image = np.array(mi.render(white, sensor=_sensor(mi, camera, lens, 256, "stratified"),
                               seed=1))
    layer = vignetting_layer(camera, lens)
    seen = layer > 0.05
    assert seen.mean() > 0.5 and layer[seen].min() < 0.6  # the test spans a real fall-off
    for channel in range(3):
        assert np.abs(image[..., channel][seen] / layer[seen] - 1).max() < 0.01
    # no lens: the same scene is 1 everywhere (the weight really comes from the lens)
    plain = np.array(mi.render(white, sensor=_sensor(mi, camera, Lens(), 4), seed=1))
    assert np.allclose(plain, 1.0, atol=1e-6)


def _edge_scene(mi, depth):
    """A black half-plane x >= 0 (OpenCV camera frame = world) at z = depth before a constant
    white environment: a vertical edge through the principal point."""
    return mi.load_dict({
        "type": "scene", "integrator": {"type": "path", "max_depth": 2},
        "env": {"type": "constant"},
        "wall": {"type": "rectangle",
                 "to_world": mi.ScalarTransform4f().translate([10, 0, depth]).scale([10, 10, 1]),
                 "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}}}})


def _edge_variance(image):
    """Second central moment (px^2) of the line-spread function: the differences of the edge
    profile (rows 32-39, the 8 around the axis) across columns, within 14 px of the edge."""
    profile = image[32:40, :, 0].mean(axis=0)
    lsf = -np.diff(profile)
    x = np.arange(len(lsf)) + 0.5
    lsf = np.where(np.abs(x - 47.5) <= 14, lsf, 0.0)
    mean = (lsf * x).sum() / lsf.sum()
    return float(((x - mean) ** 2 * lsf).sum() / lsf.sum())


BOX_VARIANCE = 2 / 12
"""The pixel's own share of the measured variance (px^2): the film integrates each pixel over its
box and the profile's differences add a second box, 1/12 px^2 each."""


@pytest.mark.parametrize("depth, radius, focus", [(1.0, 0.05, 0.5), (2.0, 0.04, 0.7),
                                                  (1.0, 0.05, 1.0)])
def test_edge_spread_is_the_circle_of_confusion(mitsuba_llvm, depth, radius, focus):
    """A sharp edge at depth D on the axis of an equidistant fisheye (f = 60 px: f_local = 60
    px/rad there) through a thin lens: the edge's line-spread function is a uniform disc's of
    radius c = R |1/F - 1/D| f_local, whose variance is c^2 / 4, plus the pixel's BOX_VARIANCE;
    measured c = 2 sqrt(var - BOX_VARIANCE) within 5 % of c (64 samples a pixel: about 1 %
    noise; a radius for a diameter or a missing f_local would be off by 100 % or more) and
    under 0.3 px where D = F (in focus)."""
    mi = mitsuba_llvm
    camera = KannalaBrandtCamera(width=96, height=72, fx=60.0, fy=60.0, cx=47.5, cy=35.5)
    lens = Lens(aperture_radius=radius, focus_distance=focus)
    image = np.array(mi.render(_edge_scene(mi, depth), sensor=_sensor(mi, camera, lens, 64),
                               seed=2))
    measured = 2 * math.sqrt(max(_edge_variance(image) - BOX_VARIANCE, 0.0))
    predicted = blur_angle(radius, focus, depth) * local_scale(camera, np.array([0, 0, 1.0]))
    if focus == depth:
        assert predicted == 0 and measured < 0.3
    else:
        assert predicted > 2 and abs(measured / predicted - 1) < 0.05


def test_psf_sigma_is_the_edge_spread(mitsuba_llvm):
    """A PSF of sigma 1.5 px (constant): the edge's variance is sigma^2 + BOX_VARIANCE; measured
    sigma within 5 % (64 samples a pixel)."""
    mi = mitsuba_llvm
    camera = KannalaBrandtCamera(width=96, height=72, fx=60.0, fy=60.0, cx=47.5, cy=35.5)
    image = np.array(mi.render(_edge_scene(mi, 1.0),
                               sensor=_sensor(mi, camera, Lens(psf_sigma=(1.5,)), 64), seed=3))
    assert abs(math.sqrt(_edge_variance(image) - BOX_VARIANCE) / 1.5 - 1) < 0.05


def test_chief_rays_are_the_pinholes(mitsuba_llvm):
    """Within the sensor's chief_rays() (the geometry pass) a lens changes no ray: the pixel
    centres' rays with every effect on equal the pinhole's bit for bit."""
    import drjit as dr

    mi = mitsuba_llvm
    camera = _kb4()
    full = Lens(vignetting="cos4", aperture_radius=0.01, focus_distance=0.5, psf_sigma=(2.0,))
    film = mi.Point2f(mi.Float([0.1, 0.5, 0.73]), mi.Float([0.2, 0.5, 0.9]))
    rays = []
    for lens in (Lens(), full):
        sensor = _sensor(mi, camera, lens, 1)
        with sensor.chief_rays():
            ray, weight = sensor.sample_ray(0.0, 0.0, film, mi.Point2f(0.3, 0.8))
        dr.eval(ray, weight)
        rays.append((np.array(ray.o), np.array(ray.d), np.array(weight)))
        lensed, _ = sensor.sample_ray(0.0, 0.0, film, mi.Point2f(0.3, 0.8))
        assert (np.array(lensed.o) != rays[0][0]).any() == (lens == full)
    for a, b in zip(*rays, strict=True):
        assert np.array_equal(a, b)


# -- in a spec and a dataset ----------------------------------------------------------------------

def _lens_spec(lens, name="lens"):
    import tomllib
    from pathlib import Path

    from omnisynth.render.overrides import Overrides, apply_overrides
    from omnisynth.render.spec import parse_spec

    data = tomllib.loads((Path(__file__).resolve().parents[2] / "scenes" /
                          "orifl190_calib.toml").read_text())
    if lens is not None:
        data["camera"]["lens"] = lens
    data["name"] = name
    return apply_overrides(parse_spec(data), Overrides(spp=2, resolution=(96, 72)))


def test_spec_lens_reaches_the_cameras():
    spec = _lens_spec({"vignetting": "cos4"})
    assert spec.frame_cameras[0].lens == Lens(vignetting="cos4")
    assert _lens_spec(None).frame_cameras[0].lens == Lens()


def test_a_lens_dataset_records_its_layer_and_blur(tmp_path, mitsuba_llvm):
    """A vignetted, defocused one-frame dataset: its EXR has the ``vignetting`` layer (and
    dataset.json says so), the camera record its lens, the frame each target's predicted blur;
    verify passes it and names an edited blur or layer; a spec without lens keeps the
    documented channels."""
    import json

    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.dataset_format import EXR_CHANNELS, exr_channels
    from omnisynth.render.exr import read_exr, write_exr_file
    from omnisynth.validate.dataset.verify import verify_dataset

    lens = {"vignetting": [-0.2], "aperture_radius": 0.003, "focus_distance": 0.3}
    spec = _lens_spec(lens)
    assert exr_channels(spec) == (*EXR_CHANNELS, "vignetting")
    assert exr_channels(_lens_spec(None)) == EXR_CHANNELS
    assert exr_channels(_lens_spec({"aperture_radius": 0.003, "focus_distance": 0.3})) == \
        EXR_CHANNELS
    out = tmp_path / "lens"
    write_dataset(spec, out, frame_limit=1)
    record = json.loads((out / "dataset.json").read_text())
    assert record["render"]["exr_channels"] == [*EXR_CHANNELS, "vignetting"]
    assert record["camera"]["lens"]["vignetting_coefficients"] == [-0.2]
    layers = read_exr(out / "exr" / "0000.exr")
    assert set(layers) == {*EXR_CHANNELS, "vignetting"}
    camera = spec.camera
    assert np.array_equal(layers["vignetting"],
                          vignetting_layer(camera, spec.frame_cameras[0].lens))
    blur = record["frames"][0]["targets"][0]["blur"]
    assert blur["coc_radius_px"] > 0 and blur["psf_sigma_px"] == 0.0
    assert "valid, vignetting)" in (out / "README.md").read_text()  # the card lists the layer
    assert verify_dataset(out) == []

    record["frames"][0]["targets"][0]["blur"]["coc_radius_px"] *= 2
    (out / "dataset.json").write_text(json.dumps(record))
    assert any("blur.coc_radius_px" in p for p in verify_dataset(out))
    record["frames"][0]["targets"][0]["blur"]["coc_radius_px"] /= 2
    (out / "dataset.json").write_text(json.dumps(record))
    layers["vignetting"] = layers["vignetting"] * 0.5
    write_exr_file(out / "exr" / "0000.exr", layers)
    assert any("vignetting layer differs" in p for p in verify_dataset(out))
