"""The command line's overrides of a spec (--frames, --spp, --seed, --resolution, --variant).

A resolution scales the intrinsics (render/cameras/scaling.py: the focal lengths and the
principal point by the same factors as the width and height), of every camera of a rig, which
must then share one size; every value is checked with the spec's own ranges and refused with a
SpecError naming the flag.
"""

from __future__ import annotations

import dataclasses

from omnisynth.render.cameras import CameraModelBase, CameraParameterError
from omnisynth.render.cameras.scaling import scaled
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
    camera, rig = spec.camera, spec.rig
    if o.resolution is not None:
        w, h = o.resolution
        if w < 1 or h < 1:
            raise SpecError(f"--resolution: width and height must be >= 1, got {w}x{h}")
        if rig is not None and len({m.camera.size for m in rig}) > 1:
            sizes = ", ".join(f"{m.name} {m.camera.width}x{m.camera.height}" for m in rig)
            raise SpecError(f"--resolution: the rig's cameras have different sizes ({sizes}); "
                            "one resolution cannot scale them all (edit the spec)")
        camera = _scaled(camera, w, h, f"--resolution {w}x{h}")
        if rig is not None:
            rig = tuple(dataclasses.replace(m, camera=_scaled(m.camera, w, h,
                                                              f"--resolution {w}x{h} ({m.name})"))
                        for m in rig)
    seed = spec.seed if o.seed is None else o.seed
    if seed < 0:
        raise SpecError(f"--seed: must be >= 0, got {seed}")
    return dataclasses.replace(spec, render=render, camera=camera, seed=seed, rig=rig)


def _scaled(camera: CameraModelBase, width: int, height: int, where: str) -> CameraModelBase:
    """``camera`` on a ``width`` x ``height`` sensor (render/cameras/scaling.py), checked."""
    try:
        out = scaled(camera, width, height)
    except CameraParameterError as err:
        raise SpecError(f"--resolution: {err}") from None
    check_camera_usable(out, where=where)
    return out
