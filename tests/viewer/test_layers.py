"""The geometry layers' colour maps: special colours, the distance scale, the normal code."""

from __future__ import annotations

import numpy as np

from omnisynth.viewer import layers


def exr(distance, valid, normal=(0.0, 0.0, -1.0)):
    distance = np.asarray(distance, np.float32)
    valid = np.asarray(valid, np.float32)
    out = {"distance": distance, "valid": valid}
    for axis, n in zip("XYZ", normal, strict=True):
        out[f"normal.{axis}"] = np.where(distance > 0, n, 0.0).astype(np.float32)
    return out


def test_outside_no_hit_and_hits_have_their_own_colours():
    """valid 0 -> OUTSIDE_RGB, valid without a hit -> NO_HIT_RGB, in distance and normal alike;
    the valid map is two colours."""
    e = exr([[0.0, 0.0, 1.0, 2.0]], [[0.0, 1.0, 1.0, 1.0]])
    d = layers.distance_rgb(e, 1.0, 2.0)
    n = layers.normal_rgb(e)
    for rgb in (d, n):
        assert tuple(rgb[0, 0]) == layers.OUTSIDE_RGB
        assert tuple(rgb[0, 1]) == layers.NO_HIT_RGB
    v = layers.valid_rgb(e)
    assert tuple(v[0, 0]) == layers.OUTSIDE_RGB and tuple(v[0, 1]) == layers.VALID_RGB


def test_no_hit_colour_is_in_no_colour_map():
    """Magenta is neither a viridis colour (at 8 bits) nor a colour the normal code gives a
    unit normal, so a no-hit pixel can never be read as a distance or a direction."""
    lut = layers._lut(layers.DISTANCE_COLORMAP).astype(int)
    assert np.abs(lut - np.array(layers.NO_HIT_RGB)).sum(axis=1).min() > 100
    n = np.random.default_rng(0).normal(size=(20000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    e = {"distance": np.ones((1, len(n)), np.float32), "valid": np.ones((1, len(n)), np.float32),
         **{f"normal.{a}": n[None, :, k].astype(np.float32) for k, a in enumerate("XYZ")}}
    coded = layers.normal_rgb(e)[0].astype(int)
    assert np.abs(coded - np.array(layers.NO_HIT_RGB)).sum(axis=1).min() > 100


def test_distance_scale_ends_and_range():
    e = exr([[1.0, 1.5, 2.0, 5.0]], [[1.0, 1.0, 1.0, 1.0]])
    assert layers.distance_range(e) == (1.0, 5.0)
    rgb = layers.distance_rgb(e, 1.0, 2.0)
    lut = layers._lut(layers.DISTANCE_COLORMAP)
    assert (rgb[0, 0] == lut[0]).all() and (rgb[0, 2] == lut[255]).all()
    assert (rgb[0, 3] == lut[255]).all()  # beyond the range: clipped to its end
    assert layers.distance_range(exr([[0.0]], [[1.0]])) is None


def test_normal_code_is_n_plus_one_over_two():
    e = exr([[1.0]], [[1.0]], normal=(0.0, 0.0, -1.0))
    assert tuple(layers.normal_rgb(e)[0, 0]) == (128, 128, 0)
    sw = layers.normal_swatches()
    assert sw["+x"] == "#ff8080" and sw["-z"] == "#808000" and len(sw) == 6


def test_colour_bar_is_a_png(tmp_path):
    name = layers.distance_colour_bar(tmp_path / "bar.png", 0.3, 1.6)
    assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
