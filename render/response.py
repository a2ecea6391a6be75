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
last bits from one CPU to another (the reason verify forgives one 8-bit level). The steps
run over blocks of :data:`SIGNAL_BLOCK_PX` values (each elementwise, the draws indexed over the
frame), so the bytes do not depend on the block size (tests/render/test_response.py compares
them with the same steps over whole arrays).

The rule of format 1 (:func:`apply_response` with ``version=1``, what datasets of format 1 are
verified against) draws Poisson(full_well e) then one standard normal per value scaled by
read_noise, every step in float64: about five times the cost, the Poisson draw alone two
thirds of it.

The EXR keeps the noiseless linear radiance; only the PNG carries the response. The bytes of
a PNG depend only on L, the response, the seed, the version (and an auto-exposed frame's k);
tests/render/test_response.py compares them with the formulas evaluated naively.

The sensor's effects (a :class:`render.spec_types.SensorResponse`; each off unless the spec
sets it, and a response without any is a plain Response whose bytes are the rule above) extend
the same float32 steps, in this order, 1.0 of the signal still being the full well:

    k = exposure, or exposure_s [s] x sensitivity [e-/(radiance s)] / full_well [e-],
        or the frame's auto-exposure (below)                   float64, used as float32(k)
    e = float32(k) * L                                         (H, W, 3)
    e = e[y, x, filter(y, x)]          Bayer: the channel of the pixel's filter, (H, W)
    e = e * P + D                      fixed pattern (PRNU, DSNU), per pixel: P =
        float32(1) + float32(prnu) * zp, D = float32(dsnu [e-] / full_well) * zd
    e' = e + s * z                     the noise above, of e: one draw per value in C order
                                       of e (a Bayer sensor: one per pixel)
    e' = clip(e', 0, 1)                the full well: no pixel holds more electrons
    x = min(e' * float32(full_well / (255 gain)), 1)     gain [e- per 8-bit number]: white
                                       is 255 gain electrons (no gain: x = e', white = the
                                       well); a well below white clips at its own level
    c = curve(x)                       srgb, gamma, linear, or measured: np.interp through
                                       the spec's (linear, value) points, float64
    value = round(255 c)               uint8, half to even

zp and zd are :data:`NORMAL_TABLE` draws like z, from a generator of their own seeded with
(spec seed, :data:`FIXED_PATTERN_STREAM` - c), c the camera's place in the rig (0 for one
camera: the seed (spec seed, FIXED_PATTERN_STREAM) of the datasets written before patterns
were per camera, whose bytes are unchanged): the first H W 16-bit words give zp, the next H W
zd (C order), so every frame of one camera has the same pattern, each camera of a rig its own
(one sensor per camera, even where two have the same size), and none shares its words with a
frame's noise. The Bayer filters (RGGB, BGGR, GRBG,
GBRG) name the top-left 2x2 cell row by row; the PNG holds the mosaic itself (``raw``: an
8-bit one-channel PNG of ``value``), or it is demosaiced by OpenCV as a camera's processor
would: ``bilinear`` and ``ea`` (edge-aware) on the linear mosaic at 16 bits, m =
rint(float32(65535) x) (uint16), then value = round(255 curve(m' / 65535)) of the demosaiced
m' (float64, a 65536-entry table); OpenCV's ``vng`` takes 8-bit input only, so it demosaics
the 8-bit ``value`` mosaic (the curve before the demosaic). OpenCV names a pattern by the
second row's second and third pixels: RGGB is its COLOR_BayerBG2RGB, BGGR BayerRG, GRBG
BayerGB, GBRG BayerGR (:data:`OPENCV_BAYER`; tests/render/test_response.py checks the
channels).

Auto-exposure (:func:`auto_exposure`): Y = 0.2126 R + 0.7152 G + 0.0722 B (Rec. 709, float64)
of L over the board's pixels (render.encode.board_mask: the pixels whose first hit lies on a
target, inside its corners' box: occluded parts excluded), m = their mean or percentile
(numpy's linear interpolation), and k = target / (m w), w = full_well / (255 gain) (1 without
gain): the noiseless board signal's statistic is ``target`` of white. No board pixel (or m =
0): k is the spec's exposure. The frame record keeps k (``auto_exposure.exposure``), the
verifier passes it back as ``exposure=``.
"""

from __future__ import annotations

import functools
import statistics

import cv2
import numpy as np

from omnisynth.render.spec_types import NoiseModel, Response, SensorResponse

SRGB_LINEAR_LIMIT = 0.0031308
"""IEC 61966-2-1: below this linear value the curve is the line 12.92 x."""

RESPONSE_BLOCK_PX = 1 << 20
"""Values the curve encodes at a time (its buffers: 9 B a value, a float64 and a mask)."""

SIGNAL_BLOCK_PX = 1 << 15
"""Values the float32 steps of format 2 (noise, clip, curve tables) run through at a time: a
block's buffers (about 23 B a value: the signal, the spread, the gathered table values, the
intp indices and a mask) stay in a core's L2 cache between the steps, so each step reads the
last one's output from the cache instead of memory. The values are the same at any block size
(every step is elementwise; the draws are indexed over the whole frame)."""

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


FIXED_PATTERN_STREAM = (1 << 64) - 1
"""The fixed pattern of rig camera c (0 for one camera) is PCG64 seeded (spec seed, this - c),
c < render.spec_cameras.MAX_RIG_CAMERAS (16): no frame's stream (pose index x rig size +
camera, far below 2^63 for any dataset) comes near these, so a pattern shares no draw with a
frame's noise, nor one camera's pattern with another's."""

BAYER_CHANNELS = {"RGGB": ((0, 1), (1, 2)), "BGGR": ((2, 1), (1, 0)),
                  "GRBG": ((1, 0), (2, 1)), "GBRG": ((1, 2), (0, 1))}
"""Each Bayer pattern's channel (0 R, 1 G, 2 B) at (y mod 2, x mod 2)."""
OPENCV_BAYER = {"RGGB": "BG", "BGGR": "RG", "GRBG": "GB", "GBRG": "GR"}
"""OpenCV's name of each pattern (cv2.COLOR_Bayer<name>2RGB[_EA|_VNG]): the second row's second
and third pixels, so RGGB is OpenCV's "BG" (OpenCV 4.7 on adds RGGB-style aliases of the same
codes)."""
_OPENCV_SUFFIX = {"bilinear": "", "ea": "_EA", "vng": "_VNG"}
LUMINANCE = (0.2126, 0.7152, 0.0722)
"""Rec. 709 luminance weights of linear R, G, B (auto-exposure's statistic)."""


def response_tables(response: Response, version: int = RESPONSE_VERSION) -> None:
    """Build (and cache) the tables :func:`apply_response` uses for ``response`` under rule
    ``version`` now, so that threads started later find them built instead of each building
    its own."""
    if version == 2:
        if response.noise is not None:
            normal_table()
        curve_table(response.curve, float(response.gamma), response.curve_points)
        if response.bayer is not None and response.bayer.output in ("bilinear", "ea"):
            curve_table16(response.curve, float(response.gamma), response.curve_points)


def has_sensor_effects(response: Response) -> bool:
    """True when ``response`` uses any of the sensor's effects (module docstring)."""
    return isinstance(response, SensorResponse) and any(
        getattr(response, name) is not None for name in
        ("exposure_s", "gain", "bayer", "fixed_pattern", "auto_exposure", "curve_points"))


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
                   version: int = RESPONSE_VERSION, *, exposure: float | None = None,
                   pattern_seed: int | None = None, pattern_camera: int = 0) -> np.ndarray:
    """Linear radiance (H, W, C) -> uint8 image (H, W, C) as described in the module, by the
    rule of ``version`` (1 or 2: the dataset's format version); a raw Bayer sensor's image is
    (H, W). ``rng`` is used only when the response has noise.

    ``exposure``: the k to use instead of the response's (a frame's auto-exposure, its
    record's ``auto_exposure.exposure``). ``pattern_seed``: the fixed pattern's seed, the spec
    seed; left out, the first word of ``rng``'s seed sequence (render.encode seeds a frame's
    generator with [spec seed, stream]). ``pattern_camera``: the camera's place in the rig (0
    for one camera), whose own fixed pattern it is (:func:`fixed_pattern`)."""
    if version not in RESPONSE_VERSIONS:
        raise ValueError(f"response version: {version!r} is not one of "
                         f"{', '.join(map(str, RESPONSE_VERSIONS))}")
    k = base_exposure(response) if exposure is None else exposure
    if not (isinstance(k, int | float) and 0.0 < k < np.inf):
        raise ValueError(f"exposure: must be a positive finite number, got {k!r}")
    if has_sensor_effects(response):
        if version != 2:
            raise ValueError("the sensor's effects (Bayer, fixed pattern, gain, exposure_s, "
                             "auto-exposure, measured curve) follow the rule of format 2 only")
        return _sensor_response(linear, response, rng, float(k), pattern_seed, pattern_camera)
    if version == 1:
        return _encode(_noisy_signal_v1(linear, response, rng, k), response)
    return _respond_float32(linear, response, rng, float(k))


def _noise_index(rng: np.random.Generator | None, n: int) -> np.ndarray:
    """The n 16-bit words of ``rng``'s stream (flat, uint16), lowest first in each 64-bit word:
    the indices of the frame's normal draws, one per value in C order."""
    if rng is None:
        raise ValueError("the response has noise: a random generator is needed")
    words = rng.bit_generator.random_raw(-(-n // 4))  # four 16-bit draws a 64-bit word
    return np.asarray(words, dtype="<u8").view("<u2")[:n]


class _Buffers:
    """One block's scratch arrays (:data:`SIGNAL_BLOCK_PX` values each, or fewer): ``spread``
    and ``gathered`` (float32), ``wide`` (intp indices: np.take converts any other index dtype
    to intp in a temporary of its own), ``mask`` (bool). Made per call, so threads share none.
    """

    def __init__(self, size: int) -> None:
        self.spread = np.empty(size, dtype=np.float32)
        self.gathered = np.empty(size, dtype=np.float32)
        self.wide = np.empty(size, dtype=np.intp)
        self.mask = np.empty(size, dtype=bool)

    def take(self, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The first ``m`` values of each buffer (spread, gathered, wide, mask)."""
        return self.spread[:m], self.gathered[:m], self.wide[:m], self.mask[:m]


def _noise_block(signal: np.ndarray, index: np.ndarray, noise: NoiseModel,
                 buffers: tuple[np.ndarray, ...]) -> None:
    """e += sqrt(max(e, 0) float32(1 / full_well) + float32((read_noise / full_well)^2)) z
    in place on one float32 block e = ``signal``, z = :func:`normal_table` [index]: each step
    the one IEEE float32 operation of the module docstring, in its order."""
    spread, gathered, wide, _ = buffers
    np.maximum(signal, np.float32(0.0), out=spread)
    spread *= np.float32(1.0 / noise.full_well)
    spread += np.float32((noise.read_noise / noise.full_well) ** 2)
    np.sqrt(spread, out=spread)
    np.copyto(wide, index)  # uint16 -> intp, into the block's buffer
    np.take(normal_table(), wide, out=gathered, mode="clip")  # every index is in range
    spread *= gathered
    signal += spread


def _encode_block(signal: np.ndarray, out: np.ndarray, table: tuple[np.ndarray, np.ndarray],
                  buffers: tuple[np.ndarray, ...]) -> None:
    """:func:`_encode_float32` of one flat float32 block into ``out`` (uint8): the bin's base
    value, plus one where the signal reaches the bin's step; indices outside the table (a
    negative zero's, a NaN's) are clipped to its ends as np.take's ``clip`` does."""
    base, step = table
    _, gathered, wide, mask = buffers
    np.right_shift(signal.view(np.int32), CURVE_BIN_SHIFT, out=wide)
    np.take(base, wide, out=out, mode="clip")  # clipped by take: -0.0 to bin 0
    np.take(step, wide, out=gathered, mode="clip")
    np.greater_equal(signal, gathered, out=mask)
    out += mask.view(np.uint8)


def _respond_float32(linear: np.ndarray, response: Response, rng: np.random.Generator | None,
                     exposure: float) -> np.ndarray:
    """Version 2 without the sensor's effects: :func:`_noisy_signal` then
    :func:`_encode_float32`, the same operations fused over blocks of
    :data:`SIGNAL_BLOCK_PX` values (float32 k L, the noise, the clip to [0, 1], the curve
    tables), so no frame-sized float32 temporary is made; the same bytes."""
    table = curve_table(response.curve, float(response.gamma), response.curve_points)
    if table is None:  # the float64 formula, evaluated in bands of its own
        return _encode(_noisy_signal(linear, response, rng, exposure), response)
    flat = linear.reshape(-1)
    n = flat.size
    out = np.empty(n, dtype=np.uint8)
    noise = response.noise
    index = _noise_index(rng, n) if noise is not None else None
    block = max(1, min(SIGNAL_BLOCK_PX, n))
    signal = np.empty(block, dtype=np.float32)
    scratch = _Buffers(block)
    k = np.float32(exposure)
    for start in range(0, n, block):
        stop = min(start + block, n)
        e, buffers = signal[:stop - start], scratch.take(stop - start)
        np.multiply(flat[start:stop], k, out=e, dtype=np.float32)  # float32(L) k
        if index is not None:
            _noise_block(e, index[start:stop], noise, buffers)
        # the clip also keeps the curve's indices in range: unclipped, the noise about zero
        # radiance gives indices of random sign, and np.take's clipping branch mispredicts
        np.clip(e, np.float32(0.0), np.float32(1.0), out=e)
        _encode_block(e, out[start:stop], table, buffers)
    return out.reshape(linear.shape)


def _add_noise(signal: np.ndarray, response: Response, rng: np.random.Generator | None
               ) -> None:
    """e += sqrt(max(e, 0) / full_well + (read_noise / full_well)^2) z in place (float32), z
    the normal table at the 16-bit words of ``rng``, one per value in C order
    (:func:`_noise_block`, over blocks of :data:`SIGNAL_BLOCK_PX` values)."""
    noise = response.noise
    if noise is None:
        return
    index = _noise_index(rng, signal.size)
    work = np.ascontiguousarray(signal)  # itself where it is C-contiguous (every caller's)
    flat = work.reshape(-1)
    block = max(1, min(SIGNAL_BLOCK_PX, flat.size))
    scratch = _Buffers(block)
    for start in range(0, flat.size, block):
        stop = min(start + block, flat.size)
        _noise_block(flat[start:stop], index[start:stop], noise, scratch.take(stop - start))
    if work is not signal:
        signal[...] = work


def _noisy_signal(linear: np.ndarray, response: Response, rng: np.random.Generator | None,
                  exposure: float) -> np.ndarray:
    """Version 2: the float32 signal e' (module docstring), clipped to [0, 1]."""
    signal = np.multiply(linear, np.float32(exposure), dtype=np.float32)
    _add_noise(signal, response, rng)
    np.clip(signal, np.float32(0.0), np.float32(1.0), out=signal)
    return signal


def bayer_channels(pattern: str, height: int, width: int) -> np.ndarray:
    """The channel (0 R, 1 G, 2 B) each pixel's filter passes, (H, W) uint8."""
    cell = np.array(BAYER_CHANNELS[pattern], dtype=np.uint8)
    return np.tile(cell, (-(-height // 2), -(-width // 2)))[:height, :width]


def mosaic(signal: np.ndarray, pattern: str) -> np.ndarray:
    """(H, W, 3) -> (H, W): each pixel's value of the channel its filter passes."""
    h, w = signal.shape[:2]
    channels = bayer_channels(pattern, h, w)
    return np.take_along_axis(signal, channels[..., None].astype(np.intp), axis=2)[..., 0]


@functools.lru_cache(maxsize=4)
def fixed_pattern(seed: int, height: int, width: int, prnu: float, dsnu: float,
                  full_well: float, camera: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The fixed pattern's (P, D) of rig camera ``camera`` (0 for one camera), each (H, W)
    float32 (module docstring): the gain P = float32(1) + float32(prnu) zp and the dark offset
    D = float32(dsnu / full_well) zd (units of the full well), zp and zd the normal table at
    the first and next H W 16-bit words of PCG64 seeded (seed, FIXED_PATTERN_STREAM - camera).
    """
    if isinstance(camera, bool) or not isinstance(camera, int) or not 0 <= camera < 1 << 32:
        raise ValueError(f"pattern_camera: must be the camera's place in the rig (an integer "
                         f">= 0), got {camera!r}")
    n = height * width
    words = np.random.PCG64([seed, FIXED_PATTERN_STREAM - camera]).random_raw(-(-2 * n // 4))
    index = np.asarray(words, dtype="<u8").view("<u2")[:2 * n]
    z = np.take(normal_table(), index, mode="clip")
    gain = z[:n].reshape(height, width) * np.float32(prnu)
    gain += np.float32(1.0)
    offset = z[n:].reshape(height, width) * np.float32(dsnu / full_well)
    gain.flags.writeable = offset.flags.writeable = False  # shared by every frame (cached)
    return gain, offset


def _pattern_seed(rng: np.random.Generator | None, seed: int | None) -> int:
    """The fixed pattern's seed: ``seed``, else the first entropy word of ``rng``'s seed
    sequence (render.encode's [spec seed, stream])."""
    if seed is not None:
        return int(seed)
    sequence = getattr(getattr(rng, "bit_generator", None), "seed_seq", None)
    entropy = getattr(sequence, "entropy", None)
    if isinstance(entropy, int):
        return entropy
    if isinstance(entropy, list | tuple) and entropy and isinstance(entropy[0], int):
        return int(entropy[0])
    raise ValueError("the fixed pattern needs the spec seed: pass pattern_seed, or a generator "
                     "seeded [spec seed, stream]")


def base_exposure(response: Response) -> float:
    """k without auto-exposure: exposure_s sensitivity / full_well when the response gives an
    exposure time (float64), else ``exposure``."""
    if response.exposure_s is not None and response.sensitivity is not None and (
            response.noise is not None):
        return response.exposure_s * response.sensitivity / response.noise.full_well
    return float(response.exposure)


def white_scale(response: Response) -> float:
    """w: the signal (1.0 = full well) -> x (1.0 = white): full_well / (255 gain), 1 without
    gain."""
    if response.gain is None or response.noise is None:
        return 1.0
    return response.noise.full_well / (255.0 * response.gain)


def _sensor_response(linear: np.ndarray, response: Response, rng: np.random.Generator | None,
                     exposure: float, pattern_seed: int | None, pattern_camera: int = 0
                     ) -> np.ndarray:
    """The rule with the sensor's effects (module docstring), float32 steps up to x."""
    signal = np.multiply(linear, np.float32(exposure), dtype=np.float32)
    bayer = response.bayer
    if bayer is not None:
        if signal.ndim != 3 or signal.shape[2] != 3:
            raise ValueError(f"a Bayer sensor needs (H, W, 3) radiance, got {signal.shape}")
        signal = mosaic(signal, bayer.pattern)
    fixed = response.fixed_pattern
    if fixed is not None and response.noise is not None:
        gain, offset = fixed_pattern(_pattern_seed(rng, pattern_seed), signal.shape[0],
                                     signal.shape[1], float(fixed.prnu), float(fixed.dsnu),
                                     float(response.noise.full_well), pattern_camera)
        if signal.ndim == 3:
            gain, offset = gain[..., None], offset[..., None]
        signal *= gain
        signal += offset
    _add_noise(signal, response, rng)
    np.clip(signal, np.float32(0.0), np.float32(1.0), out=signal)  # the full well
    if response.gain is not None:
        signal *= np.float32(white_scale(response))
        np.minimum(signal, np.float32(1.0), out=signal)  # the converter's top
    if bayer is None or bayer.output == "raw":
        return _encode_float32(signal, response)
    code = getattr(cv2, f"COLOR_Bayer{OPENCV_BAYER[bayer.pattern]}2RGB"
                        f"{_OPENCV_SUFFIX[bayer.output]}")
    if bayer.output == "vng":  # OpenCV's VNG takes 8 bits only: the encoded mosaic
        return cv2.cvtColor(_encode_float32(signal, response), code)
    signal *= np.float32(65535.0)
    np.rint(signal, out=signal)
    rgb16 = cv2.cvtColor(signal.astype(np.uint16), code)
    return np.take(curve_table16(response.curve, float(response.gamma),
                                 response.curve_points), rgb16)


def auto_exposure(linear: np.ndarray, board: np.ndarray | None, response: Response
                  ) -> tuple[float, dict]:
    """The frame's k (module docstring) and its record: ``exposure`` (k), ``exposure_s`` (k
    full_well / sensitivity, when the response has a sensitivity), ``board_pixels`` and
    ``statistic`` (m, the board's luminance statistic at k = 1). ``board``: (H, W) bool, the
    board's pixels, or None (none known: k is the spec's exposure)."""
    settings = response.auto_exposure
    k, m, count = base_exposure(response), None, 0
    if settings is not None and board is not None:
        count = int(np.count_nonzero(board))
        if count:
            pixels = np.asarray(linear, dtype=np.float64)[board]
            y = pixels @ np.array(LUMINANCE)
            m = float(np.mean(y) if settings.statistic == "mean" else
                      np.percentile(y, settings.percentile))
            chosen = settings.target / (m * white_scale(response)) if m > 0 else np.inf
            if 0.0 < chosen < np.inf:
                k = float(chosen)
    record = {"exposure": k, "board_pixels": count, "statistic": m}
    if response.sensitivity is not None and response.noise is not None:
        record["exposure_s"] = k * response.noise.full_well / response.sensitivity
    return k, record


def _noisy_signal_v1(linear: np.ndarray, response: Response, rng: np.random.Generator | None,
                     exposure: float) -> np.ndarray:
    """Version 1: (Poisson(full_well e) + N(0, read_noise)) / full_well in float64, clipped.

    The draws come from the generator in this order: one Poisson draw per value (C order of
    L), then one standard normal per value, scaled by read_noise (numpy's ``normal(0, s)`` is
    ``0 + s z`` of the same standard normal z). The arithmetic runs in place: at most three
    float64 (or int64) values per value are alive at once."""
    signal = np.multiply(linear, exposure, dtype=np.float64)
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


def _curve_response(curve: str, gamma: float,
                    points: tuple[tuple[float, float], ...] | None) -> Response:
    """A response that has only the curve (and, for "measured", its points)."""
    if points is None:
        return Response(curve=curve, gamma=gamma)
    return SensorResponse(curve=curve, gamma=gamma, curve_points=points)


@functools.cache
def curve_table16(curve: str, gamma: float,
                  points: tuple[tuple[float, float], ...] | None = None) -> np.ndarray:
    """round(255 curve(m / 65535)) for every 16-bit m (float64, :func:`_encode`): the value of
    a demosaiced 16-bit linear pixel, (65536,) uint8."""
    return _encode(np.arange(65536, dtype=np.float64) / 65535.0,
                   _curve_response(curve, gamma, points))


@functools.cache
def curve_table(curve: str, gamma: float, points: tuple[tuple[float, float], ...] | None = None
                ) -> tuple[np.ndarray, np.ndarray] | None:
    """The 8-bit value of every float32 in [0, 1] under round(255 curve(x)) evaluated in float64
    (:func:`_encode`), as two tables over the bins of :data:`CURVE_BIN_SHIFT`: the value at
    the bin's first float (uint8) and the float in the bin where the value steps up by one
    (float32; +inf where none). The 255 steps are found by bisection over the float32 bit
    patterns (the formula is monotone: a measured curve's ``points`` never fall), so the
    tables give the formula's value exactly. None where two steps share a bin (a gamma below
    about 0.26, a measured curve that does not run from 0 to 255): the formula is then
    evaluated."""
    response = _curve_response(curve, gamma, points)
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
    value, plus one where the signal reaches the bin's step (a negative zero counts as 0),
    over blocks of :data:`SIGNAL_BLOCK_PX` values (:func:`_encode_block`)."""
    table = curve_table(response.curve, float(response.gamma), response.curve_points)
    if table is None:
        return _encode(signal, response)
    flat = signal.reshape(-1)
    out = np.empty(flat.shape, dtype=np.uint8)
    block = max(1, min(SIGNAL_BLOCK_PX, flat.size))
    scratch = _Buffers(block)
    for start in range(0, flat.size, block):
        stop = min(start + block, flat.size)
        _encode_block(flat[start:stop], out[start:stop], table, scratch.take(stop - start))
    return out.reshape(signal.shape)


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
        elif response.curve == "measured":
            xs, ys = zip(*response.curve_points, strict=True)
            enc[...] = np.interp(x, xs, ys)
        else:
            enc[...] = x
        enc *= 255.0
        np.rint(enc, out=enc)  # np.round to 0 decimals is rint: half to even
        out[start:start + m] = enc
    return out.reshape(signal.shape)
