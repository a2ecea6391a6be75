"""Camera response: linear radiance -> 8-bit image values, with seeded sensor noise.

For linear radiance L (the EXR's R, G, B) and a :class:`render.spec_types.Response`:

    e = exposure * L                                  exposed signal, 1.0 = full well
    e' = (Poisson(full_well * e) + N(0, read_noise)) / full_well      if noise is set
    c = curve(clip(e', 0, 1))                         sRGB (IEC 61966-2-1), x^(1/gamma) or x
    value = round(255 c)                              uint8

The EXR keeps the noiseless linear radiance; only the PNG carries the response.

The draws come from the generator in this order: one Poisson draw per value (C order of L),
then one standard normal per value, scaled by read_noise (numpy's ``normal(0, s)`` is
``0 + s z`` of the same standard normal z, so the values are those of ``normal``). Every
operation is float64, elementwise, in the order of the formulas: the bytes of a PNG depend
only on L, the response and the seed (tests/render/test_dataset.py compares them with the formulas
evaluated naively).
"""

from __future__ import annotations

import numpy as np

from omnisynth.render.spec_types import Response

SRGB_LINEAR_LIMIT = 0.0031308
"""IEC 61966-2-1: below this linear value the curve is the line 12.92 x."""

RESPONSE_BLOCK_PX = 1 << 20
"""Values the curve encodes at a time (its buffers: 9 B a value, a float64 and a mask)."""


def _srgb_encode_into(x: np.ndarray, out: np.ndarray, low: np.ndarray) -> None:
    """IEC 61966-2-1 of ``x`` into ``out`` (same shape): 12.92 x up to 0.0031308, else
    1.055 x^(1/2.4) - 0.055, with the mask ``low`` as its only other buffer."""
    np.maximum(x, SRGB_LINEAR_LIMIT, out=out)
    np.power(out, 1 / 2.4, out=out)
    out *= 1.055
    out -= 0.055
    np.less_equal(x, SRGB_LINEAR_LIMIT, out=low)
    np.multiply(x, 12.92, out=out, where=low)


def apply_response(linear: np.ndarray, response: Response, rng: np.random.Generator
                   ) -> np.ndarray:
    """Linear radiance (H, W, C) -> uint8 image (H, W, C) as described in the module.

    The arithmetic runs in place and the curve in bands of ``RESPONSE_BLOCK_PX`` values: at
    most three float64 (or int64) values per value are alive at once (72 B an RGB pixel, while
    the Poisson draw reads the rate and writes the electrons), instead of about 200 B."""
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
    flat = signal.reshape(-1)
    out = np.empty(flat.shape, dtype=np.uint8)
    block = max(1, min(RESPONSE_BLOCK_PX, flat.size))
    encoded = np.empty(block, dtype=np.float64)
    low = np.empty(block, dtype=bool)
    for start in range(0, flat.size, block):
        part = flat[start:start + block]
        enc = encoded[:part.size]
        if response.curve == "srgb":
            _srgb_encode_into(part, enc, low[:part.size])
        elif response.curve == "gamma":
            np.power(part, 1.0 / response.gamma, out=enc)
        else:
            enc[...] = part
        enc *= 255.0
        np.rint(enc, out=enc)  # np.round to 0 decimals is rint: half to even
        out[start:start + part.size] = enc
    return out.reshape(signal.shape)
