"""A camera's ``lens`` sub-table: vignetting, an aperture, a PSF (render/lens.py).

In any camera table (``[camera.lens]``, or ``lens = {...}`` / ``[cameras.lens]`` in a
``[[cameras]]`` entry); every key optional, and a camera without ``lens`` (or with an empty
one) renders as before, with the same EXR channels and run key:

* ``vignetting``: ``"none"`` (default), ``"cos4"``, or a list of 1 to
  :data:`~omnisynth.render.lens.MAX_POLYNOMIAL_TERMS` coefficients [a1, a2, ...] of
  V(theta) = 1 + a1 theta^2 + a2 theta^4 + ... (theta radians; each |a_k| <= 1e3), the lens's
  own relative illumination;
* ``aperture_radius``: R, metres, in [0, :data:`MAX_APERTURE_RADIUS_M`] (default 0: a
  pinhole, every ray from the projection centre);
* ``focus_distance``: F, metres, in (0, :data:`MAX_FOCUS_DISTANCE_M`]: the radius of the
  sphere in focus; required with R > 0 and refused without it;
* ``psf_sigma``: a list of 1 to MAX_POLYNOMIAL_TERMS coefficients [s0, s1, ...] of the
  Gaussian film blur sigma(theta) = s0 + s1 theta^2 + ... pixels (s0 in [0, MAX_PSF_SIGMA_PX],
  each other |s_k| <= 1e3; the sensor clips sigma to [0, MAX_PSF_SIGMA_PX]); pixels of the
  rendered image (``--resolution`` scales the intrinsics, not sigma).

dataset.json records a non-default lens in the camera record (``lens``: render/lens.py
Lens.record), the ``vignetting`` EXR layer where a camera has vignetting (``render.exr_channels``
lists it; every other dataset keeps its channels) and, with an aperture or a PSF, each
target's predicted ``blur`` in the frame records (render/lens.py: board_blur).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from omnisynth.core.reporting import shown
from omnisynth.render.lens import MAX_POLYNOMIAL_TERMS, MAX_PSF_SIGMA_PX, Lens
from omnisynth.render.spec_fields import SpecError, number_field, take_table

LENS_KEY = "lens"
"""The camera table's key of the sub-table (a camera parser passes it on as an extra key)."""
MAX_APERTURE_RADIUS_M = 0.05
"""Largest aperture radius: 5 cm, beyond any fisheye's entrance pupil (a few mm)."""
MAX_FOCUS_DISTANCE_M = 1e4
MAX_COEFFICIENT = 1e3
"""Bound on a polynomial coefficient's magnitude (theta^2k terms with theta <= pi: larger ones
are typos, and bounded values keep the polynomial finite in float32)."""


def _coefficients(value: Any, where: str, first: tuple[float, float] | None = None
                  ) -> tuple[float, ...]:
    """A list of 1..MAX_POLYNOMIAL_TERMS numbers, each |c| <= MAX_COEFFICIENT (the first in
    ``first`` = (lo, hi) where given)."""
    if not isinstance(value, list) or not 1 <= len(value) <= MAX_POLYNOMIAL_TERMS:
        raise SpecError(f"{where}: must be a list of 1 to {MAX_POLYNOMIAL_TERMS} numbers, got "
                        f"{shown(value)}")
    out = []
    for k, c in enumerate(value):
        lo, hi = first if first is not None and k == 0 else (-MAX_COEFFICIENT, MAX_COEFFICIENT)
        out.append(number_field(c, f"{where}[{k}]", lo, hi))
    return tuple(out)


def parse_lens(table: Mapping[str, Any], where: str = "camera") -> Lens:
    """The lens of a camera table (its ``lens`` key; the default Lens where there is none);
    SpecError naming ``where.lens.<field>`` and its range otherwise."""
    if LENS_KEY not in table:
        return Lens()
    where = f"{where}.{LENS_KEY}"
    t = take_table(table[LENS_KEY], where, {"vignetting": "none", "aperture_radius": 0.0,
                                            "focus_distance": None, "psf_sigma": None})
    raw = t["vignetting"]
    if isinstance(raw, list):
        mode, coefficients = "polynomial", _coefficients(raw, f"{where}.vignetting")
    elif raw in ("none", "cos4"):
        mode, coefficients = raw, ()
    else:
        raise SpecError(f'{where}.vignetting: must be "none", "cos4" or a list of 1 to '
                        f"{MAX_POLYNOMIAL_TERMS} coefficients [a1, a2, ...] of 1 + a1 theta^2 + "
                        f"a2 theta^4 + ..., got {shown(raw)}")
    radius = number_field(t["aperture_radius"], f"{where}.aperture_radius", 0.0,
                          MAX_APERTURE_RADIUS_M)
    focus = 0.0
    if radius > 0.0:
        if t["focus_distance"] is None:
            raise SpecError(f"{where}.focus_distance: required with aperture_radius > 0 (m, in "
                            f"(0, {MAX_FOCUS_DISTANCE_M:g}])")
        focus = number_field(t["focus_distance"], f"{where}.focus_distance", 0.0,
                             MAX_FOCUS_DISTANCE_M, lo_open=True)
    elif t["focus_distance"] is not None:
        raise SpecError(f"{where}.focus_distance: only with aperture_radius > 0 (a pinhole is in "
                        "focus everywhere)")
    psf = () if t["psf_sigma"] is None else _coefficients(t["psf_sigma"], f"{where}.psf_sigma",
                                                           (0.0, MAX_PSF_SIGMA_PX))
    return Lens(vignetting=mode, vignetting_coefficients=coefficients, aperture_radius=radius,
                focus_distance=focus, psf_sigma=psf)
