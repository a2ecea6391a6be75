"""render/furniture.py: the furnished room's textures, sky and shapes, seeded and in range;
``[scene.room] style`` parsed with one line for a bad value; the box room unchanged."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from omnisynth.render import furniture
from omnisynth.render.scene import scene_dict
from omnisynth.render.spec import load_spec, parse_spec
from omnisynth.render.spec_fields import SpecError
from tests.conftest import SCENES


@pytest.mark.parametrize("make", [furniture.wood_texture, furniture.tile_texture,
                                  furniture.wallpaper_texture, furniture.spines_texture])
def test_every_texture_is_a_seeded_albedo(make):
    a, b = make(np.random.default_rng(3)), make(np.random.default_rng(3))
    other = make(np.random.default_rng(4))
    assert a.ndim == 3 and a.shape[2] == 3 and a.min() >= 0.0 and a.max() <= 1.0
    assert np.array_equal(a, b) and not np.array_equal(a, other)
    assert a.std() > 0.02  # a pattern, not a flat colour


def test_the_sky_has_mean_radiance_one_over_the_sphere():
    sky = furniture.sky_bitmap(np.random.default_rng(1), width=64)
    theta = (np.arange(32) + 0.5) / 32 * np.pi
    weights = np.sin(theta)[:, None] * np.ones((1, 64))  # each texel's solid angle, up to a factor
    assert sky.shape == (32, 64, 3)
    assert np.sum(sky.mean(axis=2) * weights) / weights.sum() == pytest.approx(1.0, rel=1e-5)
    assert sky.max() > 10 * np.median(sky)  # a sun


def test_the_furnished_default_calibration_scene_has_its_room(mitsuba_llvm):
    spec = load_spec(SCENES / "orifl190_calib.toml")
    assert spec.scene.room is not None and spec.scene.room.style == "furnished"
    scene = scene_dict(spec)
    kinds = {v["type"] for v in scene.values() if isinstance(v, dict)}
    assert {"envmap", "point", "rectangle", "cube", "cylinder", "sphere"} <= kinds
    assert scene["environment"]["scale"] == spec.scene.environment
    assert {"easel_0_tray", "easel_0_clamp", "room_floor", "table_top", "lamp_shade"} <= set(scene)
    again = scene_dict(spec)
    assert set(again) == set(scene)  # seeded: the same pieces (their draws: the textures' test)


def test_a_room_without_style_is_the_box_room(mitsuba_llvm):
    raw = tomllib.loads((SCENES / "room_views.toml").read_text())
    spec = parse_spec(raw)
    assert spec.scene.room.style == "box"
    assert {k for k in scene_dict(spec) if k.startswith("wall_")} == {
        "wall_px", "wall_nx", "wall_py", "wall_ny", "wall_pz", "wall_nz"}


@pytest.mark.parametrize("style", ["cosy", 3, True])
def test_a_bad_room_style_is_one_line(style):
    raw = tomllib.loads((SCENES / "room_views.toml").read_text())
    raw["scene"]["room"]["style"] = style
    with pytest.raises(SpecError) as err:
        parse_spec(raw)
    assert str(err.value).startswith("scene.room.style: must be one of box, furnished")
    assert "\n" not in str(err.value)


def test_emitters_are_sampled_in_proportion_to_their_light_on_the_boards(mitsuba_llvm):
    spec = load_spec(SCENES / "orifl190_calib.toml")
    scene = scene_dict(spec)
    centre = np.mean([p.T_world_target[:3, 3] for p in spec.targets], axis=0)
    shares = {}
    for key, entry in scene.items():
        if isinstance(entry, dict):
            light = furniture.emitter_irradiance(entry, centre, spec.scene.room)
            if light is not None:
                holder = entry["emitter"] if entry["type"] == "sphere" else entry
                shares[key] = (light, holder["sampling_weight"])
    total = sum(light for light, _ in shares.values())
    assert {"environment", "ceiling_light", "lamp_light", "lamp_shade", "light_0"} <= set(shares)
    for light, weight in shares.values():  # the irradiance's share, at least the floor's
        assert weight == pytest.approx(max(light / total, furniture.MIN_SAMPLING_SHARE), rel=1e-9)
    assert shares["environment"][1] == pytest.approx(furniture.MIN_SAMPLING_SHARE)


def test_sampling_weights_change_the_noise_not_the_image(mitsuba_llvm):
    """Two renders of the furnished scene from beside the board, with the weights and with every
    emitter weighted 1: their means agree within the Monte Carlo error (each pixel's 256 spp,
    the difference's std from the two images' own pixel spread), and the weighted one's noise
    on the board is lower (that is why the weights are there)."""
    mi = mitsuba_llvm
    spec = load_spec(SCENES / "orifl190_calib.toml")
    board = spec.targets[0].T_world_target
    eye = board[:3, 3] + board[:3, :3] @ np.array([0.2, 0.15, -0.5])
    look = mi.ScalarTransform4f().look_at(origin=eye.tolist(), target=board[:3, 3].tolist(),
                                          up=[0, -1, 0])

    def render(weighted: bool, spp: int, seed: int) -> np.ndarray:
        scene = scene_dict(spec)
        if not weighted:
            for entry in scene.values():
                if isinstance(entry, dict):
                    holder = entry.get("emitter") if entry.get("type") == "sphere" else entry
                    if isinstance(holder, dict) and "sampling_weight" in holder:
                        holder["sampling_weight"] = 1.0
        scene["sensor"] = {"type": "perspective", "fov": 30, "to_world": look,
                           "film": {"type": "hdrfilm", "width": 24, "height": 24,
                                    "rfilter": {"type": "box"}},
                           "sampler": {"type": "independent", "sample_count": spp}}
        return np.array(mi.render(mi.load_dict(scene), seed=seed))[..., 1].astype(float)

    weighted = [render(True, 256, s) for s in (1, 2)]
    uniform = [render(False, 256, s) for s in (3, 4)]
    # per-pixel noise of one render, from two independent seeds: var(a - b) = 2 var
    sigma_w = np.std(weighted[0] - weighted[1]) / np.sqrt(2)
    sigma_u = np.std(uniform[0] - uniform[1]) / np.sqrt(2)
    difference = (weighted[0] + weighted[1]) / 2 - (uniform[0] + uniform[1]) / 2
    error = np.sqrt((sigma_w ** 2 + sigma_u ** 2) / 2 / difference.size)
    assert abs(difference.mean()) < 4 * error, (difference.mean(), error)  # 4 sigma of the mean
    assert sigma_w < 0.8 * sigma_u, (sigma_w, sigma_u)  # measured 0.42 at these seeds
