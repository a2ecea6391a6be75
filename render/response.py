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
    """Linear radiance (H, W, C) -> uint8 image (H, W, C) as described in the module."""
    signal = response.exposure * np.asarray(linear, dtype=np.float64)
    if response.noise is not None:
        electrons = rng.poisson(np.clip(signal, 0.0, None) * response.noise.full_well)
        electrons = electrons + rng.normal(0.0, response.noise.read_noise, size=signal.shape)
        signal = electrons / response.noise.full_well
    signal = np.clip(signal, 0.0, 1.0)
    if response.curve == "srgb":
        encoded = srgb_encode(signal)
    elif response.curve == "gamma":
        encoded = np.power(signal, 1.0 / response.gamma)
    else:
        encoded = signal
    return np.round(encoded * 255.0).astype(np.uint8)
