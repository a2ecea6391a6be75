"""Read a calibration made elsewhere, in any camera-file format
(:mod:`omnisynth.validate.models.camera_files`: OpenCV FileStorage YAML / XML, a Kalibr camchain,
basalt calibration.json, camodocal YAML, a mrcal .cameramodel, omnisynth JSON), as the
unified-model camera the commands work with.

A camera of another model is converted to the unified model
(:mod:`omnisynth.validate.models.conversion`: exact where a closed form exists, else fitted over
the image) and the conversion's pixel difference is logged; a conversion worse than
:data:`MAX_CONVERSION_PX` anywhere over the image
is refused. A calibration holds for one image size: the file's own (``image_width`` /
``image_height``, ``resolution``, ``imagersize``, ``width`` / ``height``) is compared with the
dataset's (:func:`read_result`), and every file omnisynth writes with a camera states it."""

from __future__ import annotations

import logging
from pathlib import Path

from omnisynth.render.cameras import CameraModelBase, CameraParameterError, UnifiedCamera
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files import (
    MAX_IMAGE_SIZE,
    read_camera_file,
    write_camera_file,
)
from omnisynth.validate.models.camera_files.opencv import check_matrices as _check_matrices
from omnisynth.validate.models.conversion import convert

MAX_CONVERSION_PX = 0.5
"""Largest pixel difference over the image a conversion to the unified model may leave for a
command that needs a unified camera (half a pixel: beyond, results would judge the conversion,
not the calibration)."""

log = logging.getLogger(__name__)

__all__ = ["MAX_CONVERSION_PX", "MAX_IMAGE_SIZE", "_check_matrices", "read_calibration",
           "read_result", "to_unified", "write_opencv_yaml"]


def _read(path: str | Path, flag: str, size: tuple[int, int]
          ) -> tuple[CameraModelBase, tuple[int, int] | None]:
    cf = read_camera_file(path, size=size, flag=flag)
    if len(cf.cameras) > 1:
        raise ValidationError(f"{flag} {path}: holds {len(cf.cameras)} cameras "
                              f"({', '.join(cf.cameras)}); {flag} takes one: write it to a file "
                              f"of its own with omnisynth camera convert {path} --camera NAME "
                              "--to json --out ONE.json")
    named = cf.camera(None)
    return named.camera, named.stated_size


def to_unified(camera: CameraModelBase, where: str) -> UnifiedCamera:
    """``camera`` as a unified-model camera: itself, its closed form, or a fit over the image
    whose largest pixel difference is at most :data:`MAX_CONVERSION_PX` (logged)."""
    if isinstance(camera, UnifiedCamera):
        return camera
    try:
        conv = convert(camera, UnifiedCamera.MODEL)
    except CameraParameterError as err:
        raise ValidationError(f"{where}: its {camera.MODEL} camera cannot be converted to the "
                              f"unified model ({err})") from None
    if conv.worst_px > MAX_CONVERSION_PX:
        raise ValidationError(f"{where}: its {camera.MODEL} camera converts to the unified "
                              f"model {conv.shortfall(MAX_CONVERSION_PX)}")
    log.warning("%s: %s camera converted to the unified model (%s): mean %.3g px, max %.3g px "
                "over the image", where, camera.MODEL,
                "exact" if conv.exact else "fitted", conv.mean_px, conv.max_px)
    assert isinstance(conv.camera, UnifiedCamera)
    return conv.camera


def read_calibration(path: str | Path, flag: str, size: tuple[int, int]
                     ) -> tuple[UnifiedCamera, tuple[int, int] | None]:
    """The camera of a calibration file as a unified-model camera, and the image size the file
    states (None when it states none: the camera is then built at ``size``). Every problem is
    a one-line ValidationError naming ``flag`` and the file: unreadable, empty, binary or not
    UTF-8, not valid YAML / JSON, a missing key, a string or a bool where a number belongs, NaN
    or infinity, a wrong number of values, several cameras, a conversion over
    :data:`MAX_CONVERSION_PX`."""
    camera, stated = _read(path, flag, size)
    return to_unified(camera, f"{flag} {path}"), stated


def read_result(path: str | Path, width: int, height: int, flag: str = "--result",
                scale: bool = False, size_of: str = "the dataset's") -> UnifiedCamera:
    """Read a calibration file for images of ``width`` x ``height`` (the dataset's). Errors are
    one-line ValidationErrors naming ``flag``, the option the user gave the file with.

    The file's own image size (OpenCV ``image_width`` / ``image_height``, Kalibr
    ``resolution: [w, h]``, omnisynth JSON ``width`` / ``height``, ...) must be the dataset's:
    another size is refused, or with ``scale`` the camera is scaled to the dataset's
    (:meth:`UnifiedCamera.scaled`, --scale-calibration). A file that states no size is taken
    at the dataset's size. A camera of another model is converted first (:func:`to_unified`).
    """
    camera, stated = _read(path, flag, (width, height))
    if stated is not None and stated != (width, height) and not scale:
        raise ValidationError(f"{flag} {path}: calibrated for {stated[0]}x{stated[1]} images, "
                              f"{size_of} are {width}x{height} (pass --scale-calibration to "
                              "scale it)")
    unified = to_unified(camera, f"{flag} {path}")
    if stated is None or stated == (width, height):
        return unified
    return unified.scaled(width, height)


def write_opencv_yaml(path: str | Path, camera: UnifiedCamera) -> None:
    """Write K, D, xi (and the image size) as OpenCV FileStorage, as omnidir users keep them."""
    write_camera_file(path, "opencv", camera)
