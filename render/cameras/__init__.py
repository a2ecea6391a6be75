"""The camera-model registry: one module per model, one interface.

==========  ===================================  ==================================================
name        class                                parameters, in order
==========  ===================================  ==================================================
``omnidir`` :class:`UnifiedCamera` (unified.py)  fu, fv, s, u0, v0, xi, k1, k2, p1, p2 (Mei /
                                                 cv2.omnidir; the renderer's default model)
``ucm``     :class:`UcmCamera` (ucm.py)          fx, fy, cx, cy, alpha (basalt's alpha form)
``ds``      :class:`DoubleSphereCamera`          fx, fy, cx, cy, xi, alpha
            (double_sphere.py)
``kb4``     :class:`KannalaBrandtCamera`         fx, fy, cx, cy, k1, k2, k3, k4 (cv2.fisheye)
            (kannala_brandt.py)
``eucm``    :class:`EucmCamera` (eucm.py)        fx, fy, cx, cy, alpha, beta (enhanced unified)
``pinhole_  :class:`PinholeRadtan8Camera`        fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6
radtan8``   (pinhole_radtan8.py)                 (OpenCV's rational model, mrcal's OPENCV8)
==========  ===================================  ==================================================

Every model is a frozen dataclass ``(width, height, *PARAMETER_NAMES)`` validated on
construction (:class:`CameraParameterError` names the field), with ``params()``,
``from_params(values, width, height)``, ``project(points) -> (pixels, valid)`` and
``unproject(pixels) -> (unit rays, valid)``, invalid entries NaN; each module's docstring
states the formulas and the valid region. Each class's ``LIFT`` (with ``LIFT_CONSTANTS``) is
its one lift and validity rule, array-generic (:class:`~omnisynth.render.cameras.base.ArrayOps`):
``unproject`` runs it on numpy in float64, the Mitsuba sensor ``omnidir`` (render/sensor.py,
``model = <name>``) on Dr.Jit in float32, so every model renders exactly. To add a model: write
its module with the same interface (and its ``LIFT`` touching no numpy), add it to
:data:`MODELS`, and add a case to ``tests/render/cameras/test_cameras.py`` and to
``MODEL_CASES`` in ``tests/render/test_sensor.py``.
"""

from __future__ import annotations

from omnisynth.render.cameras.base import CameraModelBase, CameraParameterError
from omnisynth.render.cameras.double_sphere import DoubleSphereCamera
from omnisynth.render.cameras.eucm import EucmCamera
from omnisynth.render.cameras.kannala_brandt import KannalaBrandtCamera
from omnisynth.render.cameras.pinhole_radtan8 import PinholeRadtan8Camera
from omnisynth.render.cameras.ucm import UcmCamera
from omnisynth.render.cameras.unified import INTRINSIC_NAMES, ORIFL190, UnifiedCamera

MODELS: dict[str, type[CameraModelBase]] = {
    cls.MODEL: cls
    for cls in (UnifiedCamera, UcmCamera, DoubleSphereCamera, KannalaBrandtCamera, EucmCamera,
                PinholeRadtan8Camera)
}
"""Registry name -> model class."""


def model(name: str) -> type[CameraModelBase]:
    """The model class registered as ``name``; an unknown name lists the known ones."""
    try:
        return MODELS[name]
    except KeyError:
        raise CameraParameterError(
            f"camera model: unknown {name!r}; known: {', '.join(MODELS)}") from None


__all__ = [
    "INTRINSIC_NAMES",
    "MODELS",
    "ORIFL190",
    "CameraModelBase",
    "CameraParameterError",
    "DoubleSphereCamera",
    "EucmCamera",
    "KannalaBrandtCamera",
    "PinholeRadtan8Camera",
    "UcmCamera",
    "UnifiedCamera",
    "model",
]
