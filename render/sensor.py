"""Mitsuba 3 sensor plugin ``omnidir``: every camera model of the registry, rendered exactly.

Every film sample is lifted to its ray by the model's own array-generic lift (``LIFT`` of its
class in :mod:`omnisynth.render.cameras`: ``unified.lift_pixel`` for the unified model,
``lift`` of ``ucm.py``, ``eucm.py``, ``double_sphere.py``,
``kannala_brandt.py``, ``pinhole_radtan8.py``), the very function the model's numpy
``unproject`` calls (no look-up tables, no resampling): a rendered pixel shows exactly what the
model says it shows, and the sensor's zero-weight pixels are exactly the pixels the model
cannot lift (the EXR ``valid`` layer). The lift runs in Dr.Jit's float32; its Newton counts,
residual tolerances (pixels) and validity tests are the numpy side's.

.. list-table:: Parameters
   :header-rows: 1

   * - name
     - type
     - meaning
   * - ``model``
     - string
     - the registry name (default ``"omnidir"``): ``omnidir``, ``ucm``, ``ds``, ``kb4``,
       ``eucm``, ``pinhole_radtan8``; the model's parameters follow, by their registry names
       (``PARAMETER_NAMES``), pixels of the film's full size, OpenCV's pixel convention
       ((0, 0) is the centre of the top-left pixel)
   * - ``omnidir``: ``fu``, ``fv``, ``xi`` (required); ``s``, ``u0``, ``v0``, ``k1``,
       ``k2``, ``p1``, ``p2``
     - float
     - Mei / cv2.omnidir: focal lengths > 0, xi >= 0 (0 pinhole, > 1 fisheye), skew and
       distortion (default 0)
   * - ``ucm``: ``fx``, ``fy``, ``alpha`` (required); ``cx``, ``cy``
     - float
     - basalt's unified model: fx, fy > 0, alpha in [0, 1)
   * - ``ds``: ``fx``, ``fy``, ``xi``, ``alpha`` (required); ``cx``, ``cy``
     - float
     - double sphere: fx, fy > 0, xi in (-1, 1], alpha in [0, 1]
   * - ``kb4``: ``fx``, ``fy`` (required); ``cx``, ``cy``, ``k1`` .. ``k4``
     - float
     - Kannala-Brandt (cv2.fisheye, beyond 90 degrees as basalt): fx, fy > 0, k default 0
   * - ``eucm``: ``fx``, ``fy``, ``alpha`` (required); ``cx``, ``cy``, ``beta``
     - float
     - enhanced unified: fx, fy > 0, alpha in [0, 1], beta > 0 (default 1)
   * - ``pinhole_radtan8``: ``fx``, ``fy`` (required); ``cx``, ``cy``, ``k1``, ``k2``,
       ``p1``, ``p2``, ``k3``, ``k4``, ``k5``, ``k6``
     - float
     - OpenCV's rational model (radial-tangential: k3 .. k6 = 0): fx, fy > 0, terms default 0
   * - the principal point (``u0``, ``v0`` or ``cx``, ``cy``)
     - float
     - default: the image centre, W/2 - 0.5, H/2 - 0.5
   * - ``to_world``
     - transform
     - camera-to-world, Mitsuba's ``look_at`` convention (x left, y up, z forward), as for
       the built-in ``perspective`` sensor; the plugin lifts in the OpenCV frame (x right,
       y down, z forward) and flips x and y before applying it
   * - ``film``, ``sampler``, ``shutter_open``, ``shutter_close``
     - \\
     - as for every Mitsuba sensor; a film crop window works (intrinsics stay those of the
       full film)

Parameters are validated by the model's own class (the message names the parameter and its
range; a missing one, another model's parameter or an unknown model is one line too).
:func:`plugin_properties` gives the dictionary entries for a camera of the registry.

A film sample ``p`` in [0, 1]^2 of the crop window becomes the OpenCV pixel
``u = p_x Wc + ox - 0.5``, ``v = p_y Hc + oy - 0.5`` (crop size Wc x Hc, offset ox, oy).
Pixels outside the model's valid region (outside the image circle, beyond a fold, or where an
iterative undistortion does not converge to its residual tolerance) get weight 0 and
``maxt = 0``: zero radiance, no hit, AOVs 0. Rays start at the projection centre (no near
clip), so the ``depth`` AOV is the Euclidean distance to the centre.

**Lens** (render/lens.py, render/lens_sensor.py; entries ``lens_*``: lens.lens_properties,
none by default, when the kernel is the one it always was): the film position is jittered by
the PSF's Gaussian of sigma(theta) px before the lift, the ray starts on the thin lens's pupil
disc (radius R perpendicular to the chief ray, aiming at the chief ray's point at distance F;
the aperture sample is drawn only for R > 0) and its weight is the vignetting V(theta) of the
chief ray. Within :meth:`chief_rays` (the geometry pass) the rays are the pinhole's.

**Time** (rolling shutter, motion blur, a time offset: render/spec_cameras.py). By default the
sensor is at ``to_world`` for every ray (the kernel is the one it always was). After
:meth:`set_pose_table` (render/scene.py: PoseTable, one a frame, from the trajectory's spline)
each ray takes its own pose: the film sample's pixel row r = floor(p_y Hc + oy) (a real sensor
exposes whole rows, so every sample of a pixel shares its row's time; at a pixel centre the
row is the integer v) and Mitsuba's time sample s (``time`` of sample_ray: with
``shutter_open`` 0 and ``shutter_close`` 1 the integrator draws it uniformly in [0, 1); the
geometry pass passes 0.5, the mid-exposure chief ray) give the table coordinate
c = r row_step + s exposure_steps, and the pose is the table's samples k = floor(c) and k + 1
blended by w = c - k: position linearly, rotation by the normalised blend of the two
quaternions (nlerp). Row r of an instant rolling shutter is table sample r exactly (w = 0).
The table's rotation applies to the OpenCV ray directly (it is T_world_cam, OpenCV frame).

The parameters are ``mi.Float`` values exposed by ``traverse``: they can be changed (and
differentiated) through ``mi.traverse`` without recompiling the kernel (what the lift derives
from them alone, such as a fold angle, is recomputed and validated in ``parameters_changed``;
a distortion term set on the ``omnidir`` model switches its undistortion on).
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
from typing import Any

import drjit as dr
import mitsuba as mi

from omnisynth.render.cameras import MODELS, CameraModelBase, CameraParameterError
from omnisynth.render.cameras.base import ArrayOps
from omnisynth.render.lens import Lens, lens_from_properties, lens_properties
from omnisynth.render.lens_sensor import SensorLens

PLUGIN_NAME = "omnidir"
DEFAULT_MODEL = "omnidir"
"""The model of a sensor without ``model``: the unified model, as before models were added."""
_DRJIT_OPS = ArrayOps(sqrt=dr.sqrt, where=dr.select, isfinite=dr.isfinite, maximum=dr.maximum,
                      atan2=dr.atan2, sin=dr.sin, cos=dr.cos, abs=dr.abs)
_ALL_PARAMETERS = frozenset(n for cls in MODELS.values() for n in cls.PARAMETER_NAMES)
_OMNIDIR_DISTORTION = ("k1", "k2", "p1", "p2")


def plugin_properties(camera: CameraModelBase, lens: Lens | None = None) -> dict[str, Any]:
    """The plugin's dictionary entries for ``camera`` (any registry model): ``type``,
    ``model`` and every parameter by its registry name, as a float, and ``lens``'s entries
    (render/lens.py: lens_properties; none for the default lens). The caller adds ``film``
    (``camera.width`` x ``camera.height``), ``to_world`` and ``sampler``."""
    return {"type": PLUGIN_NAME, "model": camera.MODEL,
            **{name: float(getattr(camera, name)) for name in camera.PARAMETER_NAMES},
            **(lens_properties(lens) if lens is not None else {})}


def principal_point_names(cls: type[CameraModelBase]) -> tuple[str, str]:
    """The names of a model's principal point: (u0, v0) for omnidir, (cx, cy) for the rest."""
    return ("u0", "v0") if "u0" in cls.PARAMETER_NAMES else ("cx", "cy")


def camera_from_properties(props: Any, width: int, height: int) -> CameraModelBase:
    """The registry camera the properties describe, validated by its class; ValueError with
    one line naming the model, the parameter and its range otherwise. ``props`` is a
    ``mi.Properties`` or a mapping; the principal point defaults to the image centre."""
    model = props.get("model", DEFAULT_MODEL)
    if not isinstance(model, str) or model not in MODELS:
        raise ValueError(f"{PLUGIN_NAME} sensor: model: unknown {model!r}; known: "
                         f"{', '.join(MODELS)}")
    cls = MODELS[model]
    where = f"{PLUGIN_NAME} sensor (model {model!r})"
    names = cls.PARAMETER_NAMES
    foreign = sorted(n for n in _ALL_PARAMETERS - set(names) if n in props)
    if foreign:
        raise ValueError(f"{where}: parameter(s) {', '.join(foreign)} not of this model; its "
                         f"parameters: {', '.join(names)}")
    defaults = {f.name: f.default for f in dataclasses.fields(cls)
                if f.default is not dataclasses.MISSING}
    pu, pv = principal_point_names(cls)
    defaults.update({pu: width / 2 - 0.5, pv: height / 2 - 0.5})
    missing = [n for n in names if n not in props and n not in defaults]
    if missing:
        raise ValueError(f"{where}: missing parameter(s) {', '.join(missing)} (required: "
                         f"{', '.join(n for n in names if n not in defaults)})")
    values = {n: props.get(n) if n in props else defaults[n] for n in names}
    try:
        return cls(width=width, height=height, **values)
    except CameraParameterError as error:
        raise ValueError(f"{where}: {str(error).removeprefix('camera.')}") from None


def _opaque(value: float) -> Any:
    """A float as the variant's ``mi.Float``: opaque under a JIT (a value the kernel reads,
    not a literal it is compiled with), a Python float in scalar variants."""
    return dr.opaque(mi.Float, value) if dr.is_jit_v(mi.Float) else mi.Float(value)


def _value(x: Any) -> float:
    """A parameter's current value as a Python float (scalar or size-1 JIT array)."""
    return float(dr.detach(x)[0]) if dr.is_array_v(x) else float(x)


class _OmnidirMethods:
    """The sensor's methods; :func:`_sensor_class` copies them into a subclass of the active
    variant's ``mi.Sensor`` (a Python sensor must subclass that very class, and nanobind
    allows a single base), which it stores as ``_base``."""

    _base: type

    def __init__(self, props: mi.Properties) -> None:
        self._base.__init__(self, props)
        size = self.film().size()
        camera = camera_from_properties(props, int(size[0]), int(size[1]))
        self.model = camera.MODEL
        self._cls = type(camera)
        self._params = {n: _opaque(getattr(camera, n)) for n in camera.PARAMETER_NAMES}
        self._set_constants(camera)
        lens = lens_from_properties(props)
        self._lens = None if lens.trivial else SensorLens(lens, _DRJIT_OPS, _opaque)
        self.m_needs_sample_3 = lens.has_aperture  # the aperture sample: only for R > 0
        self._chief = False
        self._table: dict[str, Any] | None = None

    def _set_constants(self, camera: CameraModelBase) -> None:
        """The lift's parameter-only quantities (``LIFT_CONSTANTS``): flags stay Python bools
        (they decide what the kernel evaluates), numbers become opaque ``mi.Float``."""
        self._constants = {k: v if isinstance(v, bool) else _opaque(v)
                           for k, v in self._cls.LIFT_CONSTANTS(camera.to_dict()).items()}

    def set_pose_table(self, positions: Any, quaternions: Any, row_step: float,
                       exposure_steps: float) -> None:
        """Give each ray its own pose (module docstring, **Time**): ``positions`` (K, 3) m and
        ``quaternions`` (K, 4) (w, x, y, z) of T_world_cam (OpenCV frame) at the table's K >= 2
        samples; a ray of row r and time sample s is at table coordinate r ``row_step`` + s
        ``exposure_steps``. The arrays are Dr.Jit variables, not literals: every frame of one
        size runs the same kernel."""
        import numpy as np

        positions = np.ascontiguousarray(positions, dtype=np.float32)
        quaternions = np.ascontiguousarray(quaternions, dtype=np.float32)
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) < 2 or \
                quaternions.shape != (len(positions), 4):
            raise ValueError(f"{PLUGIN_NAME} sensor: pose table: positions (K, 3) and "
                             f"quaternions (K, 4) with K >= 2, got {positions.shape} and "
                             f"{quaternions.shape}")
        self._table = {"p": mi.Float(positions.ravel()), "q": mi.Float(quaternions.ravel()),
                       "last": len(positions) - 2, "row_step": _opaque(row_step),
                       "exposure_steps": _opaque(exposure_steps)}

    def _table_pose(self, row: mi.Float, time: mi.Float) -> tuple[mi.Point3f, mi.Vector4f]:
        """The pose table's origin and rotation (module docstring) at a row and time sample."""
        table = self._table
        assert table is not None
        c = row * table["row_step"] + time * table["exposure_steps"]
        k = mi.UInt32(dr.clip(dr.floor(c), 0, table["last"]))
        w = c - mi.Float(k)
        p0 = dr.gather(mi.Point3f, table["p"], k)
        p1 = dr.gather(mi.Point3f, table["p"], k + 1)
        q0 = dr.gather(mi.Vector4f, table["q"], k)
        q1 = dr.gather(mi.Vector4f, table["q"], k + 1)
        q = dr.normalize(dr.fma(q1 - q0, w, q0))
        return dr.fma(p1 - p0, w, p0), q

    @contextlib.contextmanager
    def chief_rays(self) -> Iterator[Any]:
        """Within it, rays traced are the pinhole chief rays (no PSF, aperture or vignetting:
        **Lens**); the geometry pass (render/geometry_pass.py) traces in it."""
        before, self._chief = self._chief, True
        try:
            yield self
        finally:
            self._chief = before

    # -- the projection -------------------------------------------------------------------

    def lift_pixel(self, u: mi.Float, v: mi.Float) -> tuple[mi.Vector3f, mi.Bool]:
        """OpenCV pixel (u, v) -> unit ray in the OpenCV camera frame and validity."""
        rx, ry, rz, valid = self._cls.LIFT(u, v, self._params, self._constants, _DRJIT_OPS)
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
        lens = None if self._chief else self._lens  # **Lens**: PSF, thin lens, vignetting
        if lens is not None:
            u, v = lens.jitter(self.lift_pixel, u, v, position_sample)
        d_cv, valid = self.lift_pixel(u, v)
        valid &= active
        offset = importance = None
        if lens is not None:
            d_cv, offset, importance = lens.ray(d_cv, aperture_sample)
        if self._table is not None:
            row = dr.clip(dr.floor(position_sample.y * crop_size.y + crop_offset.y), 0,
                          film.size().y - 1)
            origin, rotation = self._table_pose(row, time)
            if offset is not None:
                origin = origin + _rotate(rotation, offset)
            direction = dr.normalize(_rotate(rotation, d_cv))
            return self._ray(origin, direction, time, wavelength_sample, valid, importance)
        # OpenCV frame (x right, y down) -> Mitsuba look_at frame (x left, y up)
        d_local = mi.Vector3f(-d_cv.x, -d_cv.y, d_cv.z)
        to_world = self.world_transform()
        wavelengths, weight = _sample_wavelengths(wavelength_sample, valid)
        origin = mi.Point3f(to_world.translation())
        if offset is not None:  # the pupil point, OpenCV -> look_at frame -> world
            origin = origin + to_world @ mi.Vector3f(-offset.x, -offset.y, offset.z)
        direction = dr.normalize(to_world @ d_local)
        if importance is not None:
            weight = weight * importance
        return self._finish_ray(origin, direction, time, wavelengths, weight, valid)

    def _ray(self, origin: mi.Point3f, direction: mi.Vector3f, time: mi.Float,
             wavelength_sample: mi.Float, valid: mi.Bool, importance: Any = None
             ) -> tuple[mi.Ray3f, mi.Spectrum]:
        """The ray and its weight (times ``importance``, the vignetting, where given) from an
        origin and a unit direction (world)."""
        wavelengths, weight = _sample_wavelengths(wavelength_sample, valid)
        if importance is not None:
            weight = weight * importance
        return self._finish_ray(origin, direction, time, wavelengths, weight, valid)

    @staticmethod
    def _finish_ray(origin: mi.Point3f, direction: mi.Vector3f, time: mi.Float,
                    wavelengths: Any, weight: Any, valid: mi.Bool
                    ) -> tuple[mi.Ray3f, mi.Spectrum]:
        """Ray3f (maxt 0 where invalid) and the weight (0 where invalid)."""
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
        """Expose the model's parameters (differentiable) besides the base sensor's."""
        self._base.traverse(self, callback)
        for name, value in self._params.items():
            callback.put(name, value, mi.ParamFlags.Differentiable)

    def parameters_changed(self, keys: list[str] | None = None) -> None:
        """Parameters set through ``traverse``: on ``omnidir`` a distortion term switches the
        undistortion on (nothing is read back: the kernel stays the same); on the other
        models the camera is validated again and the lift's constants recomputed."""
        self._base.parameters_changed(self, keys or [])
        changed = {k.rsplit(".", 1)[-1] for k in keys or []} & set(self._params)
        if not changed:
            return
        if self.model == "omnidir":
            if changed & set(_OMNIDIR_DISTORTION):
                self._constants["has_distortion"] = True
            return
        size = self.film().size()
        values = {n: _value(v) for n, v in self._params.items()}
        camera = camera_from_properties({"model": self.model, **values}, int(size[0]),
                                        int(size[1]))
        self._set_constants(camera)

    def to_string(self) -> str:
        """The model, its parameters and the film."""
        values = ", ".join(f"{n}={v}" for n, v in self._params.items())
        return f"OmnidirSensor[model={self.model}, {values}, film={self.film()}]"


def _rotate(q: mi.Vector4f, d: mi.Vector3f) -> mi.Vector3f:
    """A unit quaternion q = (w, x, y, z) applied to d: d + 2 w (u x d) + 2 u x (u x d),
    u = (x, y, z)."""
    u = mi.Vector3f(q.y, q.z, q.w)
    t = 2.0 * dr.cross(u, d)
    return d + q.x * t + dr.cross(u, t)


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

