"""The omnidir sensor's lens (render/sensor.py): render/lens.py's formulas in Dr.Jit.

:class:`SensorLens` holds a :class:`~omnisynth.render.lens.Lens`'s numbers as opaque
``mi.Float`` (a kernel reads them; changing the lens does not recompile it) and applies, per film
sample (render/lens.py's module docstring gives the formulas):

1. :meth:`SensorLens.jitter`: the PSF, the OpenCV pixel (u, v) moved by sigma(theta) (g1, g2)
   pixels, theta of the unjittered sample's chief ray (one extra lift), (g1, g2) standard
   normal by Box-Muller from two uniforms that TEA (``mi.sample_tea_32``, 4 rounds) hashes
   from the film sample's float32 bits (the sampler's own stream gives a sensor no extra
   dimensions: an independent sampler's film sample is random in its every bit, and the hash
   decorrelates the pair from the position);
2. :meth:`SensorLens.ray`: the thin lens's origin offset and direction (aperture sample of
   Mitsuba's sampler, drawn only when ``m_needs_sample_3``, set where R > 0) and the
   vignetting weight V(theta) of the chief ray.

Mitsuba is imported by the caller (the sensor); this module imports it lazily.
"""

from __future__ import annotations

from typing import Any

from omnisynth.render.lens import (
    Lens,
    field_angle,
    gaussian_pair,
    psf_sigma,
    thin_lens,
    vignetting,
)


class SensorLens:
    """A lens, ready for the sensor's kernel (module docstring); ``ops`` is the sensor's
    ArrayOps of Dr.Jit, ``opaque`` its float -> opaque ``mi.Float``."""

    def __init__(self, lens: Lens, ops: Any, opaque: Any) -> None:
        self.lens = lens
        self.ops = ops
        self._vignetting = tuple(opaque(a) for a in lens.vignetting_coefficients)
        self._psf = tuple(opaque(s) for s in lens.psf_sigma)
        self._radius = opaque(lens.aperture_radius)
        self._focus = opaque(lens.focus_distance)

    def jitter(self, lift: Any, u: Any, v: Any, position_sample: Any) -> tuple[Any, Any]:
        """(u, v) + sigma(theta) (g1, g2) (pixels; unchanged without a PSF). ``lift(u, v)`` is
        the sensor's lift to (unit ray, valid)."""
        if not self.lens.has_psf:
            return u, v
        import drjit as dr
        import mitsuba as mi

        d, _ = lift(u, v)
        sigma = psf_sigma(field_angle(d.x, d.y, d.z, self.ops), self._psf, self.ops)
        bits_x = dr.reinterpret_array(mi.UInt32, position_sample.x)
        bits_y = dr.reinterpret_array(mi.UInt32, position_sample.y)
        h1, h2 = mi.sample_tea_32(bits_x, bits_y)
        scale = 2.0 ** -32
        g1, g2 = gaussian_pair(mi.Float(h1) * scale, mi.Float(h2) * scale, dr.log, self.ops)
        return dr.fma(sigma, g1, u), dr.fma(sigma, g2, v)

    def ray(self, d: Any, aperture_sample: Any) -> tuple[Any, Any, Any]:
        """(direction, origin offset or None, weight or None) in the OpenCV camera frame for
        the chief ray ``d`` (unit ``mi.Vector3f``): the thin lens's (None offset for a
        pinhole) and V(theta) (None without vignetting)."""
        import mitsuba as mi

        weight = None
        if self.lens.has_vignetting:
            weight = vignetting(field_angle(d.x, d.y, d.z, self.ops), self.lens.vignetting,
                                self._vignetting, self.ops)
        if not self.lens.has_aperture:
            return d, None, weight
        (ox, oy, oz), (wx, wy, wz) = thin_lens(d.x, d.y, d.z, aperture_sample.x,
                                               aperture_sample.y, self._radius, self._focus,
                                               self.ops)
        return mi.Vector3f(wx, wy, wz), mi.Vector3f(ox, oy, oz), weight
