"""Which images a ``calibrate`` run reads, and reading one as 8-bit grey.

IMAGES arguments are files, folders (their PNG and JPEG files, not recursing) or glob
patterns; the list is sorted by name with numbers compared as numbers (``2.jpg`` before
``10.jpg``) and has no duplicates. An image is read as stored (8 or 16 bit, mono or colour)
and converted to 8-bit grey: 16-bit values v -> round(v / 257); colour -> OpenCV's
``COLOR_BGR(A)2GRAY`` (0.299 R + 0.587 G + 0.114 B).

A file that cannot be read as a whole image (truncated, not an image, too large) is an
:class:`UnreadableImageError`: the caller reports it and goes on with the others.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from omnisynth.core.files import UnreadableFileError, read_capped
from omnisynth.validate.errors import ValidationError

SUFFIXES = (".png", ".jpg", ".jpeg")
MAX_IMAGE_BYTES = 256 << 20
"""Largest image file read (256 MiB: a 16-bit RGB PNG of 8192 x 8192 is 384 MiB raw and far
less compressed; more is not a photograph)."""
JPEG_START, JPEG_END = b"\xff\xd8", b"\xff\xd9"


class UnreadableImageError(ValueError):
    """One image cannot be used; the message names the file and why."""


@dataclass(frozen=True)
class Photo:
    """One image: ``path``, ``name`` (its file name, the view id), ``gray`` (H, W) uint8 and
    ``sha256``, the file's (empty for an image made in memory: the twin's)."""

    path: Path
    name: str
    gray: np.ndarray
    sha256: str = ""


def natural_key(path: Path) -> list:
    """Sort key comparing runs of digits as numbers: 2.jpg < 10.jpg."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", str(path))]


def collect_images(arguments: list[str | Path]) -> list[Path]:
    """The image files named by ``arguments`` (files, folders, globs), or ValidationError
    naming the argument that names none."""
    found: list[Path] = []
    for arg in arguments:
        text = str(arg)
        if "\0" in text:
            raise ValidationError("IMAGES: a path holds a NUL byte")
        path = Path(text)
        if path.is_dir():
            files = [p for p in path.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file()]
            if not files:
                raise ValidationError(f"{path}: holds no PNG or JPEG image")
        elif path.exists():
            if path.suffix.lower() not in SUFFIXES:
                raise ValidationError(f"{path}: not a PNG or JPEG file (the suffix must be "
                                      f"one of {', '.join(SUFFIXES)})")
            files = [path]
        else:
            files = [Path(p) for p in glob.glob(text)
                     if Path(p).suffix.lower() in SUFFIXES and Path(p).is_file()]
            if not files:
                raise ValidationError(f"{text}: no such file or folder, and no PNG or JPEG "
                                      f"image matches it as a pattern")
        found += files
    unique = {os.path.realpath(p): p for p in found}
    return sorted(unique.values(), key=natural_key)


def _bytes(path: Path) -> bytes:
    """The file's bytes: a regular file of at most MAX_IMAGE_BYTES, read with a bound."""
    try:
        return read_capped(path, MAX_IMAGE_BYTES)
    except UnreadableFileError as err:
        raise UnreadableImageError(f"{path}: {err}") from None


def to_gray8(image: np.ndarray) -> np.ndarray:
    """An image as OpenCV decodes it (H, W[, C], uint8 or uint16) -> (H, W) uint8 grey."""
    if image.dtype == np.uint16:
        image = np.rint(image.astype(np.float64) / 257.0).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise UnreadableImageError(f"sample type {image.dtype} (8 or 16 bit expected)")
    if image.ndim == 3:
        code = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}.get(image.shape[2])
        if code is None:
            raise UnreadableImageError(f"{image.shape[2]} channels (1, 3 or 4 expected)")
        image = cv2.cvtColor(image, code)
    return image


def read_photo(path: Path) -> Photo:
    """``path`` as 8-bit grey, or UnreadableImageError: a JPEG must end with its end-of-image
    marker (OpenCV decodes a truncated one without an error, its lower part grey)."""
    data = _bytes(path)
    if data[:2] == JPEG_START and not data.rstrip(b"\0")[-2:] == JPEG_END:
        raise UnreadableImageError(f"{path}: truncated JPEG (no end-of-image marker)")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None or image.size == 0:
        raise UnreadableImageError(f"{path}: not a readable PNG or JPEG image")
    try:
        gray = to_gray8(image)
    except UnreadableImageError as err:
        raise UnreadableImageError(f"{path}: {err}") from None
    return Photo(path=path, name=path.name, gray=gray, sha256=hashlib.sha256(data).hexdigest())


def common_size(photos: list[Photo]) -> tuple[int, int]:
    """The (width, height) every photo has, or ValidationError naming the odd ones out."""
    sizes: dict[tuple[int, int], list[str]] = {}
    for p in photos:
        sizes.setdefault((p.gray.shape[1], p.gray.shape[0]), []).append(p.name)
    if len(sizes) == 1:
        return next(iter(sizes))
    ranked = sorted(sizes.items(), key=lambda kv: -len(kv[1]))
    (w, h), most = ranked[0]
    others = "; ".join(f"{', '.join(names[:3])}{' ...' if len(names) > 3 else ''} are "
                       f"{sw}x{sh}" for (sw, sh), names in ranked[1:])
    raise ValidationError(f"IMAGES: mixed sizes: {len(most)} images are {w}x{h}, {others} "
                          f"(one camera and one size per calibration)")
