"""Camera response: linear radiance -> 8-bit image values, with seeded sensor noise.

For linear radiance L (the EXR's R, G, B) and a :class:`render.spec.Response`:

    e = exposure * L                                  exposed signal, 1.0 = full well
    e' = (Poisson(full_well * e) + N(0, read_noise)) / full_well      if noise is set
    c = curve(clip(e', 0, 1))                         sRGB (IEC 61966-2-1), x^(1/gamma) or x
    value = round(255 c)                              uint8

The EXR keeps the noiseless linear radiance; only the PNG carries the response.
"""

from __future__ import annotations

import numpy as np

from omnisynth.render.spec import Response


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1: 12.92 x below 0.0031308, else 1.055 x^(1/2.4) - 0.055."""
    return np.where(linear <= 0.0031308, 12.92 * linear,
                    1.055 * np.power(np.maximum(linear, 0.0031308), 1 / 2.4) - 0.055)


def apply_response(linear: np.ndarray, response: Response, rng: np.random.Generator
                   ) -> np.ndarray:
    """Linear radiance (H, W, C) -> uint8 image (H, W, C) as described in the module.

    The arithmetic runs in place and the curve in bands of ``RESPONSE_BLOCK_PX`` values, so a
    4096x4096 frame needs about 56 B a pixel here instead of about 200; the operations and
    their order are those of the formulas, so the bytes are the same as computed at once."""
    signal = np.multiply(np.asarray(linear, dtype=np.float64), response.exposure)
    if response.noise is not None:
        rate = np.clip(signal, 0.0, None)
        rate *= response.noise.full_well
        electrons = rng.poisson(rate)
        del rate
        signal = rng.normal(0.0, response.noise.read_noise, size=signal.shape)
        signal += electrons  # Poisson(full_well e) + N(0, read_noise), as electrons + noise
        del electrons
        signal /= response.noise.full_well
    np.clip(signal, 0.0, 1.0, out=signal)
    flat = signal.reshape(-1)
    out = np.empty(flat.shape, dtype=np.uint8)
    for start in range(0, flat.size, RESPONSE_BLOCK_PX):
        part = flat[start:start + RESPONSE_BLOCK_PX]
        if response.curve == "srgb":
            encoded = srgb_encode(part)
        elif response.curve == "gamma":
            encoded = np.power(part, 1.0 / response.gamma)
        else:
            encoded = part
        out[start:start + part.size] = np.round(encoded * 255.0).astype(np.uint8)
    return out.reshape(signal.shape)


RESPONSE_BLOCK_PX = 1 << 20
"""Values the curve encodes at a time (its temporaries: about 40 B a value)."""
