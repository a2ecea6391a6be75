"""Mitsuba 3 sensor plugin ``omnidir``: the unified sphere (Mei / OpenCV omnidir) camera.

Every film sample is lifted to its ray by :func:`omnisynth.render.cameras.unified.lift_pixel`
(no look-up tables, no resampling), the very function :meth:`UnifiedCamera.unproject` calls: a
rendered pixel shows exactly what the model says it shows, and the sensor's zero-weight pixels
are exactly the pixels the model cannot lift (the EXR ``valid`` layer).

.. list-table:: Parameters
   :header-rows: 1

   * - name
     - type
     - meaning
   * - ``fu``, ``fv``
     - float
     - generalised focal lengths in pixels of the film's full size (> 0; required)
   * - ``s``
     - float
     - skew in pixels (default 0)
   * - ``u0``, ``v0``
     - float
     - principal point in pixels, OpenCV convention: (0, 0) is the centre of the top-left
       pixel (default: the image centre, W/2 - 0.5, H/2 - 0.5)
   * - ``xi``
     - float
     - sphere-centre offset, >= 0 (required): 0 pinhole, > 1 fisheye
   * - ``k1``, ``k2``, ``p1``, ``p2``
     - float
     - radial and tangential distortion on the normalised plane (default 0)
   * - ``to_world``
     - transform
     - camera-to-world, Mitsuba's ``look_at`` convention (x left, y up, z forward), as for
       the built-in ``perspective`` sensor; the plugin lifts in the OpenCV frame (x right,
       y down, z forward) and flips x and y before applying it
   * - ``film``, ``sampler``, ``shutter_open``, ``shutter_close``
     - \\
     - as for every Mitsuba sensor; a film crop window works (intrinsics stay those of the
       full film)

A film sample ``p`` in [0, 1]^2 of the crop window becomes the OpenCV pixel
``u = p_x Wc + ox - 0.5``, ``v = p_y Hc + oy - 0.5`` (crop size Wc x Hc, offset ox, oy).
Pixels outside the valid region (outside the image circle for xi > 1, or where the
undistortion does not converge within ``NEWTON_ITERATIONS`` steps to ``RESIDUAL_TOLERANCE_PX``,
or where the distortion folds) get weight 0 and ``maxt = 0``: zero radiance, no hit, AOVs 0.
Rays start at the projection centre (no near clip), so the ``depth`` AOV is the Euclidean
distance to the centre.

The intrinsics are ``mi.Float`` values exposed by ``traverse``: they can be changed (and
differentiated) through ``mi.traverse`` without recompiling the kernel.
"""

from __future__ import annotations

from typing import Any

import drjit as dr
import mitsuba as mi

from omnisynth.render.cameras.unified import INTRINSIC_NAMES, ArrayOps, lift_pixel

PLUGIN_NAME = "omnidir"
_REQUIRED = ("fu", "fv", "xi")
_DRJIT_OPS = ArrayOps(sqrt=dr.sqrt, where=dr.select, isfinite=dr.isfinite, maximum=dr.maximum)


class _OmnidirMethods:
    """The sensor's methods; :func:`_sensor_class` copies them into a subclass of the active
    variant's ``mi.Sensor`` (a Python sensor must subclass that very class, and nanobind
    allows a single base), which it stores as ``_base``."""

    _base: type

    def __init__(self, props: mi.Properties) -> None:
        self._base.__init__(self, props)
        missing = [n for n in _REQUIRED if n not in props]
        if missing:
            raise ValueError(f"omnidir sensor: missing parameter(s) {', '.join(missing)}")
        size = self.film().size()
        defaults = {"s": 0.0, "u0": size[0] / 2 - 0.5, "v0": size[1] / 2 - 0.5,
                    "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0}
        values = {n: float(props.get(n, defaults.get(n, 0.0))) for n in INTRINSIC_NAMES}
        for name in ("fu", "fv"):
            if not values[name] > 0.0:
                raise ValueError(f"omnidir sensor: {name} must be > 0 pixels, got "
                                 f"{values[name]}")
        if not values["xi"] >= 0.0:
            raise ValueError(f"omnidir sensor: xi must be >= 0, got {values['xi']}")
        self.has_distortion = any(values[n] != 0.0 for n in ("k1", "k2", "p1", "p2"))
        for name, value in values.items():
            setattr(self, name, dr.opaque(mi.Float, value) if dr.is_jit_v(mi.Float)
                    else mi.Float(value))
        self.m_needs_sample_3 = False

    # -- the projection -------------------------------------------------------------------

    def lift_pixel(self, u: mi.Float, v: mi.Float) -> tuple[mi.Vector3f, mi.Bool]:
        """OpenCV pixel (u, v) -> unit ray in the OpenCV camera frame and validity."""
        intrinsics = {n: getattr(self, n) for n in INTRINSIC_NAMES}
        rx, ry, rz, valid = lift_pixel(u, v, intrinsics, self.has_distortion, _DRJIT_OPS)
        return mi.Vector3f(rx, ry, rz), valid

    def sample_ray(self, time: mi.Float, wavelength_sample: mi.Float,
                   position_sample: mi.Point2f, aperture_sample: mi.Point2f,
                   active: mi.Bool = True) -> tuple[mi.Ray3f, mi.Spectrum]:
        """The ray through film sample ``position_sample`` (see the module docstring)."""
        film = self.film()
        crop_size = mi.ScalarVector2f(film.crop_size())
        crop_offset = mi.ScalarVector2f(film.crop_offset())
        u = position_sample.x * crop_size.x + crop_offset.x - 0.5
        v = position_sample.y * crop_size.y + crop_offset.y - 0.5
        d_cv, valid = self.lift_pixel(u, v)
        valid &= active
        # OpenCV frame (x right, y down) -> Mitsuba look_at frame (x left, y up)
        d_local = mi.Vector3f(-d_cv.x, -d_cv.y, d_cv.z)
        to_world = self.world_transform()
        wavelengths, weight = _sample_wavelengths(wavelength_sample, valid)
        origin = mi.Point3f(to_world.translation())
        direction = dr.normalize(to_world @ d_local)
        if wavelengths is None:
            ray = mi.Ray3f(origin, direction, time)
        else:
            ray = mi.Ray3f(origin, direction, time, wavelengths)
        ray.maxt = dr.select(valid, dr.inf, 0.0)
        return ray, dr.select(valid, weight, 0.0)

    # -- what the trampoline requires of every sensor ---------------------------------------

    def bbox(self) -> mi.ScalarBoundingBox3f:
        """The projection centre (a point)."""
        p = self.world_transform().translation()
        return mi.ScalarBoundingBox3f(mi.ScalarPoint3f(dr.slice(p)) if dr.is_jit_v(mi.Float)
                                      else mi.ScalarPoint3f(p))

    def eval(self, si: Any, active: Any = True) -> None:
        """Not implemented (direct sampling): raises NotImplementedError."""
        _no_direct_sampling("eval")

    def sample_direction(self, it: Any, sample: Any, active: Any = True) -> None:
        """Not implemented (direct sampling): raises NotImplementedError."""
        _no_direct_sampling("sample_direction")

    def pdf_direction(self, it: Any, ds: Any, active: Any = True) -> None:
        """Not implemented (direct sampling): raises NotImplementedError."""
        _no_direct_sampling("pdf_direction")

    def eval_direction(self, it: Any, ds: Any, active: Any = True) -> None:
        """Not implemented (direct sampling): raises NotImplementedError."""
        _no_direct_sampling("eval_direction")

    def sample_position(self, time: Any, sample: Any, active: Any = True) -> None:
        """Not implemented (direct sampling): raises NotImplementedError."""
        _no_direct_sampling("sample_position")

    def pdf_position(self, ps: Any, active: Any = True) -> None:
        """Not implemented (direct sampling): raises NotImplementedError."""
        _no_direct_sampling("pdf_position")

    def traverse(self, callback: Any) -> None:
        """Expose the intrinsics (differentiable) besides the base sensor's parameters."""
        self._base.traverse(self, callback)
        for name in INTRINSIC_NAMES:
            callback.put(name, getattr(self, name), mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys: list[str] | None = None) -> None:
        """A distortion term set through ``traverse`` switches the undistortion on."""
        self._base.parameters_changed(self, keys or [])
        if keys:
            self.has_distortion = self.has_distortion or any(
                k in ("k1", "k2", "p1", "p2") for k in keys)

    def to_string(self) -> str:
        """The intrinsics and the film."""
        values = ", ".join(f"{n}={getattr(self, n)}" for n in INTRINSIC_NAMES)
        return f"OmnidirSensor[{values}, film={self.film()}]"


def _sensor_class() -> type:
    """The sensor class for the active variant: the methods above on that ``mi.Sensor``."""
    methods = {k: v for k, v in vars(_OmnidirMethods).items()
               if k not in ("__dict__", "__weakref__")}
    return type("OmnidirSensor", (mi.Sensor,), {**methods, "_base": mi.Sensor})


def _sample_wavelengths(wavelength_sample: mi.Float, active: mi.Bool) -> tuple[Any, Any]:
    """RGB/mono variants carry no wavelengths; spectral ones sample the visible range."""
    if mi.is_spectral:
        return mi.sample_rgb_spectrum(mi.sample_shifted(wavelength_sample))
    return None, mi.Spectrum(1.0)


def _no_direct_sampling(name: str) -> None:
    raise NotImplementedError(
        f"omnidir sensor: {name} (direct sampling of the sensor, used by light tracers such as "
        "'ptracer') is not implemented; use a path or aov integrator"
    )


_registered: set[str] = set()


def register() -> None:
    """Register ``omnidir`` for the active Mitsuba variant (idempotent per variant)."""
    variant = mi.variant()
    if variant is None:
        raise RuntimeError("call mitsuba.set_variant(...) before omnisynth.render.register()")
    if variant in _registered:
        return
    cls = _sensor_class()
    mi.register_sensor(PLUGIN_NAME, lambda props: cls(props))
    _registered.add(variant)

