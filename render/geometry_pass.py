"""The EXR's geometry layers: one ray through each pixel centre, intersected with the scene.

For the ``omnidir`` sensor of a frame, pixel (x, y) (integers, OpenCV: (0, 0) is the top-left
pixel) is lifted at its centre and the ray's first hit gives

    distance   = t (metres along the unit ray from the projection centre), 0 where no hit
    position.* = the hit point in the world frame (metres), 0 where no hit
    normal.*   = the shading normal at the hit (unit, world frame), 0 where no hit

These are, bit for bit, the ``depth``, ``position`` and ``sh_normal`` outputs of Mitsuba's
``aov`` integrator rendered at 1 sample per pixel by a stratified sampler without jitter (the
way omnisynth made them before; tests/render/test_geometry_pass.py compares the two on four scenes):
the same film sample, ``fmadd(pixel + 0.5, 1 / film size, -crop offset / film size)`` (Mitsuba
3's SamplingIntegrator::render_sample, src/render/integrator.cpp), the same
``scene.ray_intersect(ray, RayFlags.All, coherent=True)`` with the interaction zeroed where
it is invalid (src/integrators/aov.cpp), and the film's accumulation into zeros, which turns
-0.0 into +0.0. What it leaves out is the film: the 44-channel image block, its develop
pass and the channel slicing, about 10 ms of CPU a 640x480 frame of the 15 the aov pass took.

A frame with a pose table (render/sensor.py, **Time**) traces each pixel centre at its own
row's time (a rolling shutter) and at mid-exposure (a motion-blurred frame: the ray time
shutter_open + 0.5 (shutter_close - shutter_open)), so the layers hold the chief ray's hit,
the point the truth's mid-exposure pose projects.

A camera with a lens (render/lens.py: vignetting, a thin-lens aperture, a PSF) is traced in the
sensor's ``chief_rays()``: the layers are those of the pinhole chief ray through the pixel
centre (aperture 0, no PSF jitter), the ray the corner truth projects along, whatever blur the
RGB shows.
"""

from __future__ import annotations

import contextlib
from typing import Any

import numpy as np

GEOMETRY_CHANNELS = ("distance", "position.X", "position.Y", "position.Z",
                     "normal.X", "normal.Y", "normal.Z")
"""The layers :func:`geometry_layers` returns, in the EXR's order."""


def schedule_geometry(mi: Any, scene: Any, sensor: Any) -> list[Any]:
    """The geometry layers of ``sensor``'s full film as Dr.Jit arrays, traced and scheduled
    (``dr.schedule``): the next evaluation computes them in its own kernel, so a caller that
    schedules them before ``mi.render`` gets them from the render's launch, with no gap
    between the two passes in which Dr.Jit's workers would wait. Values: see the module."""
    import drjit as dr

    width, height = (int(n) for n in sensor.film().size())
    index = dr.arange(mi.UInt32, width * height)
    row = index // width
    column = index - row * width
    scale = mi.ScalarVector2f(1.0) / mi.ScalarVector2f(width, height)  # float32, as Mitsuba's
    offset = -mi.ScalarVector2f(sensor.film().crop_offset()) * scale
    film_sample = dr.fma(mi.Point2f(mi.Float(column), mi.Float(row)) + 0.5, scale, offset)
    # mid-exposure: the chief ray of a motion-blurred frame; shutter_open() itself otherwise
    time = sensor.shutter_open() + 0.5 * sensor.shutter_open_time() \
        if sensor.shutter_open_time() > 0 else sensor.shutter_open()
    with getattr(sensor, "chief_rays", contextlib.nullcontext)():  # a lens's rays: the pinhole's
        ray, _ = sensor.sample_ray_differential(time, 0.0, film_sample, mi.Point2f(0.5))
    hit = scene.ray_intersect(ray, mi.RayFlags.All, True)
    valid = hit.is_valid()
    values = [hit.t, hit.p.x, hit.p.y, hit.p.z,
              hit.sh_frame.n.x, hit.sh_frame.n.y, hit.sh_frame.n.z]
    layers = [dr.select(valid, v, 0.0) for v in values]
    layers = [dr.select(v == 0.0, 0.0, v) for v in layers]  # -0.0 -> +0.0, as the film's sum
    dr.schedule(layers)
    return layers


def geometry_arrays(layers: list[Any], width: int, height: int) -> dict[str, np.ndarray]:
    """:func:`schedule_geometry`'s arrays as (H, W) float32 numpy copies (evaluated first if
    nothing has yet): numpy's own memory, as ``np.array(mi.render(...))`` gives, since the
    writer thread may hold them after Dr.Jit's variables are gone."""
    import drjit as dr

    dr.eval(layers)  # a no-op when the render's launch computed them
    return {name: np.array(layer).reshape(height, width)
            for name, layer in zip(GEOMETRY_CHANNELS, layers, strict=True)}


def geometry_layers(mi: Any, scene: Any, sensor: Any) -> dict[str, np.ndarray]:
    """The geometry layers (H, W) float32 of ``sensor``'s full film, evaluated now."""
    width, height = (int(n) for n in sensor.film().size())
    return geometry_arrays(schedule_geometry(mi, scene, sensor), width, height)
