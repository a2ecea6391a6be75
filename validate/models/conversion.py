"""Conversions between any two camera models of the registry (:mod:`omnisynth.render.cameras`).

:func:`convert` gives the target model's camera closest to the source over the source's image:

* **exact** where a closed form exists, through the unified model: ucm <-> Mei without skew or
  distortion (xi = alpha / (1 - alpha), f_mei = f_ucm / (1 - alpha)); double sphere with
  xi = 0 is ucm (same alpha); double sphere with alpha = 0 is Mei with the same xi and
  f_mei = fx; eucm with beta = 1 is ucm (same alpha); pinhole_radtan8 with k3 = .. = k6 = 0 is
  Mei with xi = 0 and the same k1, k2, p1, p2; a model to itself is the identity;
* otherwise **fitted** over the valid image: a pixel grid (about :data:`GRID_PIXELS` / 4
  pixels, every 2 ``step``-th pixel) is lifted with the source model to its rays, and the
  target's parameters minimise the pixel distance between those pixels and the rays projected
  with the target (least squares, every parameter free unless ``fixed``). The fit runs from
  several starts (:func:`start_points`: at least four, one of them the closed-form neighbour
  where one exists, i.e. the exact conversion of the source without the terms the target
  lacks) and keeps the best.

Either way the result states the mean and maximum pixel difference over the whole grid
(:data:`GRID_PIXELS`), the share of the grid's rays the target cannot project (``uncovered``),
and for a fit each start's outcome. A fitted result should not depend on its start: on a
distorted Mei camera (xi 1.7, k1 -0.2, k2 0.05, p1 1e-4, p2 -1e-4;
tests/validate/models/test_camera_files.py)
every start to kb4 ends at the same fit (mean 0.0161 px, the starts within 1e-9 px of each
other); to double sphere, whose xi profile has two basins for this camera (xi -0.18 and
+0.28), four of five starts end in the better one (mean 0.0179 px) and one in the other
(0.0268 px): within 0.01 px mean of each other, and the best is kept. *(measured)*
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from omnisynth.render.cameras import (
    MODELS,
    CameraModelBase,
    CameraParameterError,
    DoubleSphereCamera,
    EucmCamera,
    PinholeRadtan8Camera,
    UcmCamera,
    UnifiedCamera,
    model,
)

GRID_PIXELS = 12000
"""About how many pixels of the source's image a conversion compares (every ``step``-th pixel
in both directions; 640 x 480 -> step 5, 12,288 pixels). A fit runs on every second of them in
both directions (about a quarter), and is then judged on all of them."""
MAX_NFEV = 600
STOP_RMS_PX = 1e-7
"""A fit whose RMS pixel residual is below this is done (exact to rounding, for pixels)."""
STALL_PX = 1e-4
"""A fit whose RMS residual gained less than this (pixels), or than a thousandth of itself,
over ten iterations' evaluations is done."""
"""Residual evaluations per start (a start that needs more is stopped and compared as it is)."""

_RANGES: dict[str, dict[str, str]] = {
    "omnidir": {"xi": "nonnegative"},
    "ucm": {"alpha": "unit"},
    "ds": {"xi": "symmetric", "alpha": "unit"},
    "eucm": {"alpha": "unit", "beta": "positive"},
}
"""Each model's bounded parameters (its dataclass checks the ranges), fitted through a smooth
unbounded variable t: nonnegative t^2, unit interval sin^2 t, [-1, 1] sin t, positive exp t."""
_TO_T = {"nonnegative": lambda p: np.sqrt(max(p, 0.0)),
         "unit": lambda p: np.arcsin(np.sqrt(min(max(p, 0.0), 1.0))),
         "symmetric": lambda p: np.arcsin(min(max(p, -1.0), 1.0)),
         "positive": lambda p: np.log(max(p, 1e-300))}
_FROM_T = {"nonnegative": np.square, "unit": lambda t: np.sin(t) ** 2, "symmetric": np.sin,
           "positive": np.exp}
MAX_ANGLE = {"pinhole_radtan8": math.pi / 2}
"""Rays a model can never project beyond (radians from the optical axis); pi for the others."""


@dataclass(frozen=True)
class Start:
    """One start of a fit and where it ended."""

    label: str
    mean_px: float
    max_px: float
    cost: float


@dataclass(frozen=True)
class Conversion:
    """A camera converted to another model, and how far it is from the source over the image."""

    camera: CameraModelBase
    source: str
    method: str  # "identity", "closed form" or "fit"
    mean_px: float
    max_px: float
    pixels: int
    uncovered: float  # share of the grid's rays the target cannot project (0 to 1)
    step: int
    starts: tuple[Start, ...] = field(default=())

    @property
    def exact(self) -> bool:
        return self.method in ("identity", "closed form")

    @property
    def worst_px(self) -> float:
        """``max_px``, or infinity when part of the image is not covered."""
        return math.inf if self.uncovered > 0 else self.max_px

    def shortfall(self, tolerance_px: float) -> str:
        """Why the conversion misses ``tolerance_px``, for an error message."""
        if self.uncovered > 0:
            return (f"leaving {100 * self.uncovered:.3g} % of the image's rays unprojected "
                    f"(mean {self.mean_px:.3g} px over the rest)")
        return (f"with up to {self.max_px:.3g} px difference over the image (mean "
                f"{self.mean_px:.3g} px), more than {tolerance_px} px")

    def summary(self) -> str:
        """One line: the method and the differences over the image."""
        how = {"identity": "the same model", "closed form": "exact (closed form)",
               "fit": f"fitted over the image from {len(self.starts)} starts"}[self.method]
        text = (f"{self.source} -> {self.camera.MODEL}: {how}, mean {self.mean_px:.3g} px, "
                f"max {self.max_px:.3g} px over {self.pixels} pixels (every {self.step}th)")
        if self.uncovered > 0:
            text += f"; {100 * self.uncovered:.3g} % of the image's rays not covered"
        return text

    def as_dict(self) -> dict[str, Any]:
        return {"model": self.camera.MODEL, "method": self.method, "mean_px": self.mean_px,
                "max_px": self.max_px, "pixels": self.pixels, "uncovered": self.uncovered,
                "step": self.step, "parameters": dict(zip(self.camera.PARAMETER_NAMES,
                                                          self.camera.params().tolist(),
                                                          strict=True)),
                "starts": [dataclasses.asdict(s) for s in self.starts]}


# ---------------------------------------------------------------------------------------------
# Closed forms, through the unified model
# ---------------------------------------------------------------------------------------------


def _to_unified_exact(cam: CameraModelBase) -> UnifiedCamera | None:
    w, h = cam.size
    if isinstance(cam, UnifiedCamera):
        return cam
    if isinstance(cam, UcmCamera):
        return UnifiedCamera.from_ucm(cam.fx, cam.fy, cam.cx, cam.cy, cam.alpha, w, h)
    if isinstance(cam, DoubleSphereCamera) and cam.xi == 0.0 and cam.alpha < 1.0:
        return UnifiedCamera.from_ucm(cam.fx, cam.fy, cam.cx, cam.cy, cam.alpha, w, h)
    if isinstance(cam, DoubleSphereCamera) and cam.alpha == 0.0 and cam.xi >= 0.0:
        return UnifiedCamera(width=w, height=h, fu=cam.fx, fv=cam.fy, u0=cam.cx, v0=cam.cy,
                             xi=cam.xi)
    if isinstance(cam, EucmCamera) and cam.beta == 1.0 and cam.alpha < 1.0:
        return UnifiedCamera.from_ucm(cam.fx, cam.fy, cam.cx, cam.cy, cam.alpha, w, h)
    if isinstance(cam, PinholeRadtan8Camera) and cam.k3 == cam.k4 == cam.k5 == cam.k6 == 0.0:
        return UnifiedCamera(width=w, height=h, fu=cam.fx, fv=cam.fy, u0=cam.cx, v0=cam.cy,
                             xi=0.0, k1=cam.k1, k2=cam.k2, p1=cam.p1, p2=cam.p2)
    return None


def _from_unified_exact(cam: UnifiedCamera, target: str) -> CameraModelBase | None:
    w, h = cam.size
    if target == "omnidir":
        return cam
    if target == "pinhole_radtan8":
        if cam.xi != 0.0 or cam.s != 0.0:
            return None
        return PinholeRadtan8Camera(w, h, cam.fu, cam.fv, cam.u0, cam.v0, cam.k1, cam.k2,
                                    cam.p1, cam.p2)
    if cam.s != 0.0 or cam.has_distortion or target not in ("ucm", "ds", "eucm"):
        return None
    p = cam.to_ucm()["intrinsics"]
    if target == "ucm":
        return UcmCamera(w, h, p["fx"], p["fy"], p["cx"], p["cy"], p["alpha"])
    if target == "ds":
        return DoubleSphereCamera(w, h, p["fx"], p["fy"], p["cx"], p["cy"], 0.0, p["alpha"])
    return EucmCamera(w, h, p["fx"], p["fy"], p["cx"], p["cy"], p["alpha"], 1.0)


def closed_form(cam: CameraModelBase, target: str) -> CameraModelBase | None:
    """The exact conversion of ``cam`` to the model ``target``, or None where none exists."""
    if cam.MODEL == target:
        return cam
    unified = _to_unified_exact(cam)
    return None if unified is None else _from_unified_exact(unified, target)


def _simplified(cam: CameraModelBase) -> CameraModelBase | None:
    """``cam`` without the terms that keep it from a closed form (skew and distortion of Mei,
    k3..k6, double sphere's xi, eucm's beta), or None (kb4)."""
    if isinstance(cam, UnifiedCamera):
        return dataclasses.replace(cam, s=0.0, k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    if isinstance(cam, PinholeRadtan8Camera):
        return dataclasses.replace(cam, k3=0.0, k4=0.0, k5=0.0, k6=0.0)
    if isinstance(cam, DoubleSphereCamera) and cam.alpha < 1.0:
        return dataclasses.replace(cam, xi=0.0)
    if isinstance(cam, EucmCamera) and cam.alpha < 1.0:
        return dataclasses.replace(cam, beta=1.0)
    return cam if isinstance(cam, UcmCamera) else None


def neighbour(cam: CameraModelBase, target: str) -> CameraModelBase | None:
    """The closed-form neighbour: the exact conversion of :func:`_simplified` ``cam``."""
    exact = closed_form(cam, target)
    if exact is not None:
        return exact
    simple = _simplified(cam)
    if simple is None:
        return None
    near = closed_form(simple, target)
    if near is None and target == "pinhole_radtan8" and isinstance(simple, UnifiedCamera):
        near = closed_form(dataclasses.replace(simple, xi=0.0), target)
    return near


# ---------------------------------------------------------------------------------------------
# Fits
# ---------------------------------------------------------------------------------------------


def grid_step(cam: CameraModelBase) -> int:
    """Every how many pixels the grid samples the image (about :data:`GRID_PIXELS` pixels)."""
    return max(1, round(math.sqrt(cam.width * cam.height / GRID_PIXELS)))


def image_rays(cam: CameraModelBase, step: int) -> tuple[np.ndarray, np.ndarray]:
    """(pixels (N, 2), unit rays (N, 3)) of the grid's pixels that ``cam`` lifts validly."""
    pixels = cam.pixel_grid(step).reshape(-1, 2)
    rays, valid = cam.unproject(pixels)
    return pixels[valid], rays[valid]


def _errors(cls: type[CameraModelBase], params: np.ndarray, pixels: np.ndarray,
            rays: np.ndarray) -> tuple[float, float, float]:
    """(mean px, max px, uncovered share) of ``params`` over the grid."""
    with np.errstate(all="ignore"):
        uv, ok = cls.PROJECT(params, rays)
    if not ok.any():
        return math.inf, math.inf, 1.0
    err = np.linalg.norm(uv[ok] - pixels[ok], axis=1)
    return float(err.mean()), float(err.max()), float(1.0 - ok.mean())


def _centre(cam: CameraModelBase) -> tuple[np.ndarray, np.ndarray]:
    """(principal point, focal lengths at the centre (du / d(x/z), dv / d(y/z))) of ``cam``."""
    eps = 1e-5
    uv, ok = cam.project(np.array([[0.0, 0.0, 1.0], [eps, 0.0, 1.0], [0.0, eps, 1.0]]))
    if not ok.all():
        raise CameraParameterError(f"{cam.MODEL}: the optical axis does not project")
    return uv[0], np.array([(uv[1, 0] - uv[0, 0]) / eps, (uv[2, 1] - uv[0, 1]) / eps])


def _radial_profile(cam: CameraModelBase, pixels: np.ndarray, rays: np.ndarray,
                    centre: np.ndarray, focal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(theta, normalised image radius) of the grid: the source's mapping, for linear starts."""
    theta = np.arccos(np.clip(rays[:, 2], -1.0, 1.0))
    radius = np.linalg.norm((pixels - centre) / focal, axis=1)
    return theta, radius


def start_points(cam: CameraModelBase, target: str, pixels: np.ndarray, rays: np.ndarray
                 ) -> list[tuple[str, np.ndarray]]:
    """At least four (label, parameter vector) starts of the fit of ``target`` to ``cam``: the
    closed-form neighbour where one exists, and the target's typical shapes scaled to the
    source's principal point and focal length at the centre (kb4 and pinhole_radtan8: their
    distortion fitted linearly to the source's radial profile)."""
    c, f = _centre(cam)
    out: list[tuple[str, np.ndarray]] = []
    near = neighbour(cam, target)
    if near is not None:
        out.append(("closed-form neighbour", near.params()))
    theta, radius = _radial_profile(cam, pixels, rays, c, f)
    if target == "omnidir":  # centre focal fu / (1 + xi)
        for xi in (0.5, 1.0, 2.0, 3.0):
            out.append((f"xi {xi}", np.array([f[0] * (1 + xi), f[1] * (1 + xi), 0.0, c[0], c[1],
                                              xi, 0.0, 0.0, 0.0, 0.0])))
    elif target == "ucm":  # centre focal fx
        for alpha in (0.2, 0.4, 0.6, 0.8):
            out.append((f"alpha {alpha}", np.array([f[0], f[1], c[0], c[1], alpha])))
    elif target == "ds":  # centre focal fx / (1 + xi)
        for xi, alpha in ((0.0, 0.5), (-0.2, 0.6), (0.3, 0.55), (0.6, 0.4)):
            out.append((f"xi {xi}, alpha {alpha}",
                        np.array([f[0] * (1 + xi), f[1] * (1 + xi), c[0], c[1], xi, alpha])))
    elif target == "eucm":  # centre focal fx
        for alpha, beta in ((0.5, 1.0), (0.6, 1.2), (0.4, 0.9), (0.7, 1.6)):
            out.append((f"alpha {alpha}, beta {beta}",
                        np.array([f[0], f[1], c[0], c[1], alpha, beta])))
    elif target == "kb4":  # theta_d(theta) = theta (1 + k1 t^2 + ..): linear in k at fixed f
        for scale in (1.0, 0.97, 1.03):
            rd = radius / scale
            a = np.stack([theta ** (2 * i + 3) for i in range(4)], axis=1)
            k = np.linalg.lstsq(a, rd - theta, rcond=None)[0] if len(theta) >= 4 else np.zeros(4)
            out.append((f"linear k, f x {scale}", np.array([*(f * scale), *c, *k])))
        out.append(("equidistant", np.array([*f, *c, 0.0, 0.0, 0.0, 0.0])))
    elif target == "pinhole_radtan8":  # r (1 + k1 u + k2 u^2 + k3 u^3), u = tan^2 theta
        front = theta < math.radians(80)
        r = np.tan(theta[front])
        for scale in (1.0, 0.97, 1.03):
            rd = radius[front] / scale
            a = np.stack([r ** (2 * i + 3) for i in range(3)], axis=1)
            k = np.linalg.lstsq(a, rd - r, rcond=None)[0] if len(r) >= 3 else np.zeros(3)
            out.append((f"linear k1 k2 k3, f x {scale}",
                        np.array([*(f * scale), *c, k[0], k[1], 0.0, 0.0, k[2], 0.0, 0.0, 0.0])))
        out.append(("no distortion", np.array([*f, *c, *np.zeros(8)])))
    else:
        raise CameraParameterError(f"camera model: no starts for {target!r}")
    return out


class _FitDoneError(Exception):
    """Raised from the residual to end a fit that no longer improves (see :func:`_fit_one`)."""


def _fit_one(cls: type[CameraModelBase], x0: np.ndarray, free: np.ndarray, pixels: np.ndarray,
             rays: np.ndarray, penalty: float) -> tuple[np.ndarray, float]:
    """Levenberg-Marquardt (MINPACK) from ``x0`` over the ``free`` parameters, bounded ones
    through :data:`_RANGES`' variables; returns (parameters, sum of squared residuals), a ray
    the target cannot project counting ``penalty`` px in each coordinate.

    Besides MINPACK's relative tests the fit ends when the RMS residual is below
    :data:`STOP_RMS_PX`, or has gained less than :data:`STALL_PX` (or a thousandth of itself)
    over the last ten iterations' evaluations: a model whose parameters trade off (the unified
    model's xi against k1 and k2 on a narrow lens) otherwise crawls along that ridge until
    ``MAX_NFEV`` while the pixels no longer change."""
    kinds = [_RANGES.get(cls.MODEL, {}).get(n) for n in cls.PARAMETER_NAMES]
    x = np.asarray(x0, dtype=float).copy()

    def unpack(t: np.ndarray) -> np.ndarray:
        p = x.copy()
        p[free] = t
        for i, kind in enumerate(kinds):
            if kind is not None and free[i]:
                p[i] = _FROM_T[kind](p[i])
        return p

    window = 10 * (int(free.sum()) + 1)
    state: dict[str, Any] = {"cost": math.inf, "t": None, "history": []}

    def residual(t: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            uv, ok = cls.PROJECT(unpack(t), rays)
        res = np.where(ok[:, None] & np.isfinite(uv), uv - pixels, penalty).ravel()
        cost = float(res @ res)
        if cost < state["cost"]:
            state["cost"], state["t"] = cost, np.array(t, dtype=float)
        rms = math.sqrt(state["cost"] / res.size)
        history = state["history"]
        history.append(rms)
        if rms < STOP_RMS_PX or (len(history) > window
                                 and history[-window] - rms < max(STALL_PX, 1e-3 * rms)):
            raise _FitDoneError
        return res

    t0 = np.array([x[i] if kinds[i] is None else _TO_T[kinds[i]](x[i])
                   for i in range(len(x))])[free]
    if not free.any():
        res = np.where(cls.PROJECT(x, rays)[1][:, None], cls.PROJECT(x, rays)[0] - pixels,
                       penalty)
        return x, float(np.nan_to_num((res ** 2).sum(), nan=math.inf))
    try:
        result = least_squares(residual, t0, method="lm", x_scale="jac", xtol=1e-10,
                               ftol=1e-10, gtol=1e-10, max_nfev=MAX_NFEV)
        if 2.0 * result.cost <= state["cost"]:
            return unpack(result.x), float(2.0 * result.cost)
    except _FitDoneError:
        pass
    if state["t"] is None:  # no finite evaluation at all
        return x, math.inf
    return unpack(state["t"]), float(state["cost"])


def _clipped(cls: type[CameraModelBase], params: np.ndarray) -> np.ndarray:
    """Parameters pulled inside the model's open bounds (sin^2 t can reach 1, sin t -1)."""
    p = np.array(params, dtype=float)
    for i, name in enumerate(cls.PARAMETER_NAMES):
        kind = _RANGES.get(cls.MODEL, {}).get(name)
        if kind == "unit" and cls.MODEL == "ucm":
            p[i] = min(p[i], 1.0 - 1e-12)
        elif kind == "symmetric":
            p[i] = max(p[i], -1.0 + 1e-12)
        elif kind == "positive":
            p[i] = max(p[i], 1e-300)
    return p


_CACHE: OrderedDict[tuple, Conversion] = OrderedDict()
_CACHE_SIZE = 32


def convert(cam: CameraModelBase, target: str | type[CameraModelBase], *,
            fixed: Mapping[str, float] | None = None, step: int | None = None,
            exact_only: bool = False) -> Conversion:
    """``cam`` as a camera of the model ``target`` (a registry name or class), exact where a
    closed form exists, else fitted from several starts (see the module docstring).
    ``fixed`` holds target parameters at given values (such as ``{"s": 0.0}`` for a file
    format without skew); ``exact_only`` refuses a fit (CameraParameterError). The last
    :data:`_CACHE_SIZE` results are kept (a camera is a frozen dataclass: the same camera
    read again converts at once)."""
    cls = target if isinstance(target, type) else model(target)
    key = (cam, cls.MODEL, tuple(sorted((fixed or {}).items())), step, exact_only)
    if key in _CACHE:
        _CACHE.move_to_end(key)
        return _CACHE[key]
    result = _convert(cam, cls, dict(fixed or {}), step, exact_only)
    _CACHE[key] = result
    while len(_CACHE) > _CACHE_SIZE:
        _CACHE.popitem(last=False)
    return result


def _convert(cam: CameraModelBase, cls: type[CameraModelBase], fixed: dict[str, float],
             step: int | None, exact_only: bool) -> Conversion:
    name = cls.MODEL
    unknown = sorted(set(fixed) - set(cls.PARAMETER_NAMES))
    if unknown:
        raise CameraParameterError(f"{name}: no parameter(s) {', '.join(unknown)}")
    step = step or grid_step(cam)
    pixels, rays = image_rays(cam, step)
    if len(pixels) < 2 * len(cls.PARAMETER_NAMES):
        raise CameraParameterError(f"{cam.MODEL}: too few valid pixels ({len(pixels)}) to "
                                   f"convert to {name}")
    exact = closed_form(cam, name)
    if exact is not None and all(getattr(exact, k) == v for k, v in fixed.items()):
        mean, worst, uncovered = _errors(cls, exact.params(), pixels, rays)
        return Conversion(exact, cam.MODEL, "identity" if exact is cam else "closed form",
                          mean, worst, len(pixels), uncovered, step)
    if exact_only:
        raise CameraParameterError(f"{cam.MODEL} -> {name}: no closed form for this camera")
    fit_pixels, fit_rays = image_rays(cam, 2 * step)
    if len(fit_pixels) < 2 * len(cls.PARAMETER_NAMES):
        fit_pixels, fit_rays = pixels, rays
    beyond = np.arccos(np.clip(rays[:, 2], -1.0, 1.0)) >= MAX_ANGLE.get(name, math.pi)
    if beyond.any():
        raise CameraParameterError(
            f"{cam.MODEL} -> {name}: {100 * beyond.mean():.3g} % of the image's rays lie beyond "
            f"{math.degrees(MAX_ANGLE[name]):g} degrees, which {name} cannot project")
    free = np.array([n not in fixed for n in cls.PARAMETER_NAMES])
    penalty = float(np.hypot(cam.width, cam.height))
    best: tuple[float, CameraModelBase] | None = None
    starts = []
    for label, x0 in start_points(cam, name, fit_pixels, fit_rays):
        x0 = np.array(x0, dtype=float)
        for key, value in fixed.items():
            x0[cls.PARAMETER_NAMES.index(key)] = value
        params, cost = _fit_one(cls, x0, free, fit_pixels, fit_rays, penalty)
        try:
            fitted = cls.from_params(_clipped(cls, params), cam.width, cam.height)
        except CameraParameterError as err:  # ended outside the model (a focal length <= 0)
            starts.append(Start(f"{label} ({err})", math.inf, math.inf, math.inf))
            continue
        mean, worst, _ = _errors(cls, fitted.params(), pixels, rays)
        starts.append(Start(label, mean, worst, cost))
        if best is None or cost < best[0]:
            best = (cost, fitted)
    if best is None:
        raise CameraParameterError(f"{cam.MODEL} -> {name}: no start ended in a valid camera")
    camera = best[1]
    mean, worst, uncovered = _errors(cls, camera.params(), pixels, rays)
    return Conversion(camera, cam.MODEL, "fit", mean, worst, len(pixels), uncovered, step,
                      tuple(starts))


def conversions(cam: CameraModelBase, targets: list[str] | None = None
                ) -> dict[str, Conversion | str]:
    """``cam`` converted to every other model of the registry (or ``targets``): a Conversion,
    or the reason it failed."""
    out: dict[str, Conversion | str] = {}
    for name in targets or [m for m in MODELS if m != cam.MODEL]:
        try:
            out[name] = convert(cam, name)
        except CameraParameterError as err:
            out[name] = str(err)
    return out


# ---------------------------------------------------------------------------------------------
# The conversions of a unified camera that `omnisynth fit` reports (their historical form)
# ---------------------------------------------------------------------------------------------


def _legacy(conv: Conversion) -> tuple[dict[str, float], dict[str, float]]:
    params = dict(zip(conv.camera.PARAMETER_NAMES, conv.camera.params().tolist(), strict=True))
    return params, {"max_px": conv.max_px, "mean_px": conv.mean_px,
                    "invalid_fraction": conv.uncovered, "pixels": conv.pixels}


def to_kannala_brandt(camera: UnifiedCamera, step: int = 4, max_theta_deg: float | None = None
                      ) -> tuple[dict[str, float], dict[str, float]]:
    """kb4 fitted over the image (every ``step``-th pixel, rays up to ``max_theta_deg``)."""
    if max_theta_deg is None:
        return _legacy(convert(camera, "kb4", step=step))
    pixels, rays = image_rays(camera, step)
    keep = rays[:, 2] > np.cos(np.radians(max_theta_deg)) - 1e-15
    pixels, rays = pixels[keep], rays[keep]
    cls = model("kb4")
    best = None
    for _, x0 in start_points(camera, "kb4", pixels, rays):
        params, cost = _fit_one(cls, x0, np.ones(8, bool), pixels, rays,
                                float(np.hypot(*camera.size)))
        if best is None or cost < best[0]:
            best = (cost, params)
    assert best is not None
    mean, worst, uncovered = _errors(cls, best[1], pixels, rays)
    return (dict(zip(cls.PARAMETER_NAMES, best[1].tolist(), strict=True)),
            {"max_px": worst, "mean_px": mean, "invalid_fraction": uncovered,
             "pixels": int(len(pixels))})


def to_double_sphere(camera: UnifiedCamera, step: int = 4) -> tuple[dict[str, float],
                                                                    dict[str, float]]:
    """Double sphere: exact (xi = 0, ucm's alpha) without skew or distortion, else fitted."""
    return _legacy(convert(camera, "ds", step=step))


def to_ucm(camera: UnifiedCamera, step: int = 4) -> tuple[dict[str, float], dict[str, float]]:
    """The exact ucm form, with the pixel error of its projection (rounding only); a camera
    with skew or distortion has none (CameraParameterError)."""
    if camera.s != 0.0 or camera.has_distortion:
        camera.to_ucm()  # raises, naming the terms
    return _legacy(convert(camera, "ucm", step=step, exact_only=True))
