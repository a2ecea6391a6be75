"""The camera response of dataset format 2 (render/response.py): its bytes are those of its
formulas evaluated naively, its curve table is the float64 curve exactly, its noise has the
Poisson-Gaussian sensor's mean and variance, and the rule of format 1 is still there."""

from __future__ import annotations

import statistics
from pathlib import Path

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


# -- the sensor's effects (issue 24 item 3) ---------------------------------------------------

from omnisynth.render.response import (  # noqa: E402
    FIXED_PATTERN_STREAM,
    OPENCV_BAYER,
    auto_exposure,
    fixed_pattern,
)
from omnisynth.render.spec_types import (  # noqa: E402
    AutoExposure,
    Bayer,
    FixedPattern,
    SensorResponse,
)

CELLS = {"RGGB": "RG/GB", "BGGR": "BG/GR", "GRBG": "GR/BG", "GBRG": "GB/RG"}
"""Each pattern's 2x2 cell as written here independently of the module (row 0 / row 1)."""


def _table():
    """The normal table written out (as in :func:`_by_the_formulas`)."""
    unit = statistics.NormalDist()
    half = [unit.inv_cdf((i + 0.5) / 65536) for i in range(32768)]
    table = np.array(half + [-v for v in reversed(half)])
    return (table / np.sqrt(np.mean(table ** 2))).astype(np.float32)


def _draws(bit_generator, n):
    """The first n 16-bit words of a PCG64, lowest first in each 64-bit word."""
    words = bit_generator.random_raw(-(-n // 4))
    return np.array([(int(w) >> (16 * j)) & 0xFFFF for w in words for j in range(4)][:n])


def _sensor_by_the_formulas(linear, r, rng, seed):
    """The module docstring's sensor rule, one line per formula (raw output only)."""
    table = _table()
    fw = r.noise.full_well if r.noise else None
    k = r.exposure_s * r.sensitivity / fw if r.exposure_s is not None else r.exposure
    e = np.asarray(linear, dtype=np.float32) * np.float32(k)
    if r.bayer is not None:
        cell = [["RGB".index(c) for c in row] for row in CELLS[r.bayer.pattern].split("/")]
        h, w = e.shape[:2]
        e = np.array([[e[y, x, cell[y % 2][x % 2]] for x in range(w)] for y in range(h)],
                     dtype=np.float32)
    if r.fixed_pattern is not None:
        h, w = e.shape[:2]
        z = table[_draws(np.random.PCG64([seed, FIXED_PATTERN_STREAM]), 2 * h * w)]
        p = np.float32(1) + np.float32(r.fixed_pattern.prnu) * z[:h * w].reshape(h, w)
        d = np.float32(r.fixed_pattern.dsnu / fw) * z[h * w:].reshape(h, w)
        if e.ndim == 3:
            p, d = p[..., None], d[..., None]
        e = e * p + d
    if r.noise is not None:
        rn = r.noise.read_noise
        s = np.sqrt(np.maximum(e, np.float32(0)) * np.float32(1 / fw)
                    + np.float32((rn / fw) ** 2))
        e = e + s * table[_draws(rng.bit_generator, e.size)].reshape(e.shape)
    e = np.clip(e, np.float32(0), np.float32(1))
    if r.gain is not None:
        e = np.minimum(e * np.float32(fw / (255 * r.gain)), np.float32(1))
    x = e.astype(np.float64)
    if r.curve == "measured":
        xs, ys = zip(*r.curve_points, strict=True)
        c = np.interp(x, xs, ys)
    elif r.curve == "srgb":
        c = _srgb(x)
    else:
        c = x
    return np.round(c * 255.0).astype(np.uint8)


NOISE = NoiseModel(full_well=1000.0, read_noise=3.0)
SENSORS = [
    SensorResponse(bayer=Bayer("RGGB"), noise=NOISE),
    SensorResponse(bayer=Bayer("GBRG"), curve="linear"),
    SensorResponse(noise=NOISE, fixed_pattern=FixedPattern(prnu=0.02, dsnu=4.0)),
    SensorResponse(noise=NOISE, gain=2.5, bayer=Bayer("BGGR"),
                   fixed_pattern=FixedPattern(prnu=0.01, dsnu=0.0)),
    SensorResponse(noise=NOISE, exposure_s=0.004, sensitivity=3e5, curve="measured",
                   curve_points=((0.0, 0.0), (0.05, 0.3), (0.4, 0.8), (1.0, 1.0))),
]


@pytest.mark.parametrize("response", SENSORS)
def test_the_sensor_rule_gives_the_bytes_of_its_formulas(response, monkeypatch):
    monkeypatch.setattr(module, "RESPONSE_BLOCK_PX", 1000)
    for trial, linear in radiance_trials()[:2]:
        got = apply_response(linear, response, np.random.default_rng([7, trial]))
        want = _sensor_by_the_formulas(linear, response, np.random.default_rng([7, trial]), 7)
        assert np.array_equal(got, want)


def test_effects_off_keep_the_response_its_bytes_and_record():
    # every spec that sets none of the effects parses to a plain Response (the dataset.json
    # record it always had); a SensorResponse with none set makes the same bytes
    import dataclasses
    import tomllib

    from omnisynth.render.spec import _parse_response

    def tables(value):  # every [response] table of a TOML file, however deep (suites), but
        # the benchmark's realism axes, whose overrides turn the effects on by design
        if isinstance(value, dict):
            for key, item in value.items():
                if key == "realism":
                    continue
                if key == "response" and isinstance(item, dict):
                    yield item
                yield from tables(item)
        elif isinstance(value, list):
            for item in value:
                yield from tables(item)

    found = [table for path in Path(__file__).parents[2].joinpath("scenes").glob("**/*.toml")
             for table in tables(tomllib.loads(path.read_text()))]
    assert len(found) >= 3
    for table in found:
        response = _parse_response(table)
        assert type(response) is Response
        assert list(dataclasses.asdict(response)) == ["exposure", "curve", "gamma", "noise"]
    for plain in RESPONSES:
        sensor = SensorResponse(**{f.name: getattr(plain, f.name)
                                   for f in dataclasses.fields(plain)})
        for trial, linear in radiance_trials():
            assert np.array_equal(apply_response(linear, sensor, np.random.default_rng(trial)),
                                  apply_response(linear, plain, np.random.default_rng(trial)))


@pytest.mark.parametrize("pattern", CELLS)
def test_the_raw_mosaic_holds_each_filters_channel(pattern):
    # distinct channels everywhere: each raw pixel is the channel its filter passes, which the
    # cell written here names (R at the red filters, and so on)
    linear = np.random.default_rng(4).random((6, 8, 3)).astype(np.float32)
    raw = apply_response(linear, SensorResponse(curve="linear", bayer=Bayer(pattern)), None)
    rgb = apply_response(linear, Response(curve="linear"), None)
    assert raw.shape == (6, 8) and raw.dtype == np.uint8
    cell = CELLS[pattern].split("/")
    for y in range(6):
        for x in range(8):
            assert raw[y, x] == rgb[y, x, "RGB".index(cell[y % 2][x % 2])]


@pytest.mark.parametrize("output", ["bilinear", "ea", "vng"])
@pytest.mark.parametrize("pattern", CELLS)
def test_opencv_demosaics_the_pattern_it_is_given(pattern, output):
    # OpenCV names patterns by the second row: the wrong code swaps red and blue. A flat
    # colour comes back as that colour (away from the 2-pixel border), and at each filter's
    # pixels the demosaiced channel is the raw value there (levels j / 255 are exact at 16 bits)
    colour = np.array([200, 120, 40]) / 255.0
    flat = np.broadcast_to(colour, (12, 16, 3)).astype(np.float32)
    out = apply_response(flat, SensorResponse(curve="linear", bayer=Bayer(pattern, output)),
                         None)
    assert out.shape == (12, 16, 3)
    assert np.array_equal(out[2:-2, 2:-2].reshape(-1, 3),
                          np.broadcast_to([200, 120, 40], (8 * 12, 3)))
    levels = np.random.default_rng(5).integers(0, 256, (12, 16, 3))
    linear = (levels / 255.0).astype(np.float32)
    raw = apply_response(linear, SensorResponse(curve="linear", bayer=Bayer(pattern)), None)
    out = apply_response(linear, SensorResponse(curve="linear", bayer=Bayer(pattern, output)),
                         None)
    cell = CELLS[pattern].split("/")
    for y in range(1, 11):  # OpenCV copies its outermost rows and columns from inside
        for x in range(1, 15):
            assert out[y, x, "RGB".index(cell[y % 2][x % 2])] == raw[y, x], (y, x)
    assert OPENCV_BAYER["RGGB"] == "BG"  # the pitfall, named


def test_fixed_pattern_statistics_match_the_spec():
    # the maps: PRNU's relative and DSNU's electron spread; a sample std of n normal values
    # errs by about sigma / sqrt(2 n): 5 of those is the tolerance (n = 48,000)
    h, w, prnu, dsnu, fw = 200, 240, 0.02, 6.0, 1000.0
    gain, offset = fixed_pattern(3, h, w, prnu, dsnu, fw)
    n = h * w
    tol = 5 / np.sqrt(2 * n)
    assert abs(np.std(gain.astype(np.float64)) - prnu) < tol * prnu
    assert abs(np.mean(gain.astype(np.float64)) - 1) < 5 * prnu / np.sqrt(n)
    assert abs(np.std(offset.astype(np.float64) * fw) - dsnu) < tol * dsnu
    # in the image: a flat field through a sensor with (almost) no temporal noise has the
    # spread of the pattern and the 8-bit rounding, in quadrature
    level, big = 0.5, NoiseModel(full_well=1e9, read_noise=0.0)
    flat = np.full((h, w, 3), level, dtype=np.float32)
    prnu_only = SensorResponse(curve="linear", noise=big, fixed_pattern=FixedPattern(prnu=prnu))
    a = apply_response(flat, prnu_only, np.random.default_rng([3, 0])).astype(np.float64) / 255
    quantum = 1 / 255 / np.sqrt(12)
    temporal = np.sqrt(level / big.full_well)
    expected = np.sqrt((level * prnu) ** 2 + quantum ** 2 + temporal ** 2)
    assert abs(a[..., 0].std() - expected) < tol * expected
    # DSNU in electrons, with the shot and read noise of a real well
    fw, rn, dsnu = 1e5, 2.0, 500.0
    dark = SensorResponse(curve="linear", noise=NoiseModel(fw, rn),
                          fixed_pattern=FixedPattern(dsnu=dsnu))
    b = apply_response(flat, dark, np.random.default_rng([3, 0])).astype(np.float64) / 255
    expected = np.sqrt((dsnu / fw) ** 2 + level / fw + (rn / fw) ** 2 + quantum ** 2)
    assert abs(b[..., 0].std() - expected) < tol * expected
    # every frame shares the pattern: two frames' difference has only the temporal noise
    c = apply_response(flat, dark, np.random.default_rng([3, 1])).astype(np.float64) / 255
    expected = np.sqrt(2 * (level / fw + (rn / fw) ** 2 + quantum ** 2))
    assert abs((b - c)[..., 0].std() - expected) < tol * expected
    # seeded by the spec seed (the first word of the frame's seed), another seed another
    frame = apply_response(flat, dark, np.random.default_rng([3, 0]))
    assert np.array_equal(frame, apply_response(flat, dark, np.random.default_rng([3, 0]),
                                                pattern_seed=3))
    assert not np.array_equal(frame, apply_response(flat, dark, np.random.default_rng([3, 0]),
                                                    pattern_seed=4))


def test_the_full_well_clips_below_white_with_a_low_gain():
    # white = 255 gain electrons; a well of fewer electrons saturates at its own level
    fw, gain = 1000.0, 8.0
    ramp = np.linspace(0.0, 3.0, 3000, dtype=np.float32).reshape(30, 100, 1).repeat(3, axis=2)
    response = SensorResponse(curve="linear", noise=NoiseModel(fw, 0.0), gain=gain)
    out = apply_response(ramp, response, np.random.default_rng(0)).astype(int)
    top = round(fw / gain)  # round(255 x) at x = full_well / (255 gain)
    assert out.max() == top < 255
    assert np.all(out[ramp >= 1.2] == top)  # past the well (and 6 sigma of its shot noise)
    # below the well the value follows the light: round(255 L fw / (255 gain)) within noise
    low = ramp < 0.5
    assert np.all(np.abs(out[low] - ramp[low] * fw / gain) <= 1 + 6 * np.sqrt(fw) / gain)
    # without gain white is the full well: 255 at saturation
    plain = SensorResponse(curve="linear", noise=NoiseModel(fw, 0.0), bayer=None,
                           fixed_pattern=FixedPattern())
    assert apply_response(ramp, plain, np.random.default_rng(0), pattern_seed=0).max() == 255


def test_auto_exposure_puts_the_board_statistic_on_target():
    g = np.random.default_rng(6)
    linear = g.random((40, 50, 3)) * 0.3
    board = np.zeros((40, 50), dtype=bool)
    board[10:30, 5:25] = True
    y = linear[board] @ np.array([0.2126, 0.7152, 0.0722])
    for settings, statistic in [(AutoExposure("mean", 0.4), np.mean(y)),
                                (AutoExposure("percentile", 0.9, 95.0),
                                 np.percentile(y, 95.0))]:
        for gain in (None, 2.0):
            r = SensorResponse(noise=NOISE, gain=gain, auto_exposure=settings)
            k, record = auto_exposure(linear, board, r)
            w = 1.0 if gain is None else NOISE.full_well / (255 * gain)
            assert abs(k * statistic * w - settings.target) < 1e-12
            assert record["exposure"] == k and record["board_pixels"] == 400
    r = SensorResponse(noise=NOISE, exposure_s=0.01, sensitivity=2e4,
                       auto_exposure=AutoExposure())
    k, record = auto_exposure(linear, board, r)
    assert record["exposure_s"] == pytest.approx(k * NOISE.full_well / 2e4, rel=1e-15)
    # no board in view: the spec's exposure (here exposure_s sensitivity / full_well)
    k, record = auto_exposure(linear, np.zeros_like(board), r)
    assert k == 0.01 * 2e4 / NOISE.full_well and record["board_pixels"] == 0
    # the chosen k is what the image is made with
    assert np.array_equal(apply_response(linear, r, np.random.default_rng(1), exposure=0.7),
                          apply_response(linear, SensorResponse(noise=NOISE, exposure=0.7),
                                         np.random.default_rng(1)))


def test_the_board_mask_is_the_seen_board():
    # a board in the plane z = 1 of the world; its pixels are the hits on it inside its
    # corners' box, not the hits beside it, in front of it or nowhere
    from omnisynth.render.encode import board_mask, png_and_record
    from omnisynth.render.spec import load_spec

    spec = load_spec(Path(__file__).parents[2] / "scenes" / "orifl190_calib.toml")
    placed = spec.targets[0]
    corners = placed.board.object_points()
    pose = placed.T_world_target
    inside = corners.mean(axis=0)
    outside = corners.min(axis=0) - [0.05, 0.05, 0.0]
    points = [inside, corners[0], outside, inside + [0, 0, 0.01], inside]
    world = np.array([pose[:3, :3] @ p + pose[:3, 3] for p in points]).reshape(1, 5, 3)
    layers = {"distance": np.array([[1.0, 1.0, 1.0, 1.0, 0.0]], np.float32),
              **{f"position.{a}": world[..., i].astype(np.float32)
                 for i, a in enumerate("XYZ")}}
    assert board_mask(spec, layers).tolist() == [[True, True, False, False, False]]
    assert board_mask(spec, {"R": layers["distance"]}) is None
    # the writer's PNG and record of an auto-exposed frame
    import dataclasses
    auto = SensorResponse(noise=NOISE, auto_exposure=AutoExposure("mean", 0.25))
    spec = dataclasses.replace(spec, response=auto)
    layers.update(R=np.full((1, 5), 0.1, np.float32), G=np.full((1, 5), 0.1, np.float32),
                  B=np.full((1, 5), 0.1, np.float32))
    png, record = png_and_record(spec, 0, layers)
    assert record["board_pixels"] == 2
    assert abs(record["exposure"] * float(np.float32(0.1)) - 0.25) < 1e-12


# -- the blocked float32 steps against the whole-array code (issue 27 item 3) -----------------


def _whole_noise(e, r, rng):
    """The noise as render/response.py had it before its blocks (f2dc2db): every step over the
    whole array, the normal table gathered with np.take(mode='clip') of the uint16 words."""
    n = e.size
    words = rng.bit_generator.random_raw(-(-n // 4))
    index = np.asarray(words, dtype="<u8").view("<u2")[:n].reshape(e.shape)
    spread = np.maximum(e, np.float32(0.0))
    spread *= np.float32(1.0 / r.noise.full_well)
    spread += np.float32((r.noise.read_noise / r.noise.full_well) ** 2)
    np.sqrt(spread, out=spread)
    spread *= np.take(normal_table(), index, mode="clip")
    e += spread


def _whole_encode(signal, r):
    """The curve tables as they were gathered before the blocks: int32 bins, np.take clipping
    them (a negative zero's, a NaN's), the float64 formula where the curve has no tables."""
    table = curve_table(r.curve, float(r.gamma), r.curve_points)
    if table is None:
        return module._encode(signal, r)
    base, step = table
    index = signal.view(np.int32) >> module.CURVE_BIN_SHIFT
    out = np.take(base, index, mode="clip")
    out += signal >= np.take(step, index, mode="clip")
    return out


def _whole_array_response(linear, r, rng, seed):
    """apply_response of format 2 as it was before the blocks, step by step over whole arrays
    (plain and sensor rule, every Bayer output): the code whose bytes the blocks must keep,
    also where the formulas leave a value to the platform (NaN, inf: round(NaN) has no uint8)."""
    import cv2

    e = np.multiply(linear, np.float32(module.base_exposure(r)), dtype=np.float32)
    bayer = getattr(r, "bayer", None)
    if bayer is not None:
        e = module.mosaic(e, bayer.pattern)
    fixed = getattr(r, "fixed_pattern", None)
    if fixed is not None and r.noise is not None:
        gain, offset = fixed_pattern(seed, e.shape[0], e.shape[1], float(fixed.prnu),
                                     float(fixed.dsnu), float(r.noise.full_well))
        if e.ndim == 3:
            gain, offset = gain[..., None], offset[..., None]
        e *= gain
        e += offset
    if r.noise is not None:
        _whole_noise(e, r, rng)
    np.clip(e, np.float32(0.0), np.float32(1.0), out=e)
    if getattr(r, "gain", None) is not None:
        e *= np.float32(module.white_scale(r))
        np.minimum(e, np.float32(1.0), out=e)
    if bayer is None or bayer.output == "raw":
        return _whole_encode(e, r)
    code = getattr(cv2, f"COLOR_Bayer{OPENCV_BAYER[bayer.pattern]}2RGB"
                        + {"bilinear": "", "ea": "_EA", "vng": "_VNG"}[bayer.output])
    if bayer.output == "vng":
        return cv2.cvtColor(_whole_encode(e, r), code)
    e *= np.float32(65535.0)
    np.rint(e, out=e)
    return np.take(module.curve_table16(r.curve, float(r.gamma), r.curve_points),
                   cv2.cvtColor(e.astype(np.uint16), code))


def edge_radiance(shape, dtype):
    """Radiance of ``shape`` whose first values are the edges (0, -0.0, 1 and its neighbours,
    over 1, the largest float32, denormals of both signs, -1, +-inf, NaN of both signs), then
    every step of the sRGB and gamma 2.2 tables and the floats beside them (float64: then
    those and the midpoints of each with its upper neighbour over float32(0.7), an exposure
    of :data:`BLOCKED`), then random values in [-0.05, 1.3] with zeros (the image circle's
    outside)."""
    f32 = np.float32
    one = f32(1.0)
    edges = [0.0, -0.0, one, np.nextafter(one, f32(2)), np.nextafter(one, f32(0)), 2.0, 1e30,
             np.finfo(f32).max, 1e-45, -1e-45, 1e-40, -1.0, np.inf, -np.inf, np.nan,
             -np.float32(np.nan)]
    for curve in ("srgb", "gamma"):
        step = curve_table(curve, 2.2)[1]
        bits = step[np.isfinite(step)].view(np.int32)
        edges += [v for d in (-1, 0, 1) for v in (bits + d).view(np.float32)]
    g = np.random.default_rng(23)
    values = g.random(int(np.prod(shape))) ** 3 * 1.35 - 0.05
    values[g.random(values.size) < 0.1] = 0.0
    values = values.astype(np.float32)
    m = min(len(edges), values.size)  # a frame smaller than the edges takes their first
    values[:m] = np.array(edges[:m], dtype=np.float32)
    assert m < 16 or (np.signbit(values[15]) and np.isnan(values[15]))  # -NaN kept its sign
    values = values.astype(dtype)
    if dtype == np.float64:  # float32(L) k, not float32(L k): L k on a step and L between
        # two float32s, where rounding L first or only the product gives other floats
        floats = np.array(edges[16:], dtype=np.float32)
        above = np.nextafter(floats, np.float32(2)).astype(np.float64)
        wide = np.concatenate([floats, (floats + above) / 2]) / float(np.float32(0.7))
        values[m:m + wide.size] = wide[:max(0, values.size - m)]
    return values.reshape(shape)


CURVES = [dict(curve="srgb"), dict(curve="gamma", gamma=2.2), dict(curve="gamma", gamma=0.5),
          dict(curve="gamma", gamma=0.12), dict(curve="linear")]
"""Every curve (gamma 0.12 has no tables: the float64 formula)."""
MEASURED = dict(curve="measured", curve_points=((0.0, 0.0), (0.05, 0.3), (0.4, 0.8),
                                                (1.0, 1.0)))
BLOCKED = (
    [Response(exposure=x, noise=n, **c) for c in CURVES for x in (1.0, 0.7)
     for n in (None, NoiseModel(4000.0, 3.0))]
    + [SensorResponse(noise=n, **MEASURED) for n in (None, NOISE)]
    + [SensorResponse(noise=NOISE, bayer=Bayer(p, o), **c)
       for p, o, c in [("RGGB", "raw", CURVES[0]), ("GRBG", "vng", CURVES[1]),
                       ("BGGR", "bilinear", CURVES[0]), ("GBRG", "ea", CURVES[4])]]
    + [SensorResponse(noise=NOISE, gain=2.5, fixed_pattern=FixedPattern(0.02, 4.0), **c)
       for c in (CURVES[0], CURVES[3])]
    + [SensorResponse(noise=NOISE, bayer=Bayer("RGGB"), gain=3.0,
                      fixed_pattern=FixedPattern(0.01, 2.0), **MEASURED)])


@pytest.mark.parametrize("block", [1, 1000, 32768])
@pytest.mark.parametrize("response", BLOCKED, ids=repr)
def test_the_blocks_keep_the_whole_array_bytes(response, block, monkeypatch):
    # the response in blocks of SIGNAL_BLOCK_PX values gives the bytes of the same steps over
    # whole arrays: every curve, with and without noise, at k = 1 and not, every Bayer output,
    # the fixed pattern and gain; the edge values and every curve step; float32 and float64;
    # blocks of 1, of 1000 (not a multiple of a word's 4 draws nor of a pixel's 3 values) and
    # the default, over frames of several blocks and smaller than a block (a frame's first
    # 1546 values are the edges, the rest random)
    monkeypatch.setattr(module, "SIGNAL_BLOCK_PX", block)
    frames = [edge_radiance((1, 1, 3), np.float32), edge_radiance((11, 13, 3), np.float64)]
    if block > 1:  # (blocks of one value: small frames, a Python loop per value)
        frames += [edge_radiance((97, 211, 3), np.float32),
                   edge_radiance((97, 211, 3), np.float64),
                   edge_radiance((161, 240, 3), np.float32)]  # 3.5 default blocks
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and inf on purpose
        for trial, linear in enumerate(frames):
            got = apply_response(linear, response, np.random.default_rng([7, trial]),
                                 pattern_seed=7)
            want = _whole_array_response(linear, response, np.random.default_rng([7, trial]),
                                         7)
            assert got.dtype == np.uint8 and got.shape == want.shape
            assert np.array_equal(got, want), (trial, response)


def test_noise_of_a_strided_signal_is_that_of_its_copy():
    # a signal that is not C-contiguous gets the same noise, in place, as its contiguous copy
    r = Response(noise=NoiseModel(1000.0, 5.0))
    strided = edge_radiance((40, 60, 3), np.float32)[:, ::2]
    copy = np.ascontiguousarray(strided)
    before = copy.copy()
    assert not strided.flags.c_contiguous
    with np.errstate(invalid="ignore"):
        module._add_noise(strided, r, np.random.default_rng(3))
        _whole_noise(copy, r, np.random.default_rng(3))
    assert np.array_equal(strided, copy, equal_nan=True)
    assert not np.array_equal(copy, before, equal_nan=True)  # the noise was added
