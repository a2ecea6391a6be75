"""``omnisynth calibrate``: a folder of real photographs of a board, calibrated end to end.

Read the images (:mod:`.images`; an unreadable one is reported and skipped), find the image
circle (:mod:`.image_circle`), detect the board in every image with every detector that reads
it (:mod:`.detect`; the views come from ``detector``), run the calibrators of the registry
(:mod:`omnisynth.validate.calibrators.registry`), write each calibration in every format asked
for, and report what needs no truth (:mod:`.agreement`, :mod:`.report`). ``session.json``
keeps what the twin needs: the images, the target, the circle and every view's corners and
poses.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth.core.reporting import write_json
from omnisynth.render.targets import Checkerboard, Target
from omnisynth.validate.calibrators import registry as backends
from omnisynth.validate.calibrators.base import LOSSES, CalibrationInput, IterationProgress
from omnisynth.validate.detection.checkerboard import order_against_truth
from omnisynth.validate.detection.registry import checkerboard_detectors
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.metrics.model_fields import camera_fields
from omnisynth.validate.models.camera_files import (
    FORMATS,
    NamedCamera,
    read_camera_file,
    write_camera_file,
)
from omnisynth.validate.models.format_conversion import conversion_for
from omnisynth.validate.models.mrcal_bridge import MrcalCamera
from omnisynth.validate.models.results import MAX_CONVERSION_PX
from omnisynth.validate.photos import agreement
from omnisynth.validate.photos.detect import ImageRecord, detect_photos, detectors_for
from omnisynth.validate.photos.image_circle import (
    ImageCircle,
    find_image_circle,
    read_mask,
    whole_image,
)
from omnisynth.validate.photos.images import (
    Photo,
    UnreadableImageError,
    collect_images,
    common_size,
    read_photo,
)
from omnisynth.validate.photos.records import Session
from omnisynth.validate.photos.target_file import read_target
from omnisynth.validate.records import CalibrationResult, View

DEFAULT_DETECTOR = "classic"
"""The checkerboard detector whose corners a real session calibrates with (as validate's): on
BoofCV's 200-degree photographs sb and classic find the same 26 boards and agree to 0.29 px
(median), but sb puts two corners of 20.jpg, at the image circle's rim, 13 and 24 px from
where every calibration projects them (opencv-omnidir's RMS: 1.07 px from sb's corners, 0.43
px from classic's)."""
DEFAULT_FORMATS = ("json",)
SESSION_FILE = "session.json"


def applicable_calibrators() -> list[str]:
    """The registry's calibrators that work from corners alone (the photometric one needs a
    rendered dataset's camera response)."""
    return [n for n, c in backends.calibrators().items() if not c.needs_images]


@dataclass
class CalibrateSettings:
    """What to calibrate and how (the command line's flags, by name)."""

    images: list[str]
    target: Path
    calibrators: list[str] = field(default_factory=applicable_calibrators)
    detector: str = DEFAULT_DETECTOR
    formats: list[str] = field(default_factory=lambda: list(DEFAULT_FORMATS))
    mask: str = "auto"
    reference: Path | None = None
    loss: str = "linear"
    loss_scale: float = 1.0

    def validated(self, target: Target) -> CalibrateSettings:
        """Self, or ValidationError naming the flag out of range (before any image is read)."""
        known = backends.calibrators()
        for name in self.calibrators:
            if name not in known:
                raise ValidationError(f"--calibrator: unknown {name!r}; known: "
                                      f"{', '.join(applicable_calibrators())}")
            if known[name].needs_images:
                raise ValidationError(f"--calibrator {name}: needs a rendered dataset "
                                      f"(omnisynth validate); on photographs use one of "
                                      f"{', '.join(applicable_calibrators())}")
        if not self.calibrators:
            raise ValidationError("--calibrator: none given")
        unknown = [f for f in self.formats if f not in FORMATS]
        if unknown:
            raise ValidationError(f"--format: unknown {unknown[0]!r}; known: "
                                  f"{', '.join(FORMATS)}")
        readers = detectors_for(target)
        if self.detector not in readers:
            if target.TYPE != "checkerboard" and self.detector in checkerboard_detectors():
                self.detector = target.TYPE  # a fiducial target is read by its own detector
            else:
                raise ValidationError(f"--detector: must be one of {', '.join(readers)} for a "
                                      f"{target.TYPE} target, got {self.detector!r}")
        if self.loss not in LOSSES:
            raise ValidationError(f"--loss: must be one of {', '.join(LOSSES)}, got "
                                  f"{self.loss!r}")
        if not (math.isfinite(self.loss_scale) and self.loss_scale > 0):
            raise ValidationError(f"--loss-scale: must be a finite number > 0 pixels, got "
                                  f"{self.loss_scale}")
        self.calibrators = backends.in_run_order(self.calibrators, {})
        return self


@dataclass
class Progress:
    """Callbacks for long work (all optional)."""

    image: Callable[[str, bool], None] | None = None  # (image, it gave a view)
    skipped: Callable[[str], None] | None = None  # an unreadable image's message
    calibrator_started: Callable[[str, int], None] | None = None
    calibrator_done: Callable[[CalibrationResult], None] | None = None
    calibrator_iteration: IterationProgress | None = None


def read_photos(arguments: list[str], progress: Progress) -> tuple[list[Photo], list[dict]]:
    """The readable images and, for the others, ``{"image", "reason"}``; ValidationError
    when none is readable or their sizes differ."""
    paths = collect_images(arguments)
    photos, skipped = [], []
    for path in paths:
        try:
            photos.append(read_photo(path))
        except UnreadableImageError as err:
            skipped.append({"image": str(path), "reason": str(err)})
    if not photos:
        raise ValidationError(f"IMAGES: none of the {len(paths)} files is a readable image "
                              f"({skipped[0]['reason']})")
    for s in skipped:  # said once some image is readable (else the error above says it)
        if progress.skipped:
            progress.skipped(s["reason"])
    names = [p.name for p in photos]
    if len(set(names)) != len(names):
        twice = next(n for n in names if names.count(n) > 1)
        raise ValidationError(f"IMAGES: two images are named {twice} (the file name is the "
                              f"view's id)")
    common_size(photos)
    return photos, skipped


def image_circle(mask: str, photos: list[Photo], width: int, height: int) -> ImageCircle:
    """``--mask``: ``auto`` (found from the images), ``none`` (the whole image) or a file."""
    if mask == "auto":
        return find_image_circle([p.gray for p in photos])
    if mask == "none":
        return whole_image(width, height, "none (--mask none)")
    return read_mask(Path(mask), width, height)


def run_session(settings: CalibrateSettings, progress: Progress | None = None,
                target: Target | None = None) -> Session:
    """Detect and calibrate (module docstring); nothing is written. ``target``: the board
    when it is known already (the twin's run), else read from ``settings.target``."""
    progress = progress or Progress()
    target = target if target is not None else read_target(settings.target)
    settings = settings.validated(target)
    reference = None
    if settings.reference is not None:
        reference = read_camera_file(settings.reference)
    photos, skipped = read_photos(settings.images, progress)
    height, width = photos[0].gray.shape
    circle = image_circle(settings.mask, photos, width, height)
    views, records = detect_photos(photos, target, settings.detector, circle,
                                   compare=detectors_for(target), progress=progress.image)
    if not views:
        reasons = sorted({r.reason for r in records[settings.detector]})
        where = Path(settings.images[0]) if len(settings.images) == 1 else "IMAGES"
        raise ValidationError(f"{where}: no usable board in any of the {len(photos)} images "
                              f"(detector {settings.detector}: {'; '.join(reasons)})")
    given = CalibrationInput(views, width, height, loss=settings.loss,
                             loss_scale=settings.loss_scale,
                             progress=progress.calibrator_iteration)

    def started(name: str) -> None:
        if progress.calibrator_started:
            progress.calibrator_started(name, len(views))

    results = backends.run_all(settings.calibrators, given, started, progress.calibrator_done,
                               parallel=True)
    if not any(r.status == "ok" for r in results.values()):
        first = next(iter(results.values()))
        raise ValidationError(f"IMAGES: no calibration succeeded on the {len(views)} view(s) "
                              f"found ({first.name}: {first.reason}); nothing written")
    ref_camera = None
    if reference is not None:
        ref_camera = next(iter(reference.cameras.values())).camera
    return Session(photos, skipped, target, circle, width, height, settings.detector, views,
                   records, results, ref_camera,
                   None if reference is None else str(settings.reference))


def write_calibration(out: Path, result: CalibrationResult, formats: list[str]
                      ) -> list[dict[str, Any]]:
    """``calibration_<name>.<suffix>`` in every format (converted where the format cannot hold
    the model, and said); returns one entry per format."""
    written = []
    for name in formats:
        fmt = FORMATS[name]
        path = out / f"calibration_{result.name}{'' if name == 'json' else '.' + name}" \
                     f"{fmt.suffix}"
        camera = result.camera
        entry: dict[str, Any] = {"format": name, "file": path.name}
        try:
            if isinstance(camera, MrcalCamera) and name == "mrcal":
                path.write_text(camera.cameramodel)  # as mrcal wrote it
                written.append(entry)
                continue
            if isinstance(camera, MrcalCamera) and name != "json":
                raise ValidationError(f"mrcal's {camera.lensmodel} has no {name} form")
            conv = None if isinstance(camera, MrcalCamera) else conversion_for(camera, fmt,
                                                                               flag="--format")
            if conv is not None:
                if conv.worst_px > MAX_CONVERSION_PX:
                    raise ValidationError(f"{fmt.description} holds no model within "
                                          f"{MAX_CONVERSION_PX} px of it: the closest, "
                                          f"{conv.camera.MODEL}, "
                                          f"{conv.shortfall(MAX_CONVERSION_PX)}")
                camera = conv.camera
                entry["converted"] = {"model": camera.MODEL, "method": conv.method,
                                      "mean_px": conv.mean_px, "max_px": conv.max_px}
            write_camera_file(path, name, [NamedCamera("cam0", camera, (result.camera.width,
                                                                        result.camera.height))])
        except (ValidationError, ValueError, TypeError) as err:
            entry = {"format": name, "file": None, "reason": str(err)}
        written.append(entry)
    return written


def calibration_record(result: CalibrationResult, views: list[View]) -> dict[str, Any]:
    """A calibration as report.json gives it (no truth): status, fit, parameters, time."""
    entry: dict[str, Any] = {"status": result.status, "seconds": result.seconds}
    if result.status != "ok":
        entry["reason"] = result.reason
        return entry
    entry.update(camera_fields(result.camera))
    entry.update({"rms_px": result.rms_px, "std": result.std,
                  "views_used": len(result.poses) or len(views),
                  "dropped_views": result.dropped_views,
                  "reinitialised_views": result.reinitialised_views, "notes": result.notes})
    if result.xi_interval is not None:
        entry["xi_profile_interval"] = list(result.xi_interval)
        entry["xi_trusted"] = result.xi_trusted
    return entry


def session_record(session: Session, settings: CalibrateSettings) -> dict[str, Any]:
    """``session.json``: what the twin renders from (images, target, circle, corners,
    every calibration's camera file and poses)."""
    views = [{"image": v.id, "object_points": v.object_points.tolist(),
              "image_points": v.image_points.tolist(),
              "corner_ids": None if v.corner_ids is None else v.corner_ids.tolist()}
             for v in session.views]
    poses = {n: {k: p.tolist() for k, p in r.poses.items()}
             for n, r in session.results.items() if r.status == "ok"}
    return {"kind": "omnisynth calibrate session", "width": session.width,
            "height": session.height,
            "images": {p.name: str(p.path.resolve()) for p in session.photos},
            "image_sha256": {p.name: p.sha256 for p in session.photos},
            "target": {"id": session.target.id, **session.target.record()},
            "circle": session.circle.record(), "detector": session.detector,
            "views": views, "poses": poses, "calibrators": list(session.results),
            "settings": {"images": [str(p.path.resolve()) for p in session.photos],
                         "target": str(Path(settings.target).resolve()),
                         "calibrators": settings.calibrators, "detector": settings.detector,
                         "formats": settings.formats,
                         "mask": settings.mask if settings.mask in ("auto", "none")
                         else str(Path(settings.mask).resolve()),
                         "reference": None if settings.reference is None
                         else str(Path(settings.reference).resolve()),
                         "loss": settings.loss, "loss_scale": settings.loss_scale}}


def settings_of(record: dict[str, Any]) -> CalibrateSettings:
    """The settings a session.json was made with (to run the same session again); KeyError,
    TypeError or ValueError naming the field where it is malformed."""
    s = record["settings"]
    for key, kind in (("images", list), ("calibrators", list), ("formats", list),
                      ("target", str), ("detector", str), ("mask", str), ("loss", str)):
        if not isinstance(s.get(key), kind) or (kind is list and not s[key]):
            raise ValueError(f"settings.{key}: must be a non-empty {kind.__name__}")
    if not all(isinstance(v, str) for v in (*s["images"], *s["calibrators"], *s["formats"])):
        raise ValueError("settings: images, calibrators and formats must hold strings")
    return CalibrateSettings(images=list(s["images"]), target=Path(s["target"]),
                             calibrators=list(s["calibrators"]), detector=s["detector"],
                             formats=list(s["formats"]), mask=s["mask"],
                             reference=None if s["reference"] is None else Path(s["reference"]),
                             loss=s["loss"], loss_scale=float(s["loss_scale"]))


def write_session(out: Path, session: Session, settings: CalibrateSettings) -> dict[str, Any]:
    """Write every calibration, session.json and the circle's mask into ``out``; returns
    report.json's content (the report itself: :mod:`.report`)."""
    started = time.perf_counter()
    entries = {}
    for name, result in session.results.items():
        entries[name] = calibration_record(result, session.views)
        if result.status == "ok" and result.camera is not None:
            entries[name]["files"] = write_calibration(out, result, settings.formats)
    cv2.imwrite(str(out / "image_circle.png"), session.circle.mask.astype(np.uint8) * 255)
    write_json(out / SESSION_FILE, session_record(session, settings))
    report = {
        "kind": "omnisynth calibrate report",
        "images": {"given": len(session.photos) + len(session.skipped),
                   "read": len(session.photos), "skipped": session.skipped,
                   "width": session.width, "height": session.height},
        "target": {"id": session.target.id, **session.target.record()},
        "image_circle": session.circle.record(),
        "detector": session.detector,
        "detection": detection_summary(session),
        "calibrations": entries,
        **agreement.no_truth_sections(session),
    }
    report["seconds_writing"] = time.perf_counter() - started
    return report


def _aligned(record: ImageRecord, like: ImageRecord, target: Target) -> np.ndarray:
    """``record``'s corners in ``like``'s order: a board whose pattern a half turn maps onto
    itself (a checkerboard with an even number of inner corners in all) has two canonical
    orders, and two detectors may pick different ones."""
    if not isinstance(target, Checkerboard):
        return record.points
    cols, rows = target.inner_corners
    return order_against_truth(record.points, like.points, cols, rows)


def detection_summary(session: Session) -> dict[str, Any]:
    """Per detector: images with a view, corners found, and every image's record; and the
    distance between two detectors' corners where both found the board."""
    out: dict[str, Any] = {}
    for name, records in session.records.items():
        out[name] = {"images_with_view": sum(r.used for r in records),
                     "images": len(records),
                     "corners_in_views": int(sum(len(r.points) for r in records if r.used)),
                     "per_image": [r.record() for r in records]}
    names = list(session.records)
    if len(names) == 2:
        a, b = (session.records[n] for n in names)
        d = [np.linalg.norm(ra.points - _aligned(rb, ra, session.target), axis=1)
             for ra, rb in zip(a, b, strict=True)
             if ra.used and rb.used and len(ra.points) == len(rb.points)]
        if d:
            all_d = np.concatenate(d)
            out["between"] = {"detectors": names, "images": len(d),
                              "median_px": float(np.median(all_d)),
                              "p95_px": float(np.percentile(all_d, 95)),
                              "max_px": float(all_d.max())}
    return out
