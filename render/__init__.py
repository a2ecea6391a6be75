"""omnisynth.render: how fisheye images are formed and written.

``render.register()`` registers the ``omnidir`` Mitsuba sensor for the active variant
(call it after ``mitsuba.set_variant``).
"""

from render.camera import ORIFL190, CameraParameterError, UnifiedCamera


def register() -> None:
    """Register the ``omnidir`` sensor plugin with Mitsuba for the active variant."""
    from render.sensor import register as _register

    _register()


__all__ = ["ORIFL190", "CameraParameterError", "UnifiedCamera", "register"]
