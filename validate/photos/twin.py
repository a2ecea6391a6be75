"""The twin of a real calibration: the same session rendered with the recovered camera, the
recovered board poses and the same board, so that its calibration's error is known.

1. **Render** (:func:`twin_spec`): a spec whose ``[camera]`` is the chosen calibration's
   unified camera, whose board sits at the world origin and whose ``[views]`` list one
   look-at per real view with a pose: T_world_cam = T_cam_board^-1, origin its centre, target
   origin + z, up -y (render/poses.py's ``look_at`` then rebuilds the rotation exactly). The
   dataset is an ordinary omnisynth dataset (``render/`` in the twin's folder), verifiable.
2. **Match each image** (:func:`match_view`) to its real photograph, over the board's pixels
   (the EXR's ``distance > 0``, eroded by 3 px so that edges in neither image bias the fit):
   the linear luminance Y = 0.2126 R + 0.7152 G + 0.0722 B, blurred by a Gaussian of sigma
   b (px), is fitted to the real grey g by least squares, g ~ gain(x, y) G_b(Y) + offset
   with a quadratic gain field (the light falls off across a real board), for each b of
   :data:`BLUR_GRID_PX`; the b with the smallest residual is kept. The real noise is measured
   on the photograph's flat board pixels (gradient of G_b(Y) under 2 % of its range) by
   Immerkaer's estimator (:func:`image_noise`), and so is the render's own Monte Carlo noise
   after the fit, r; the twin's image is gain(x, y) G_b(Y) + offset + N(0, noise^2 - r^2)
   (nothing added where r already exceeds the photograph's: more samples per pixel lower it)
   on the board
   (blended into the real photograph outside it by the blurred board mask: the surroundings
   are the real ones), rounded to 8 bits, black outside the image circle, and compressed as
   the photograph was where it is a JPEG (its quality read from its quantisation table,
   :func:`jpeg_quality`).
3. **Calibrate it** with the same detector and calibrators; the truth is the render's
   (dataset.json: the camera and every T_cam_board), so the twin's calibration error is
   known at every pixel: the board-aligned error e(p) of
   :func:`omnisynth.validate.metrics.uncertainty.board_aligned_errors`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth.core.files import UnreadableFileError, load_json_capped
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.dataset_folder import MAX_DATASET_JSON_BYTES
from omnisynth.render.exr import read_exr
from omnisynth.render.targets import Checkerboard, Target
from omnisynth.render.targets.deformation import (
    MAX_BEND_MM,
    MAX_PRINT_ERROR_MM,
    MAX_PRINT_STRETCH,
)
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import CalibrationInput
from omnisynth.validate.detection.checkerboard import order_against_truth
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.metrics.uncertainty import board_aligned_errors
from omnisynth.validate.photos import agreement
from omnisynth.validate.photos.detect import detect_photos
from omnisynth.validate.photos.images import Photo
from omnisynth.validate.photos.records import Session
from omnisynth.validate.photos.session import SESSION_FILE
from omnisynth.validate.records import CalibrationResult, View

BLUR_GRID_PX = (0.0, 0.4, 0.6, 0.8, 1.0, 1.3, 1.6, 2.0, 2.5, 3.0)
"""Gaussian sigmas (pixels) tried for each view's blur."""
DEFAULT_SPP = 16
TWIN_FILE = "twin.json"
RENDER_FOLDER = "render"
IMAGES_FOLDER = "images"


def read_session(cal_dir: Path) -> dict[str, Any]:
    path = Path(cal_dir) / SESSION_FILE
    if not path.is_file():
        raise ValidationError(f"CALIBRATION_DIR {cal_dir}: holds no {SESSION_FILE} (make it "
                              f"with omnisynth calibrate)")
    return _json(path, MAX_SESSION_BYTES)


MAX_SESSION_BYTES = 64 << 20
"""Largest session.json (or report.json) the twin reads: a session of a thousand photographs
with every detector's corners is a few MiB."""


def _json(path: Path, cap: int) -> Any:
    """A JSON file read bounded (:func:`omnisynth.core.files.load_json_capped`), or
    ValidationError naming it."""
    try:
        return load_json_capped(path, cap)
    except UnreadableFileError as err:
        raise ValidationError(f"{path}: {err}") from None


def check_images(record: dict[str, Any], where: Path) -> None:
    """Every photograph of the session still at its path with the bytes it had (sha256), or
    ValidationError: the twin runs the session again and must see what calibrate saw."""
    images, hashes = record.get("images"), record.get("image_sha256")
    if not isinstance(images, dict) or not isinstance(hashes, dict) or not images:
        raise ValidationError(f"{where}: images, image_sha256: missing or malformed")
    for name, path in images.items():
        try:
            data = Path(path).read_bytes()
        except (OSError, TypeError, ValueError):
            raise ValidationError(f"{where}: image {name}: {path} cannot be read (moved?); "
                                  f"calibrate again") from None
        if hashlib.sha256(data).hexdigest() != hashes.get(name):
            raise ValidationError(f"{where}: image {name}: {path} changed since calibrate "
                                  f"(its sha256 differs); calibrate again")


def chosen_calibration(session: Session, name: str | None) -> tuple[str, CalibrationResult]:
    """The calibration the twin renders: ``name``, or the unified one with the smallest RMS
    (the renderer renders the unified model)."""
    unified = {n: r for n, r in session.results.items()
               if r.status == "ok" and isinstance(r.camera, UnifiedCamera) and r.poses}
    if name is not None:
        if name not in session.results:
            raise ValidationError(f"--calibrator {name}: not among the session's calibrators "
                                  f"({', '.join(session.results)})")
        if name not in unified:
            r = session.results[name]
            why = (f"failed ({r.reason})" if r.status != "ok" else
                   f"its model ({getattr(r.camera, 'MODEL', '?')}) is not the unified one "
                   f"omnisynth renders")
            raise ValidationError(f"--calibrator {name}: {why}; choose one of "
                                  f"{', '.join(unified) or 'none'}")
        return name, unified[name]
    if not unified:
        raise ValidationError("no unified-model calibration of the session succeeded; the "
                              "twin needs one (omnisynth renders the unified model)")
    best = min(unified, key=lambda n: unified[n].rms_px or np.inf)
    return best, unified[best]


def twin_spec(camera: UnifiedCamera, target: Target, poses: dict[str, np.ndarray],
              order: list[str], spp: int, seed: int,
              deformation: dict[str, Any] | None = None) -> dict[str, Any]:
    """The spec (as parsed TOML) of the twin's render; frame k is view ``order[k]``;
    ``deformation``: the board's print error and bend (render/targets/deformation.py,
    :meth:`BoardErrors.deformation`), None for the ideal board."""
    frames = []
    for view in order:
        T_world_cam = np.linalg.inv(poses[view])
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        frames.append({"origin": t.tolist(), "target": (t + R[:, 2]).tolist(),
                       "up": (-R[:, 1]).tolist()})
    return {"name": "twin", "description": "twin of a real calibration session",
            "seed": seed, "camera": camera.to_dict(),
            "render": {"spp": spp, "variant": "llvm_ad_rgb", "max_depth": 3},
            "response": {"exposure": 1.0, "curve": "linear"},
            "scene": {"environment": 1.0},
            "targets": [{"id": target.id, **target.record(),
                         **({} if deformation is None else {"deformation": deformation})}],
            "views": {"mode": "list", "frames": frames}}


@dataclass(frozen=True)
class Match:
    """One view's photometric match: the image and its fitted parameters."""

    image: np.ndarray  # (H, W) uint8
    gain: float  # the gain field's mean over the board (8-bit levels per unit of radiance)
    offset: float
    blur_px: float
    noise: float  # the photograph's, 8-bit levels
    residual: float  # RMS of the fit on the board, 8-bit levels
    render_noise: float  # the render's own (Monte Carlo) noise after the fit, 8-bit levels


def _design(blurred: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Columns of the gain field times the blurred luminance, and the offset: g ~
    (c0 + c1 x + c2 y + c3 x^2 + c4 x y + c5 y^2) G_b(Y) + d, x and y the pixel's
    coordinates over the image size (a smooth light fall-off across the board)."""
    h, w = blurred.shape
    ys, xs = np.nonzero(mask)
    x, y = xs / w - 0.5, ys / h - 0.5
    b = blurred[mask]
    return np.stack([b, b * x, b * y, b * x * x, b * x * y, b * y * y, np.ones_like(b)], axis=1)


def image_noise(gray: np.ndarray, mask: np.ndarray) -> float:
    """Standard deviation of a grey image's noise (8-bit levels) over ``mask``, by
    Immerkaer's estimator (1996): sigma = sqrt(pi / 2) mean |I * N|, N = [[1, -2, 1],
    [-2, 4, -2], [1, -2, 1]] / 6, which a smooth image (and a straight edge) leaves at 0."""
    kernel = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64) / 6.0
    response = cv2.filter2D(gray.astype(np.float64), -1, kernel)
    return float(np.sqrt(np.pi / 2) * np.mean(np.abs(response[mask]))) if mask.any() else 0.0


def match_view(real: np.ndarray, rgb: np.ndarray, distance: np.ndarray, circle: np.ndarray,
               rng: np.random.Generator) -> Match:
    """The twin's image of one view (module docstring, step 2)."""
    luminance = (0.2126 * rgb[..., 0] + 0.7152 * rgb[..., 1] + 0.0722 * rgb[..., 2]
                 ).astype(np.float64)
    board = (distance > 0).astype(np.uint8)
    interior = cv2.erode(board, np.ones((7, 7), np.uint8)).astype(bool) & circle
    if interior.sum() < 50:
        raise ValidationError("the board covers too few pixels in the twin's render")
    g = real.astype(np.float64)[interior]
    best = None
    for blur in BLUR_GRID_PX:
        blurred = luminance if blur == 0 else cv2.GaussianBlur(luminance, (0, 0), blur)
        a = _design(blurred, interior)
        coef, *_ = np.linalg.lstsq(a, g, rcond=None)
        residual = float(np.sqrt(np.mean((a @ coef - g) ** 2)))
        if best is None or residual < best[0]:
            best = (residual, blur, coef, blurred)
    residual, blur, coef, blurred = best
    gx, gy = np.gradient(blurred)
    span = max(float(np.ptp(blurred[interior])), 1e-12)
    flat = interior & (np.hypot(gx, gy) < 0.02 * span)
    flat = cv2.erode(flat.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    noise = image_noise(real, flat)
    everywhere = np.ones_like(board, bool)
    model = (_design(blurred, everywhere) @ coef).reshape(blurred.shape)
    render_noise = image_noise(model, flat)  # the render's own Monte Carlo noise, scaled
    added = math.sqrt(max(noise ** 2 - render_noise ** 2, 0.0))
    model += rng.normal(0.0, added, size=blurred.shape)
    alpha = cv2.GaussianBlur(board.astype(np.float64), (0, 0), max(blur, 0.5))
    image = alpha * model + (1 - alpha) * real.astype(np.float64)
    image = np.where(circle, np.clip(np.rint(image), 0, 255), 0).astype(np.uint8)
    gain_field = (_design(blurred, interior)[:, :6] @ coef[:6]) / np.maximum(
        blurred[interior], 1e-12)
    return Match(image, float(np.mean(gain_field)), float(coef[-1]), blur, noise, residual,
                 render_noise)


JPEG_LUMINANCE = np.array([
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55,
    14, 13, 16, 24, 40, 57, 69, 56, 14, 17, 22, 29, 51, 87, 80, 62,
    18, 22, 37, 56, 68, 109, 103, 77, 24, 35, 55, 64, 81, 104, 113, 92,
    49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99])
"""The JPEG standard's luminance quantisation table (ITU-T T.81, Annex K.1), row by row."""


def jpeg_quality(path: Path) -> int | None:
    """The IJG quality (1-100) whose scaled standard luminance table is closest to the
    JPEG's own (scale 5000 / q below 50, 200 - 2 q from 50; entries (t scale + 50) // 100,
    clipped to 1..255), or None for a file that is not a JPEG. A table's order (zigzag or
    row by row) does not matter to the sum of absolute differences of sorted entries."""
    from PIL import Image

    try:
        with Image.open(path) as image:
            tables = getattr(image, "quantization", None)
    except OSError:
        return None
    if not tables or 0 not in tables:
        return None
    own = np.sort(np.asarray(tables[0], dtype=int))
    best, best_err = None, np.inf
    for q in range(1, 101):
        scale = 5000 // q if q < 50 else 200 - 2 * q
        table = np.clip((JPEG_LUMINANCE * scale + 50) // 100, 1, 255)
        err = np.abs(np.sort(table) - own).sum()
        if err < best_err:
            best, best_err = q, err
    return best


def match_images(render_dir: Path, session: Session, order: list[str], seed: int,
                 progress: Callable[[str], None] | None = None
                 ) -> tuple[list[Photo], dict[str, dict[str, float]]]:
    """Every twin image (as photos named like the real ones) and its match parameters."""
    dataset = _json(render_dir / "dataset.json", MAX_DATASET_JSON_BYTES)
    real = {p.name: p.gray for p in session.photos}
    paths = {p.name: p.path for p in session.photos}
    rng = np.random.default_rng(seed)
    photos, params = [], {}
    for view, frame in zip(order, dataset["frames"], strict=True):
        layers = read_exr(render_dir / frame["exr"])
        rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
        m = match_view(real[view], rgb, layers["distance"], session.circle.mask, rng)
        quality = jpeg_quality(paths[view])
        image = m.image
        if quality is not None:  # the photograph's compression, at its own quality
            encoded = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])[1]
            image = cv2.imdecode(encoded, cv2.IMREAD_GRAYSCALE)
        photos.append(Photo(path=Path(IMAGES_FOLDER) / view, name=view, gray=image))
        params[view] = {"frame": frame["id"], "gain": m.gain, "offset": m.offset,
                        "blur_px": m.blur_px, "noise_levels": m.noise,
                        "fit_rms_levels": m.residual, "render_noise_levels": m.render_noise,
                        "jpeg_quality": quality}
        if progress:
            progress(view)
    return photos, params


def truth_poses(render_dir: Path, order: list[str], target_id: str) -> dict[str, np.ndarray]:
    """T_cam_board of every twin view, as the render states it."""
    dataset = _json(render_dir / "dataset.json", MAX_DATASET_JSON_BYTES)
    out = {}
    for view, frame in zip(order, dataset["frames"], strict=True):
        entry = next(t for t in frame["targets"] if t["id"] == target_id)
        out[view] = np.asarray(entry["T_cam_target"], dtype=float)
    return out


def calibrate_twin(photos: list[Photo], session: Session, loss: str, loss_scale: float,
                   started: Callable[[str, int], None] | None = None,
                   done: Callable[[CalibrationResult], None] | None = None) -> Session:
    """The twin's images through the real session's detector and calibrators."""
    views, records = detect_photos(photos, session.target, session.detector, session.circle)
    if isinstance(session.target, Checkerboard):  # a half-turn symmetric board has two orders
        cols, rows = session.target.inner_corners
        real = {v.id: v.image_points for v in session.views}
        for v in views:
            if v.id in real:
                v.image_points = order_against_truth(v.image_points, real[v.id], cols, rows)
    given = CalibrationInput(views, session.width, session.height, loss=loss,
                             loss_scale=loss_scale)
    names = [n for n in session.results if not backends.get(n).needs_images]

    def start(name: str) -> None:
        if started:
            started(name, len(views))

    results = backends.run_all(names, given, start, done, parallel=True)
    return Session(photos, [], session.target, session.circle, session.width, session.height,
                   session.detector, views, records, results)


def comparison(real: Session, twin: Session, truth: UnifiedCamera,
               poses: dict[str, np.ndarray]) -> tuple[dict[str, Any], dict[str, Any]]:
    """report.json's ``twin.comparison`` and ``twin.residuals``, and the true-error fields
    (pixels, |e|) per calibrator for the figure."""
    pixels = agreement.grid_pixels(real)
    seen = agreement.covered(real, pixels)
    rendered = [v for v in real.views if v.id in poses]  # the real RMS over the same views
    out, fields, residual_sections = {}, {}, {}
    for name, t in agreement.ok_results(twin).items():
        r = real.results.get(name)
        if r is None or r.status != "ok" or not t.poses:
            continue
        errors, ok = board_aligned_errors(t.camera, t.poses, truth, poses, pixels)
        err = np.where(ok, np.linalg.norm(np.nan_to_num(errors), axis=1), np.nan)
        fields[name] = (pixels, err)
        sigma = agreement.uncertainty_section(r, real)
        twin_sigma = agreement.uncertainty_section(t, twin)
        real_rms = agreement.residual_section(r, rendered).get("rms_px")
        residual_sections[name] = agreement.residual_section(t, twin.views)
        twin_rms = residual_sections[name].get("rms_px")
        out[name] = {"real_rms_px": real_rms, "twin_rms_px": twin_rms,
                     "real_own_rms_px": r.rms_px, "twin_own_rms_px": t.rms_px,
                     "ratio": None if not real_rms or twin_rms is None else twin_rms / real_rms,
                     "views": len(t.poses),
                     "true_error_covered_mean_px": _mean(err, seen),
                     "true_error_uncovered_mean_px": _mean(err, ~seen),
                     "true_error_max_px": float(np.nanmax(err)) if np.isfinite(err).any()
                     else None,
                     "predicted_sigma_covered_px": None if sigma is None
                     else sigma["sigma_mean_px"]["covered"],
                     "twin_predicted_sigma_covered_px": None if twin_sigma is None
                     else twin_sigma["sigma_mean_px"]["covered"],
                     "model": getattr(t.camera, "MODEL", None)}
    return {"comparison": out, "residuals": residual_sections}, fields


def _mean(values: np.ndarray, mask: np.ndarray) -> float | None:
    m = mask & np.isfinite(values)
    return float(values[m].mean()) if m.any() else None


def write_images(out: Path, photos: list[Photo]) -> dict[str, str]:
    """The twin's images as PNG in ``out``; their sha256 by name."""
    out.mkdir(parents=True, exist_ok=True)
    hashes = {}
    for p in photos:
        ok, data = cv2.imencode(".png", p.gray)
        if not ok:
            raise ValidationError(f"{p.name}: cannot be encoded as PNG")
        name = Path(p.name).with_suffix(".png").name
        (out / name).write_bytes(data.tobytes())
        hashes[name] = hashlib.sha256(data.tobytes()).hexdigest()
    return hashes


# ---------------------------------------------------------------------------------------------
# The real board's errors, read from the residuals (and drawn anew for the twin)
# ---------------------------------------------------------------------------------------------

JACOBIAN_STEP_M = 1e-6
"""Central-difference step of the projection's Jacobian in camera coordinates (metres): at
0.1-1 m the truncation error is ~(h / Z)^2 ~ 1e-10 relative, the rounding ~1e-16 / h px."""
IMAGE_FIELD_DEGREE = 5
"""Degree of the polynomial in (u, v) for the residual field fixed in the image (a lens the
model does not follow): 21 terms a component."""
INTRINSIC_COUNT = 10
"""Parameters of a unified calibration (fu, fv, s, u0, v0, xi, k1, k2, p1, p2), counted off
the residuals' degrees of freedom."""


@dataclass(frozen=True)
class BoardErrors:
    """What the residuals of one calibration say about its board (:func:`board_errors`).

    Powers are sums of squared residuals (px^2) over every corner of every posed view;
    ``*_signal`` is a part's explained power less what noise alone would explain (p sigma^2
    for p parameters), never below 0."""

    views: int
    corners: int
    total: float  # px^2
    sigma_px: float  # per-coordinate noise, from what no part explains
    common: float  # an in-plane offset of each corner, the same in every view
    common_signal: float
    stretch: float  # the printer's anisotropic scale (traceless symmetric part), relative
    stretch_deg: float  # its long axis, degrees from the target's +x
    stretch_gain: float  # how much of a stretch there survives the calibration (linearised)
    print_error_mm: float  # i.i.d. per-corner part, noise removed, absorption undone
    offsets_rms_mm: float  # the common offsets as measured (noise in)
    fixed_bend: float  # one out-of-plane bowl for every view
    fixed_bend_signal: float
    bend_mm: float  # its sag over the lattice, its jackknife noise taken off
    image_field: float  # a field fixed in the image: the lens model's misfit
    image_field_signal: float
    view_bend: float  # a bowl per view (a flexible board), after the image field
    view_bend_signal: float
    view_bend_mm: float  # the RMS sag of those bowls, shrunk likewise

    def share(self, power: float) -> float:
        """A power as a fraction of the total."""
        return power / self.total if self.total > 0 else 0.0

    def record(self) -> dict[str, Any]:
        """twin.json's entry: the estimates and each part's share of the residual power."""
        out = {k: getattr(self, k) for k in ("views", "corners", "sigma_px", "stretch",
                                              "stretch_deg", "stretch_gain",
                                              "print_error_mm", "offsets_rms_mm", "bend_mm",
                                              "view_bend_mm")}
        out["rms_px"] = math.sqrt(self.total / max(self.views * self.corners, 1))
        out["shares"] = {k: self.share(getattr(self, k)) for k in (
            "common", "common_signal", "fixed_bend", "fixed_bend_signal", "image_field",
            "image_field_signal", "view_bend", "view_bend_signal")}
        return out

    def deformation(self, seed: int) -> dict[str, Any] | None:
        """The twin's ``deformation`` table: these statistics, a new realisation (``seed``)
        of the print error and of the bend's shape, None where none is above the noise. The
        stretch keeps its measured axis (a printer's axes are the sheet's, not random) and is
        divided by its gain, so that what survives the twin's calibration is what survived the
        real one."""
        stretch = min(self.stretch / self.stretch_gain, MAX_PRINT_STRETCH) \
            if self.stretch_gain > 0 else 0.0
        if not (self.print_error_mm or stretch or self.bend_mm):
            return None
        return {"print_error_mm": round(min(self.print_error_mm, MAX_PRINT_ERROR_MM), 6),
                "print_stretch": round(stretch, 8), "stretch_deg": round(self.stretch_deg, 4),
                "bend_mm": round(min(self.bend_mm, MAX_BEND_MM), 6), "seed": seed}


def _camera_jacobian(camera: Any, points: np.ndarray) -> np.ndarray:
    """d uv / d X (N, 2, 3) of camera-frame points, by central differences."""
    out = np.zeros((len(points), 2, 3))
    for i in range(3):
        step = np.zeros(3)
        step[i] = JACOBIAN_STEP_M
        out[:, :, i] = (camera.project(points + step)[0]
                        - camera.project(points - step)[0]) / (2 * JACOBIAN_STEP_M)
    return out


def _intrinsic_columns(camera: Any, points: np.ndarray) -> np.ndarray:
    """d uv / d p (2 N, P) for every parameter of the camera (its ``to_dict`` numbers but the
    size), by central differences of relative step 1e-6."""
    params = {k: v for k, v in camera.to_dict().items() if k not in ("width", "height")}
    cols = []
    for key, value in params.items():
        h = 1e-6 * max(abs(float(value)), 1.0)
        moved = [type(camera).from_dict({**camera.to_dict(), key: value + d})
                 for d in (h, -h)]
        cols.append(((moved[0].project(points)[0] - moved[1].project(points)[0]) / (2 * h)
                     ).ravel())
    return np.stack(cols, axis=1)


def _stretch_of(m: np.ndarray, xy: np.ndarray, centre: np.ndarray
                ) -> tuple[float, float, np.ndarray]:
    """(s, phi rad, m less its affine fit) of common offsets: m ~ (x - c) A^T + b, the
    traceless symmetric part of A is s [[cos 2 phi, sin 2 phi], [sin 2 phi, -cos 2 phi]]."""
    design = np.c_[xy - centre, np.ones(len(xy))]
    affine = np.linalg.lstsq(design, m, rcond=None)[0]
    lin = affine[:2].T
    a, b = (lin[0, 0] - lin[1, 1]) / 2, (lin[0, 1] + lin[1, 0]) / 2
    return math.hypot(a, b), 0.5 * math.atan2(b, a), m - design @ affine


def _jackknife(drops: list[np.ndarray], full: np.ndarray) -> float:
    """The jackknife's variance (summed over the entries) of an estimate from its V
    leave-one-out values: (V - 1) / V sum_v ||theta_(v) - mean||^2 (``full`` for the shape
    check only)."""
    stack = np.stack([np.asarray(x, float).reshape(np.shape(full)) for x in drops])
    v = len(stack)
    return float((v - 1) / v * np.sum((stack - stack.mean(axis=0)) ** 2))


def _explained(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The least-squares fit of b by the columns of a (a @ c)."""
    coef, *_ = np.linalg.lstsq(a, b, rcond=None)
    return a @ coef


def _shrunk(explained: float, params: int, sigma2: float) -> float:
    """Explained power less its noise expectation p sigma^2, at least 0."""
    return max(explained - params * sigma2, 0.0)


def board_errors(result: CalibrationResult, views: list[View], target: Checkerboard
                 ) -> BoardErrors | None:
    """Read the board's errors from a calibration's residuals r (observed - projected, px).

    Per corner k of view v, with X the corner in the camera frame: J_xy = dproj/dX R[:, :2]
    carries an in-plane board displacement (m) into pixels, J_z = dproj/dX R[:, 2] an
    out-of-plane one, J_pose = dproj/dX [-[X]x, I] a change of the view's pose (which the
    calibration has fitted: r is orthogonal to it). Fitted together, with every view's
    pose columns (a print and a bend move with the board, a lens misfit stays in the image):

    1. **common**: offsets m_k (m) the same in every view, J_xy m_k in pixels, m restricted
       to the fields orthogonal to a rigid in-plane motion and a uniform scale of the board
       (those are poses and a distance). From m: its affine fit m ~ A (x - c) + b; the
       symmetric traceless part of A is the stretch s = sqrt(((A11 - A22)/2)^2 + ((A12 +
       A21)/2)^2), its axis phi; the rest of m is the print error, its power times 2N /
       (2N - 6) for the part a calibration absorbs.
    2. **fixed bend**: z = a xh^2 + b xh yh + c yh^2 (xh, yh: board coordinates about the
       pattern's centre over its half-extent) the same in every view, J_z z in pixels; its
       sag is max |z| over the lattice.
    3. **image field**: a polynomial of degree IMAGE_FIELD_DEGREE in the corner's pixel,
       the same in every view (the lens model's misfit).

    Then 4. **per-view bend**: the bowl of 2 fitted per view with its pose columns, on what
    1-3 leave. The noise in the stretch, the print error and the sag is the jackknife over
    views (each left out in turn; it follows noise that differs from corner to corner and
    view to view), taken off their squares. The stretch's **gain** is how much of a unit
    stretch along phi the estimator reads back once the linearised calibration (poses and
    intrinsics refitted) has taken its share. A part's power is what the fit of all loses
    without it; sigma^2, the noise per coordinate, is what none of 1-4 explains over its
    degrees of freedom (2 N V - 6 V - INTRINSIC_COUNT - 2 N - 2 terms - 3 V). None when
    fewer than 3 views hold the whole grid (a common offset needs views to agree on)."""
    cols, rows = target.inner_corners
    n = cols * rows
    data = []
    for v in views:
        if v.id not in result.poses or len(v.object_points) != n or v.corner_ids is not None:
            continue
        pose = result.poses[v.id]
        rot, t = pose[:3, :3], pose[:3, 3]
        points = v.object_points @ rot.T + t
        uv, ok = result.camera.project(points)
        if not ok.all() or not np.isfinite(v.image_points).all():
            continue
        jc = _camera_jacobian(result.camera, points)
        skew = np.zeros((n, 3, 3))
        skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -points[:, 2], points[:, 1], -points[:, 0]
        skew -= skew.transpose(0, 2, 1)
        data.append({"r": v.image_points - uv, "uv": uv, "jxy": jc @ rot[:, :2],
                     "intrinsics": _intrinsic_columns(result.camera, points),
                     "jz": jc @ rot[:, 2], "pose": np.concatenate([-jc @ skew, jc], axis=2)
                     .reshape(2 * n, 6)})
    if len(data) < 3:
        return None
    nv = len(data)
    total = float(sum(np.sum(d["r"] ** 2) for d in data))
    # the design: every view's pose columns (block diagonal), the common offsets' columns
    # (J_xy at corner k), a fixed bowl's (J_z times the bowl) and an image-fixed field's
    xy = target.object_points()[:, :2]
    centre = xy.mean(axis=0)
    half = float(np.abs(xy - centre).max())
    xh, yh = ((xy - centre) / half).T
    bowl = np.stack([xh * xh, xh * yh, yh * yh], axis=1)
    terms = [(i, j) for i in range(IMAGE_FIELD_DEGREE + 1)
             for j in range(IMAGE_FIELD_DEGREE + 1 - i)]
    scale = max(result.camera.width, result.camera.height) / 2
    poses = np.zeros((2 * n * nv, 6 * nv))
    corner = np.zeros((2 * n * nv, 2 * n))
    fixed = np.zeros((2 * n * nv, 3))
    field = np.zeros((2 * n * nv, 2 * len(terms)))
    for k, d in enumerate(data):
        rows_k = slice(2 * n * k, 2 * n * (k + 1))
        poses[rows_k, 6 * k:6 * k + 6] = d["pose"]
        blocks = np.zeros((n, 2, n, 2))
        blocks[np.arange(n), :, np.arange(n), :] = d["jxy"]
        corner[rows_k] = blocks.reshape(2 * n, 2 * n)
        fixed[rows_k] = (d["jz"][:, :, None] * bowl[:, None, :]).reshape(2 * n, 3)
        u = (d["uv"][:, 0] - result.camera.width / 2) / scale
        w = (d["uv"][:, 1] - result.camera.height / 2) / scale
        poly = np.stack([u ** i * w ** j for i, j in terms], axis=1)
        block = np.zeros((n, 2, 2 * len(terms)))
        block[:, 0, :len(terms)], block[:, 1, len(terms):] = poly, poly
        field[rows_k] = block.reshape(2 * n, -1)
    b = np.concatenate([d["r"].ravel() for d in data])
    # offsets that move the whole board rigidly or scale it are poses (and a distance): the
    # offsets' columns span only the fields orthogonal to those four
    rel = xy - centre
    similar = np.stack([np.c_[np.ones(n), np.zeros(n)], np.c_[np.zeros(n), np.ones(n)],
                        np.c_[-rel[:, 1], rel[:, 0]], rel], axis=0).reshape(4, 2 * n).T
    basis = np.linalg.svd(np.eye(2 * n) - similar @ np.linalg.pinv(similar))[0][:, :2 * n - 4]
    joint = np.c_[poses, corner @ basis, fixed, field]
    at = 6 * nv + 2 * n - 4  # where the bowl's 3 columns start

    def solved(rhs: np.ndarray, keep: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """1, 2 and 3 fitted together (a print and a bend move with the board, a lens
        misfit stays in the image): the common offsets m (N, 2) and the bowl's (3,)
        coefficients of residuals ``rhs``, from the rows ``keep``."""
        a, y = (joint, rhs) if keep is None else (joint[keep], rhs[keep])
        coef = np.linalg.lstsq(a, y, rcond=None)[0]
        return (basis @ coef[6 * nv:at]).reshape(n, 2), coef[at:at + 3]

    def offsets(rhs: np.ndarray, keep: np.ndarray | None = None) -> np.ndarray:
        return solved(rhs, keep)[0]

    m, bowl_coef = solved(b)
    fit_joint = _explained(joint, b)
    explained = float(np.sum(fit_joint ** 2))
    common = explained - float(np.sum(_explained(np.c_[poses, fixed, field], b) ** 2))
    image_field = explained - float(np.sum(_explained(np.c_[poses, corner @ basis, fixed], b)
                                           ** 2))
    fixed_bend = explained - float(np.sum(_explained(np.c_[poses, corner @ basis, field], b)
                                          ** 2))
    after = b - fit_joint
    view_bend, sags = 0.0, []
    for k, d in enumerate(data):
        rows_k = slice(2 * n * k, 2 * n * (k + 1))
        a = np.c_[d["pose"], fixed[rows_k]]
        coef = np.linalg.lstsq(a, after[rows_k], rcond=None)[0]
        view_bend += float(np.sum((a @ coef) ** 2) - np.sum(_explained(d["pose"],
                                                                       after[rows_k]) ** 2))
        sags.append(float(np.abs(bowl @ coef[6:]).max()))
    unexplained = float(np.sum(after ** 2)) - view_bend
    dof = 2 * n * nv - 6 * nv - INTRINSIC_COUNT - 2 * n - 2 * len(terms) - 3 * nv
    sigma2 = max(unexplained, 0.0) / max(dof, 1)
    # the print: stretch and i.i.d. error from the common offsets (m)
    stretch, phi, leftover = _stretch_of(m, xy, centre)
    # a unit stretch along phi, through the linearised calibration (poses and intrinsics
    # refitted: what is left of it is its residual), read back the same way: the gain
    unit = np.array([[math.cos(2 * phi), math.sin(2 * phi)],
                     [math.sin(2 * phi), -math.cos(2 * phi)]])
    stretched = np.concatenate([np.einsum("nij,nj->ni", d["jxy"], (xy - centre) @ unit.T)
                                .ravel() for d in data])
    full = np.c_[poses, np.concatenate([d["intrinsics"] for d in data])]
    gain = _stretch_of(offsets(stretched - _explained(full, stretched)), xy, centre)[0]
    # the noise in each estimate: the jackknife over views (each view left out in turn), which
    # follows noise that differs from corner to corner and view to view
    views_of_rows = np.repeat(np.arange(nv), 2 * n)
    drops = [solved(b, views_of_rows != k) for k in range(nv)]
    read = [_stretch_of(md, xy, centre) for md, _ in drops]
    ab = stretch * np.array([math.cos(2 * phi), math.sin(2 * phi)])
    stretch = math.sqrt(max(stretch ** 2 - _jackknife(
        [r[0] * np.array([math.cos(2 * r[1]), math.sin(2 * r[1])]) for r in read], ab), 0.0))
    iid_power = max(float(np.sum(leftover ** 2)) - _jackknife([r[2] for r in read], leftover),
                    0.0)
    print_error = math.sqrt(iid_power / n * (2 * n) / (2 * n - 6))
    fixed_signal = _shrunk(fixed_bend, 3, sigma2)
    lattice = np.stack(np.meshgrid(np.arange(-1, cols + 1), np.arange(-1, rows + 1)), -1
                       ).reshape(-1, 2) * target.square_size
    lx, ly = ((lattice - centre) / half).T
    lattice_bowl = np.stack([lx * lx, lx * ly, ly * ly], 1)
    z = lattice_bowl @ bowl_coef
    z_drop = [lattice_bowl @ c for _, c in drops]
    power = float(np.sum(z ** 2))
    sag = float(np.abs(z).max()) * (math.sqrt(max(power - _jackknife(z_drop, z), 0.0) / power)
                                    if power > 0 else 0.0)
    view_signal = _shrunk(view_bend, 3 * nv, sigma2)
    return BoardErrors(
        views=nv, corners=n, total=total, sigma_px=math.sqrt(sigma2), common=common,
        common_signal=_shrunk(common, 2 * n, sigma2), stretch=stretch,
        stretch_deg=math.degrees(phi), stretch_gain=gain,
        print_error_mm=print_error * 1e3,
        offsets_rms_mm=float(np.sqrt(np.mean(np.sum(m ** 2, axis=1)))) * 1e3,
        fixed_bend=fixed_bend, fixed_bend_signal=fixed_signal,
        bend_mm=sag * 1e3,
        image_field=image_field,
        image_field_signal=_shrunk(image_field, 2 * len(terms), sigma2),
        view_bend=view_bend, view_bend_signal=view_signal,
        view_bend_mm=float(np.sqrt(np.mean(np.square(sags)))) * 1e3
        * (math.sqrt(view_signal / view_bend) if view_bend > 0 else 0.0))


def board_section(real: BoardErrors | None, twin: BoardErrors | None,
                  rendered: dict[str, Any] | None) -> dict[str, Any]:
    """twin.json's ``board``: the real session's board errors (:func:`board_errors`), the
    deformation the twin was rendered with (new draws of those statistics) and the same
    reading of the twin's own residuals, part by part."""
    return {"real": None if real is None else real.record(), "rendered": rendered,
            "twin": None if twin is None else twin.record()}


def board_notes(section: dict[str, Any]) -> list[str]:
    """report.md's lines on the board: the estimates and each part of the residual power,
    real against twin (px^2 per corner, so that the two totals compare)."""
    real, twin = section.get("real"), section.get("twin")
    if real is None:
        return ["board errors: not estimated (a checkerboard seen whole in 3 views or more "
                "is needed)"]
    lines = [f"board read from the real residuals: print error {real['print_error_mm']:.3f} mm "
             f"RMS (i.i.d. per corner), stretch {real['stretch'] * 100:.3f} %, fixed bend "
             f"{real['bend_mm']:.3f} mm; per-view bend {real['view_bend_mm']:.3f} mm "
             f"(not rendered: one board shape serves every view); rendered: "
             f"{section.get('rendered') or 'the ideal board'}"]

    def per_corner(entry: dict[str, Any], key: str) -> float:
        return entry["shares"][key] * entry["rms_px"] ** 2

    parts = (("common", "common offsets (print)"), ("fixed_bend", "fixed bend"),
             ("image_field", "image-fixed field (lens model misfit)"),
             ("view_bend", "per-view bend"))
    for key, label in parts:
        text = f"{label}: real {per_corner(real, key):.4f} px^2 a corner"
        if twin is not None:
            text += f", twin {per_corner(twin, key):.4f}"
        lines.append(text)
    noise = f"noise per coordinate: real {real['sigma_px']:.3f} px"
    if twin is not None:
        noise += f", twin {twin['sigma_px']:.3f} px"
    return [*lines, noise]
