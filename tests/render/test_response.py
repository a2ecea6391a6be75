"""The camera response of dataset format 2 (render/response.py): its bytes are those of its
formulas evaluated naively, its curve table is the float64 curve exactly, its noise has the
Poisson-Gaussian sensor's mean and variance, and the rule of format 1 is still there."""

from __future__ import annotations

import statistics

import numpy as np
import pytest

from omnisynth.render import response as module
from omnisynth.render.response import apply_response, curve_table, normal_table
from omnisynth.render.spec_types import NoiseModel, Response


def radiance_trials() -> list[tuple[int, np.ndarray]]:
    """(trial, radiance) the response tests compare with their formulas: negatives, zeros
    (the image circle's outside) and values over 1, float32 (the renders) and float64, at odd
    sizes (a value count not a multiple of 4: the last word's draws partly used); trial seeds
    the noise."""
    g = np.random.default_rng(11)
    trials = []
    for trial, (h, w) in enumerate([(1, 1), (37, 53), (120, 160)]):
        linear = g.random((h, w, 3)) ** 3 * 1.3 - 0.05
        linear[g.random((h, w, 3)) < 0.1] = 0.0
        trials.append((trial, linear.astype(np.float32 if trial % 2 == 0 else np.float64)))
    return trials


def _srgb(x):
    """IEC 61966-2-1 in float64, written out."""
    return np.where(x <= 0.0031308, 12.92 * x,
                    1.055 * np.power(np.maximum(x, 0.0031308), 1 / 2.4) - 0.055)


def _by_the_formulas(linear, response, rng):
    """The module docstring's rule of format 2, one line per formula, over whole arrays: the
    table built here from statistics.NormalDist on its own, the curve by np.where."""
    e = np.asarray(linear, dtype=np.float32) * np.float32(response.exposure)
    if response.noise is not None:
        n = e.size
        words = rng.bit_generator.random_raw(-(-n // 4))
        k = np.array([(int(w) >> (16 * j)) & 0xFFFF for w in words for j in range(4)][:n])
        unit = statistics.NormalDist()
        half = [unit.inv_cdf((i + 0.5) / 65536) for i in range(32768)]
        table = np.array(half + [-v for v in reversed(half)])
        table = (table / np.sqrt(np.mean(table ** 2))).astype(np.float32)
        fw, rn = response.noise.full_well, response.noise.read_noise
        s = np.sqrt(np.maximum(e, np.float32(0)) * np.float32(1 / fw)
                    + np.float32((rn / fw) ** 2))
        e = e + s * table[k].reshape(e.shape)
    x = np.clip(e, np.float32(0), np.float32(1)).astype(np.float64)
    if response.curve == "srgb":
        c = _srgb(x)
    elif response.curve == "gamma":
        c = np.power(x, 1.0 / response.gamma)
    else:
        c = x
    return np.round(c * 255.0).astype(np.uint8)


RESPONSES = [
    Response(),
    Response(exposure=1.0, curve="srgb", noise=NoiseModel(full_well=4000.0, read_noise=3.0)),
    Response(exposure=1.7, curve="gamma", gamma=2.2, noise=NoiseModel(1000.0, 5.0)),
    Response(exposure=0.5, curve="linear"),
    Response(exposure=3.0, curve="srgb", noise=NoiseModel(20000.0, 0.5)),
    Response(exposure=1.0, curve="gamma", gamma=0.12, noise=NoiseModel(500.0, 1.0)),
]


@pytest.mark.parametrize("response", RESPONSES)
def test_format_2_gives_the_bytes_of_its_formulas(response, monkeypatch):
    # radiance with negatives, zeros and values over 1, float32 and float64, odd sizes (a
    # value count not a multiple of 4: the last word's draws partly used), bands of 1000
    monkeypatch.setattr(module, "RESPONSE_BLOCK_PX", 1000)
    for trial, linear in radiance_trials():
        assert np.array_equal(apply_response(linear, response, np.random.default_rng(trial)),
                              _by_the_formulas(linear, response, np.random.default_rng(trial)))


@pytest.mark.parametrize("curve,gamma", [("srgb", 2.2), ("linear", 2.2), ("gamma", 2.2),
                                         ("gamma", 0.5), ("gamma", 10.0), ("gamma", 0.1)])
def test_the_curve_table_is_the_float64_curve_exactly(curve, gamma):
    # every float32 on either side of each of the 255 steps, a dense sweep, both zeros and 1
    response = Response(curve=curve, gamma=gamma)
    table = curve_table(curve, gamma)
    sweep = [np.linspace(0.0, 1.0, 300_001, dtype=np.float32),
             np.array([0.0, -0.0, 1.0, np.float32(1e-30), np.float32(1e-45)], np.float32)]
    if table is not None:
        steps = table[1][np.isfinite(table[1])]
        bits = steps.view(np.int32)
        sweep += [(bits + d).view(np.float32) for d in (-2, -1, 0, 1)]
    else:
        assert gamma < 0.26  # two steps share a bin only for the flattest curves
    x = np.concatenate(sweep)
    x = x[(x >= 0) & (x <= 1)]
    assert np.array_equal(module._encode_float32(x, response), module._encode(x, response))


def test_the_normal_table_is_symmetric_with_unit_variance():
    z = normal_table().astype(np.float64)
    assert z.size == 65536 and np.all(np.diff(z) > 0)
    assert np.array_equal(z, -z[::-1])  # mean exactly 0
    assert abs(np.mean(z * z) - 1.0) < 1e-6  # float32 rounding of a unit-variance table
    assert 4.3 < z[-1] < 4.35  # the quantile at 1 - 0.5 / 65536


def test_format_2_noise_has_the_poisson_gaussian_mean_and_variance():
    # linear curve, no clipping: value / 255 = e + s z; the sample of 240,000 values gives the
    # standard deviation to about 0.15 % (1 / sqrt(2 n)) and the mean to s / sqrt(n)
    level, fw, rn = 0.3, 1000.0, 5.0
    linear = np.full((200, 400, 3), level, dtype=np.float32)
    noisy = Response(curve="linear", noise=NoiseModel(full_well=fw, read_noise=rn))
    a = apply_response(linear, noisy, np.random.default_rng(1)).astype(np.float64) / 255
    b = apply_response(linear, noisy, np.random.default_rng(1)).astype(np.float64) / 255
    assert np.array_equal(a, b)
    spread = np.sqrt(level / fw + (rn / fw) ** 2)
    quantum = 1 / 255 / np.sqrt(12)  # the 8-bit rounding's own spread, added in quadrature
    expected = np.sqrt(spread ** 2 + quantum ** 2)
    assert abs(a.std() - expected) < 0.01 * expected
    assert abs(a.mean() - level) < 5 * spread / np.sqrt(a.size) + 0.5 / 255 / np.sqrt(a.size)
    # another seed, other draws; the frames of a dataset never share their noise
    c = apply_response(linear, noisy, np.random.default_rng(2)).astype(np.float64) / 255
    assert not np.array_equal(a, c)


def test_format_1_is_kept_and_differs_from_format_2_only_in_the_noise():
    linear = np.random.default_rng(3).random((48, 64, 3)).astype(np.float32)
    clean, noisy = RESPONSES[0], RESPONSES[1]
    assert np.array_equal(apply_response(linear, clean, None, version=1),
                          apply_response(linear, clean, None, version=2))
    one = apply_response(linear, noisy, np.random.default_rng(5), version=1).astype(int)
    two = apply_response(linear, noisy, np.random.default_rng(5), version=2).astype(int)
    assert not np.array_equal(one, two)
    assert abs(one.mean() - two.mean()) < 0.2  # the same model: means within noise
    with pytest.raises(ValueError, match="response version: 3 is not one of 1, 2"):
        apply_response(linear, clean, None, version=3)
