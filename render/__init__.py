"""omnisynth.render: how fisheye images are formed and written.

``omnisynth.render.register()`` registers the ``omnidir`` Mitsuba sensor for the active variant
(call it after ``mitsuba.set_variant``).
"""

if __name__ != "omnisynth.render":  # the folder is installed as omnisynth.render only
    raise ImportError(f"import omnisynth.render, not {__name__!r} (pip install -e . first)")

from omnisynth.render.cameras import ORIFL190, CameraParameterError, UnifiedCamera


def register() -> None:
    """Register the ``omnidir`` sensor plugin with Mitsuba for the active variant."""
    from omnisynth.render.sensor import register as _register  # imports Mitsuba: lazy

    _register()


__all__ = ["ORIFL190", "CameraParameterError", "UnifiedCamera", "register"]
