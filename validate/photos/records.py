"""What a calibration of photographs produced (:class:`Session`): what the report, the
agreement measures and the twin read."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from omnisynth.render.targets import Target
from omnisynth.validate.photos.detect import ImageRecord
from omnisynth.validate.photos.image_circle import ImageCircle
from omnisynth.validate.photos.images import Photo
from omnisynth.validate.records import CalibrationResult, View


@dataclass
class Session:
    """Everything a calibration of photographs produced, for the report and the twin."""

    photos: list[Photo]
    skipped: list[dict[str, str]]
    target: Target
    circle: ImageCircle
    width: int
    height: int
    detector: str
    views: list[View]
    records: dict[str, list[ImageRecord]]
    results: dict[str, CalibrationResult]
    reference: Any | None = None
    reference_file: str | None = None
