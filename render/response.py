"""Camera response: linear radiance -> 8-bit image values, with seeded sensor noise.

For linear radiance L (the EXR's R, G, B) and a :class:`render.spec_types.Response`, the
current rule (dataset format 2, :data:`RESPONSE_VERSION`):

    e = float32(exposure) * L                                 float32, 1.0 = full well
    s = sqrt(max(e, 0) * float32(1 / full_well) + float32((read_noise / full_well)^2))
    e' = e + s * z                                            float32, if noise is set
    c = curve(clip(e', 0, 1))              float64: sRGB (IEC 61966-2-1), x^(1/gamma) or x
    value = round(255 c)                                      uint8, half to even

The noise is the Poisson-Gaussian sensor's in its normal form (Foi et al. 2008, "Practical
Poissonian-Gaussian noise modeling"): the same mean and variance, e / full_well + (read_noise /
full_well)^2, as Poisson(full_well e) + N(0, read_noise) electrons over full_well, one normal
draw instead of two draws. z is :data:`NORMAL_TABLE` [k]: the standard normal's quantile at
(k + 0.5) / 65536 (statistics.NormalDist, mirrored so that the table is exactly symmetric),
scaled to unit variance, for k the 16-bit words of the frame's PCG64 stream
(``rng.bit_generator.random_raw``: every 64-bit word gives four, lowest first), one per value
in C order of L. Every float32 step is one IEEE operation (max, multiply, add, sqrt), so the
noisy signal is the same bits on every machine; only the curve's ``pow`` may differ in its
last bits from one CPU to another (the reason verify forgives one 8-bit level).

The rule of format 1 (:func:`apply_response` with ``version=1``, what datasets of format 1 are
verified against) draws Poisson(full_well e) then one standard normal per value scaled by
read_noise, every step in float64: about five times the cost, the Poisson draw alone two
thirds of it.

The EXR keeps the noiseless linear radiance; only the PNG carries the response. The bytes of
a PNG depend only on L, the response, the seed and the version (tests/render/test_response.py
compares them with the formulas evaluated naively).
"""

from __future__ import annotations

import functools
import statistics

import numpy as np

from omnisynth.render.spec_types import Response

SRGB_LINEAR_LIMIT = 0.0031308
"""IEC 61966-2-1: below this linear value the curve is the line 12.92 x."""

RESPONSE_BLOCK_PX = 1 << 20
"""Values the curve encodes at a time (its buffers: 9 B a value, a float64 and a mask)."""

RESPONSE_VERSION = 2
"""The rule :func:`apply_response` follows by default (the module docstring)."""
RESPONSE_VERSIONS = (1, 2)
"""The rules it knows: 1 (Poisson and normal draws, float64), 2 (one table draw, float32)."""

NORMAL_TABLE_BITS = 16
"""Each noise draw is one 16-bit word: an index into :data:`NORMAL_TABLE`."""


@functools.cache
def normal_table() -> np.ndarray:
    """The 65536 float32 values z takes (module docstring): the standard normal's quantiles at
    (k + 0.5) / 65536, the lower half from :class:`statistics.NormalDist` (Wichura's AS241,
    float64) and the upper half its mirror, divided by their root mean square (unit variance;
    without it 0.9997, the tails past 4.33 left out)."""
    n = 1 << NORMAL_TABLE_BITS
    unit = statistics.NormalDist()
    lower = np.array([unit.inv_cdf((k + 0.5) / n) for k in range(n // 2)])
    table = np.concatenate([lower, -lower[::-1]])
    table /= np.sqrt(np.mean(table * table))
    return table.astype(np.float32)


def response_tables(response: Response, version: int = RESPONSE_VERSION) -> None:
    """Build (and cache) the tables :func:`apply_response` uses for ``response`` under rule
    ``version`` now, so that threads started later find them built instead of each building
    its own."""
    if version == 2:
        if response.noise is not None:
            normal_table()
        curve_table(response.curve, float(response.gamma))


def _srgb_encode_into(x: np.ndarray, out: np.ndarray, low: np.ndarray) -> None:
    """IEC 61966-2-1 of ``x`` into ``out`` (same shape): 12.92 x up to 0.0031308, else
    1.055 x^(1/2.4) - 0.055, with the mask ``low`` as its only other buffer."""
    np.maximum(x, SRGB_LINEAR_LIMIT, out=out)
    np.power(out, 1 / 2.4, out=out)
    out *= 1.055
    out -= 0.055
    np.less_equal(x, SRGB_LINEAR_LIMIT, out=low)
    np.multiply(x, 12.92, out=out, where=low)


def apply_response(linear: np.ndarray, response: Response, rng: np.random.Generator | None,
                   version: int = RESPONSE_VERSION) -> np.ndarray:
    """Linear radiance (H, W, C) -> uint8 image (H, W, C) as described in the module, by the
    rule of ``version`` (1 or 2: the dataset's format version). ``rng`` is used only when the
    response has noise."""
    if version not in RESPONSE_VERSIONS:
        raise ValueError(f"response version: {version!r} is not one of "
                         f"{', '.join(map(str, RESPONSE_VERSIONS))}")
    if version == 1:
        return _encode(_noisy_signal_v1(linear, response, rng), response)
    return _encode_float32(_noisy_signal(linear, response, rng), response)


def _noisy_signal(linear: np.ndarray, response: Response, rng: np.random.Generator | None
                  ) -> np.ndarray:
    """Version 2: the float32 signal e' (module docstring), clipped to [0, 1]."""
    signal = np.multiply(linear, np.float32(response.exposure), dtype=np.float32)
    noise = response.noise
    if noise is not None:
        n = signal.size
        words = rng.bit_generator.random_raw(-(-n // 4))  # four 16-bit draws a 64-bit word
        index = np.asarray(words, dtype="<u8").view("<u2")[:n].reshape(signal.shape)
        spread = np.maximum(signal, np.float32(0.0))
        spread *= np.float32(1.0 / noise.full_well)
        spread += np.float32((noise.read_noise / noise.full_well) ** 2)
        np.sqrt(spread, out=spread)
        spread *= np.take(normal_table(), index, mode="clip")  # every index is in range
        signal += spread
        del spread, index, words
    np.clip(signal, np.float32(0.0), np.float32(1.0), out=signal)
    return signal


def _noisy_signal_v1(linear: np.ndarray, response: Response, rng: np.random.Generator | None
                     ) -> np.ndarray:
    """Version 1: (Poisson(full_well e) + N(0, read_noise)) / full_well in float64, clipped.

    The draws come from the generator in this order: one Poisson draw per value (C order of
    L), then one standard normal per value, scaled by read_noise (numpy's ``normal(0, s)`` is
    ``0 + s z`` of the same standard normal z). The arithmetic runs in place: at most three
    float64 (or int64) values per value are alive at once."""
    signal = np.multiply(linear, response.exposure, dtype=np.float64)
    if response.noise is not None:
        rate = np.maximum(signal, 0.0)  # np.clip(signal, 0, None) is this very ufunc
        rate *= response.noise.full_well
        electrons = rng.poisson(rate)
        del rate
        signal = rng.standard_normal(signal.shape)
        signal *= response.noise.read_noise
        signal += electrons  # Poisson(full_well e) + N(0, read_noise), as electrons + noise
        del electrons
        signal /= response.noise.full_well
    np.clip(signal, 0.0, 1.0, out=signal)
    return signal


CURVE_BIN_SHIFT = 13
"""A float32 in [0, 1] falls in the curve table's bin ``bits >> 13`` (its exponent and its
10 leading mantissa bits: bins 2^-10 wide relative to their value, 130,049 of them)."""


@functools.cache
def curve_table(curve: str, gamma: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The 8-bit value of every float32 in [0, 1] under round(255 curve(x)) evaluated in float64
    (:func:`_encode`), as two tables over the bins of :data:`CURVE_BIN_SHIFT`: the value at
    the bin's first float (uint8) and the float in the bin where the value steps up by one
    (float32; +inf where none). The 255 steps are found by bisection over the float32 bit
    patterns (the formula is monotone), so the tables give the formula's value exactly. None
    where two steps share a bin (a gamma below about 0.26): the formula is then evaluated."""
    response = Response(curve=curve, gamma=gamma)
    one = int(np.float32(1.0).view(np.uint32))
    lo = np.zeros(255, dtype=np.int64)  # bit patterns: value(lo) < k <= value(hi)
    hi = np.full(255, one, dtype=np.int64)
    k = np.arange(1, 256)

    def value(bits: np.ndarray) -> np.ndarray:
        return _encode(bits.astype(np.uint32).view(np.float32), response).astype(np.int64)

    while np.any(hi - lo > 1):
        mid = (lo + hi) // 2
        above = value(mid) >= k
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    steps = hi  # the first float32 (as bits) whose value is >= k; value(0) = 0, value(1) = 255
    bins = (one >> CURVE_BIN_SHIFT) + 1
    where = steps >> CURVE_BIN_SHIFT
    if len(np.unique(where)) != len(where):
        return None
    base = value(np.arange(bins, dtype=np.int64) << CURVE_BIN_SHIFT).astype(np.uint8)
    step = np.full(bins, np.inf, dtype=np.float32)
    inside = (steps & ((1 << CURVE_BIN_SHIFT) - 1)) != 0  # a step at a bin's first float is
    step[where[inside]] = steps[inside].astype(np.uint32).view(np.float32)  # in its base
    return base, step


def _encode_float32(signal: np.ndarray, response: Response) -> np.ndarray:
    """:func:`_encode` of a float32 signal in [0, 1] through :func:`curve_table`: the bin's
    value, plus one where the signal reaches the bin's step (a negative zero counts as 0)."""
    table = curve_table(response.curve, float(response.gamma))
    if table is None:
        return _encode(signal, response)
    base, step = table
    index = signal.view(np.int32) >> CURVE_BIN_SHIFT  # clipped by take: -0.0 to bin 0
    out = np.take(base, index, mode="clip")
    out += signal >= np.take(step, index, mode="clip")
    return out


def _encode(signal: np.ndarray, response: Response) -> np.ndarray:
    """round(255 curve(signal)) as uint8, the curve evaluated in float64 (a float32 signal is
    widened exactly first), in bands of ``RESPONSE_BLOCK_PX`` values."""
    flat = signal.reshape(-1)
    out = np.empty(flat.shape, dtype=np.uint8)
    block = max(1, min(RESPONSE_BLOCK_PX, flat.size))
    encoded = np.empty(block, dtype=np.float64)
    wide = np.empty(block, dtype=np.float64) if flat.dtype != np.float64 else None
    low = np.empty(block, dtype=bool)
    for start in range(0, flat.size, block):
        part = flat[start:start + block]
        m = part.size
        if wide is not None:
            x = wide[:m]
            x[...] = part
        else:
            x = part
        enc = encoded[:m]
        if response.curve == "srgb":
            _srgb_encode_into(x, enc, low[:m])
        elif response.curve == "gamma":
            np.power(x, 1.0 / response.gamma, out=enc)
        else:
            enc[...] = x
        enc *= 255.0
        np.rint(enc, out=enc)  # np.round to 0 decimals is rint: half to even
        out[start:start + m] = enc
    return out.reshape(signal.shape)
