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
