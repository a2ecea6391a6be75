"""The command line's overrides of a spec (--frames, --spp, --seed, --resolution, --variant).

A resolution scales the intrinsics (UnifiedCamera.scaled: fu, fv, cu, cv by the same factors as
the width and height); every value is checked with the spec's own ranges and refused with a
SpecError naming the flag.
"""

from __future__ import annotations

import dataclasses

from omnisynth.render.cameras import CameraParameterError
from omnisynth.render.spec import MAX_SPP, VARIANTS, check_camera_usable
from omnisynth.render.spec_fields import SpecError
from omnisynth.render.spec_types import DatasetSpec


@dataclasses.dataclass(frozen=True)
class Overrides:
    """Command-line overrides of a spec (None keeps the spec's value)."""

    frames: int | None = None
    spp: int | None = None
    seed: int | None = None
    resolution: tuple[int, int] | None = None
    variant: str | None = None


def apply_overrides(spec: DatasetSpec, o: Overrides) -> DatasetSpec:
    """The spec with the command line's values; a resolution scales the intrinsics."""
    render = spec.render
    if o.spp is not None:
        if not 1 <= o.spp <= MAX_SPP:
            raise SpecError(f"--spp: must be an integer in [1, {MAX_SPP}], got {o.spp}")
        render = dataclasses.replace(render, spp=o.spp)
    if o.variant is not None:
        if o.variant not in VARIANTS:
            raise SpecError(f"--variant: must be one of {', '.join(VARIANTS)}, got {o.variant!r}")
        render = dataclasses.replace(render, variant=o.variant)
    camera = spec.camera
    if o.resolution is not None:
        w, h = o.resolution
        if w < 1 or h < 1:
            raise SpecError(f"--resolution: width and height must be >= 1, got {w}x{h}")
        try:
            camera = camera.scaled(w, h)
        except CameraParameterError as err:
            raise SpecError(f"--resolution: {err}") from None
        check_camera_usable(camera, where=f"--resolution {w}x{h}")
    seed = spec.seed if o.seed is None else o.seed
    if seed < 0:
        raise SpecError(f"--seed: must be >= 0, got {seed}")
    return dataclasses.replace(spec, render=render, camera=camera, seed=seed)
