"""The camera a file format is given: the camera itself where the format holds it, else its
conversion to the model the format holds with the smallest error (a closed form first).

What ``omnisynth camera convert --to FORMAT`` and ``omnisynth calibrate --format FORMAT``
write: a Kannala-Brandt calibration asked for in mrcal's format becomes mrcal's OPENCV8
pinhole, fitted (:mod:`omnisynth.validate.models.conversion`), and says so.
"""

from __future__ import annotations

from typing import Any

from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.conversion import Conversion, closed_form, convert


def conversion_for(camera: Any, fmt: Any, model: str | None = None, flag: str = "--to"
                   ) -> Conversion | None:
    """The conversion that ``fmt`` (a :class:`~omnisynth.validate.models.camera_files.Format`)
    needs for ``camera`` (None: it holds the camera as it is); ``model`` forces the target
    model. ValidationError naming ``flag`` where no model of the format fits."""
    targets = dict(fmt.targets)
    if model is not None:
        if model not in targets:
            raise ValidationError(f"--model {model}: {fmt.description} cannot hold {model} "
                                  f"(it holds {', '.join(targets)})")
        if model == camera.MODEL and fmt.holds(camera) is None:
            return None
        return convert(camera, model, fixed=targets[model])
    if fmt.holds(camera) is None:
        return None
    for name, fixed in fmt.targets:  # a closed form first: exact
        exact = closed_form(camera, name)
        if exact is not None and all(getattr(exact, k) == v for k, v in fixed.items()) \
                and fmt.holds(exact) is None:
            return convert(camera, name, fixed=fixed)
    best = None
    for name, fixed in fmt.targets:
        try:
            conv = convert(camera, name, fixed=fixed)
        except ValueError:
            continue
        if best is None or (conv.worst_px, conv.mean_px) < (best.worst_px, best.mean_px):
            best = conv
    if best is None:
        raise ValidationError(f"{flag} {fmt.name}: the {camera.MODEL} camera converts to none "
                              f"of the models {fmt.description} holds ({', '.join(targets)})")
    return best
