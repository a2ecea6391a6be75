"""What every camera model of the registry shares: validated parameters, pixel grids, the image.

A model is a frozen dataclass whose fields are ``width``, ``height`` (pixels) and its
parameters (``PARAMETER_NAMES`` gives their order in ``params()`` and ``from_params``, which
solvers use; the dataclass may list fields with defaults last); it provides

    project(points (..., 3), camera frame, metres)  -> pixels (..., 2), valid (...)
    unproject(pixels (..., 2))                      -> unit rays (..., 3), valid (...)

with invalid entries NaN and never an exception. Pixels follow OpenCV: (0, 0) is the centre of
the top-left pixel; the camera frame is OpenCV's (x right, y down, z forward).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any, ClassVar, Self

import numpy as np


@dataclass(frozen=True)
class ArrayOps:
    """The array library of a caller, for the models' array-generic lifts (one rule for the
    numpy classes, in float64, and the Mitsuba sensor, in Dr.Jit's float32): numpy's
    functions in :data:`NUMPY_OPS`, Dr.Jit's in ``render/sensor.py``. Only these functions,
    the arithmetic operators and comparisons combined with ``&`` and ``|`` are used there."""

    sqrt: Callable
    where: Callable  # where(condition, a, b): numpy.where, drjit.select
    isfinite: Callable
    maximum: Callable
    atan2: Callable  # atan2(y, x), radians
    sin: Callable
    cos: Callable
    abs: Callable


NUMPY_OPS = ArrayOps(sqrt=np.sqrt, where=np.where, isfinite=np.isfinite, maximum=np.maximum,
                     atan2=np.arctan2, sin=np.sin, cos=np.cos, abs=np.abs)
"""numpy's :class:`ArrayOps`: what the numpy classes lift with."""

Array = Any
"""A numpy array, a Python float or a Dr.Jit array: the array-generic functions take any."""


class CameraParameterError(ValueError):
    """A camera parameter is outside its allowed range; the message names the field."""


def short_integer(value: Any) -> str:
    """``repr(value)``, but an integer of 13 digits or more as ``d.dde+N`` (exact digits; a
    Python int of any size, which float formatting cannot take beyond 1e308)."""
    if isinstance(value, bool) or not isinstance(value, int) or abs(value) < 10**12:
        return repr(value)
    digits = str(abs(value))
    return f"{'-' if value < 0 else ''}{digits[0]}.{digits[1:3]}e+{len(digits) - 1}"


def finite_number(where: str, value: Any) -> float:
    """``value`` as a float, or CameraParameterError naming ``where``. Only numbers (Python or
    NumPy integers and floats) are accepted: never a bool, and never a string, even one that
    reads as a number (a TOML ``"870.6"`` is a typo to report, not a value to guess)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise CameraParameterError(f"{where}: expected a number, got {value!r}")
    try:
        number = float(value)
    except OverflowError:  # an integer beyond the float range
        number = math.inf
    if not math.isfinite(number):
        raise CameraParameterError(f"{where}: must be a finite number, got "
                                   f"{short_integer(value)}")
    return number


MAX_IMAGE_SIZE = 65536
"""Largest image width or height, pixels: OpenEXR's and most sensors' practical limit, and far
beyond any fisheye camera (a 65536 x 65536 frame would need about 800 GiB to render)."""


def image_size(where: str, value: Any) -> int:
    """An image dimension: an integer in [1, MAX_IMAGE_SIZE] (pixels)."""
    if (isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer)
            or not 1 <= value <= MAX_IMAGE_SIZE):
        raise CameraParameterError(f"{where}: must be an integer in [1, {MAX_IMAGE_SIZE}] "
                                   f"(pixels), got {short_integer(value)}")
    return int(value)


class CameraModelBase:
    """Shared behaviour of the registry's frozen dataclasses (see the module docstring).

    Subclasses set ``MODEL`` (the registry name), ``PARAMETER_NAMES`` and ``POSITIVE`` (the
    focal lengths, which must be > 0), may add checks in ``_check``, and either set
    ``PROJECT`` / ``UNPROJECT`` to their module's ``project(params, points)`` /
    ``unproject(params, pixels)`` or override :meth:`project` / :meth:`unproject`.

    ``LIFT`` and ``LIFT_CONSTANTS`` are the model's one lift and validity rule, array-generic
    (:class:`ArrayOps`), which its numpy ``unproject`` (:func:`unproject_by_lift`, float64)
    and the Mitsuba sensor (``render/sensor.py``, Dr.Jit float32) both call:
    ``LIFT_CONSTANTS(values)`` takes the parameter values (name -> float) and returns what
    depends on them only (float64 numbers: image-circle bounds, fold angles; bools: which
    terms the lift evaluates at all), and ``LIFT(u, v, params, constants, ops)`` lifts pixels
    (u, v) to (X, Y, Z, valid): unit rays in the camera frame, (0, 0, 1) where invalid.
    """

    MODEL: ClassVar[str]
    PARAMETER_NAMES: ClassVar[tuple[str, ...]]
    POSITIVE: ClassVar[tuple[str, ...]] = ()
    PROJECT: ClassVar[Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]
    UNPROJECT: ClassVar[Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]]
    LIFT: ClassVar[Callable[..., tuple[Array, Array, Array, Array]]]
    LIFT_CONSTANTS: ClassVar[Callable[[Mapping[str, float]], dict[str, float | bool]]]
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            object.__setattr__(self, name, image_size(f"camera.{name}", getattr(self, name)))
        for name in self.PARAMETER_NAMES:
            object.__setattr__(self, name, finite_number(f"camera.{name}", getattr(self, name)))
        for name in self.POSITIVE:
            if getattr(self, name) <= 0.0:
                raise CameraParameterError(
                    f"camera.{name}: focal length must be > 0 pixels, got {getattr(self, name)}")
        self._check()

    def _check(self) -> None:
        """Model-specific range checks (raise CameraParameterError naming the field)."""

    # -- parameter views --------------------------------------------------------------------

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.width, self.height

    def params(self) -> np.ndarray:
        """The parameters as a vector in ``PARAMETER_NAMES`` order."""
        return np.array([getattr(self, n) for n in self.PARAMETER_NAMES])

    @classmethod
    def from_params(cls, values: np.ndarray, width: int, height: int) -> Self:
        """A camera from a vector in ``PARAMETER_NAMES`` order."""
        values = np.asarray(values, dtype=float).ravel()
        if values.size != len(cls.PARAMETER_NAMES):
            raise CameraParameterError(
                f"{cls.MODEL}: expected {len(cls.PARAMETER_NAMES)} parameters "
                f"({', '.join(cls.PARAMETER_NAMES)}), got {values.size}")
        return cls(width=width, height=height,
                   **dict(zip(cls.PARAMETER_NAMES, values.tolist(), strict=True)))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "camera") -> Self:
        """Build from a mapping of field names; unknown and missing keys are refused by name."""
        if not isinstance(data, Mapping):
            raise CameraParameterError(f"{where}: expected a table of camera parameters, got "
                                       f"{type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(map(repr, set(data) - known))
        if unknown:
            raise CameraParameterError(
                f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(known))}"
            )
        missing = sorted(f.name for f in fields(cls)
                         if f.default is MISSING and f.name not in data)
        if missing:
            raise CameraParameterError(f"{where}: missing required key(s) {', '.join(missing)}")
        return cls(**dict(data))

    def to_dict(self) -> dict[str, float | int]:
        """Field name -> value (width, height and every parameter)."""
        return asdict(self)

    # -- the model --------------------------------------------------------------------------

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points (..., 3) -> pixels (..., 2) and validity (...): ``PROJECT``."""
        return type(self).PROJECT(self.params(), points)

    def unproject(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (..., 2) -> unit rays (..., 3) and validity (...): ``UNPROJECT``."""
        return type(self).UNPROJECT(self.params(), pixels)

    # -- the image --------------------------------------------------------------------------

    def in_image(self, pixels: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """True where a pixel lies inside the image, ``margin`` pixels away from its border.

        The image covers [-0.5, W - 0.5] x [-0.5, H - 0.5] in OpenCV's pixel convention.
        """
        px = np.asarray(pixels, dtype=np.float64)
        u, v = px[..., 0], px[..., 1]
        with np.errstate(invalid="ignore"):
            return (
                (u >= -0.5 + margin) & (u <= self.width - 0.5 - margin)
                & (v >= -0.5 + margin) & (v <= self.height - 0.5 - margin)
            )

    def pixel_grid(self, step: int = 1) -> np.ndarray:
        """Pixel centres (H', W', 2) every ``step`` pixels, OpenCV convention."""
        us = np.arange(0, self.width, step, dtype=np.float64)
        vs = np.arange(0, self.height, step, dtype=np.float64)
        uu, vv = np.meshgrid(us, vs)
        return np.stack([uu, vv], axis=-1)

    def seen_field_of_view(self, max_pixels: int = 200_000) -> tuple[float, float]:
        """(full field of view in degrees: twice the largest ray angle of a valid pixel, share
        of the image's pixels that lift validly), on a grid of about ``max_pixels`` pixels
        (every ``round(sqrt(W H / max_pixels))``-th); (0, 0) where no pixel lifts."""
        step = max(1, round(math.sqrt(self.width * self.height / max_pixels)))
        rays, valid = self.unproject(self.pixel_grid(step).reshape(-1, 2))
        if not valid.any():
            return 0.0, 0.0
        theta = np.degrees(np.arccos(np.clip(rays[valid, 2], -1.0, 1.0)))
        return 2.0 * float(theta.max()), float(valid.mean())


def unit_rows(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points (..., 3) -> (unit vectors, norms); zero vectors stay zero (norm 0)."""
    pts = np.asarray(points, dtype=np.float64)
    norm = np.linalg.norm(pts, axis=-1)
    safe = np.where(norm > 0.0, norm, 1.0)
    return pts / safe[..., None], norm


def with_nan(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``values`` (..., k) with the rows where ``valid`` is False set to NaN."""
    out = np.array(values, dtype=np.float64)
    out[~valid] = np.nan
    return out


def unproject_by_lift(lift: Callable[..., tuple[Array, Array, Array, Array]],
                      lift_constants: Callable[[Mapping[str, float]], dict[str, float | bool]],
                      names: tuple[str, ...], params: np.ndarray, pixels: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """A model's numpy unproject through its array-generic ``lift`` (float64): pixels
    (..., 2) -> unit rays (..., 3), NaN where invalid, and validity (...); ``params`` in the
    order of ``names``."""
    p = dict(zip(names, (float(v) for v in np.asarray(params, dtype=float).ravel()),
                 strict=True))
    px = np.asarray(pixels, dtype=np.float64)
    with np.errstate(all="ignore"):
        rx, ry, rz, valid = lift(px[..., 0], px[..., 1], p, lift_constants(p), NUMPY_OPS)
    valid = np.asarray(valid, dtype=bool)
    return with_nan(np.stack([rx, ry, rz], axis=-1), valid), valid
