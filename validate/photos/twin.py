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
from omnisynth.validate.records import CalibrationResult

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
              order: list[str], spp: int, seed: int) -> dict[str, Any]:
    """The spec (as parsed TOML) of the twin's render; frame k is view ``order[k]``."""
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
            "targets": [{"id": target.id, **target.record()}],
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
