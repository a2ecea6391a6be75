"""The same lens on a resized sensor, for every model of the registry.

A sensor resized from W x H to W' x H' (the same lens, the same field of view, pixels of
another size) maps pixel (u, v) to ((u + 0.5) W'/W - 0.5, (v + 0.5) H'/H - 0.5) in OpenCV's
pixel convention (pixel centres at integers): every model's pixel coordinates are an affine
image of its normalised ones, so the focal lengths and the skew scale by the factors and the
principal point follows the rule above; every other parameter (xi, alpha, beta, k1 ...) is a
property of the lens and stays. The parameters are recognised by their registry names.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TypeVar

from omnisynth.render.cameras.base import CameraModelBase

SCALE_X = ("fx", "fu", "s")
"""Parameters in pixels along x: multiplied by W'/W."""
SCALE_Y = ("fy", "fv")
"""Parameters in pixels along y: multiplied by H'/H."""
CENTRE_X = ("cx", "u0")
CENTRE_Y = ("cy", "v0")
"""Principal point coordinates: c' = (c + 0.5) W'/W - 0.5 (and H'/H for y)."""

Camera = TypeVar("Camera", bound=CameraModelBase)


def scaled(camera: Camera, width: int, height: int) -> Camera:
    """``camera`` on a ``width`` x ``height`` sensor (module docstring); the model's own checks
    run on the result (a size out of range raises CameraParameterError naming it)."""
    sx, sy = width / camera.width, height / camera.height
    changes: dict[str, float | int] = {"width": width, "height": height}
    for name in camera.PARAMETER_NAMES:
        value = getattr(camera, name)
        if name in SCALE_X:
            changes[name] = value * sx
        elif name in SCALE_Y:
            changes[name] = value * sy
        elif name in CENTRE_X:
            changes[name] = (value + 0.5) * sx - 0.5
        elif name in CENTRE_Y:
            changes[name] = (value + 0.5) * sy - 0.5
    return replace(camera, **changes)
