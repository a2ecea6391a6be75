"""One frame's layers from Mitsuba: the loaded scene, the path-traced RGB and the geometry pass.

The RGB is Mitsuba's path tracer through the ``omnidir`` sensor (render/sensor.py) with
``spp`` independent samples a pixel, seeded by (spec seed * 100003 + frame index) mod 2^32;
the geometry layers are one ray through each pixel centre (render/geometry_pass.py), the
``valid`` layer the model's validity mask (render/dataset_format.py: valid_mask). A camera
with a time offset, an exposure or a rolling shutter gets the frame's pose table
(render/scene.py: frame_pose_table; render/sensor.py: set_pose_table): each ray at its row's
and its sample's time. A camera with a lens (render/lens.py) renders through it (the sensor's
``lens_*`` entries); the geometry layers stay the pinhole chief ray's, and where a camera of
the spec has vignetting every frame gets the ``vignetting`` layer (V of each pixel centre's
chief ray; render/dataset_format.py: exr_channels).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from omnisynth import render
from omnisynth.core import interrupts
from omnisynth.render.allocator import retain_freed_memory
from omnisynth.render.cameras import CameraModelBase
from omnisynth.render.dataset_format import VIGNETTING_CHANNEL, exr_channels, valid_mask
from omnisynth.render.encode import INTERLEAVED_RGB
from omnisynth.render.geometry_pass import geometry_arrays, schedule_geometry
from omnisynth.render.lens import vignetting_layer
from omnisynth.render.preflight import check_memory, check_variant
from omnisynth.render.scene import Frame, frame_pose_table, omnidir_sensor_dict, scene_dict
from omnisynth.render.spec_types import DatasetSpec


class FrameRenderer:
    """Holds the loaded scene and renders one frame's RGB and geometry layers.

    Every call into Mitsuba runs inside :func:`omnisynth.core.interrupts.native_section`, so a
    Ctrl-C waits for the call to return instead of unwinding through native code.
    """

    def __init__(self, spec: DatasetSpec) -> None:
        for member in spec.frame_cameras:
            check_memory(member.camera.width, member.camera.height)
        check_variant(spec.render.variant)
        retain_freed_memory()  # each frame's arrays reuse the last one's pages (allocator.py)
        with interrupts.native_section():
            import mitsuba as mi  # heavy: imported when a renderer is made, not with the module

            render.register()
            self.mi = mi
            self.spec = spec
            self.scene = mi.load_dict(scene_dict(spec))
        # each camera's validity mask (numpy, float64 lifts) is made beside the first render
        pool = ThreadPoolExecutor(1, thread_name_prefix="omnisynth-valid")
        self._valid = {m.name: pool.submit(_float_mask, m.camera) for m in spec.frame_cameras}
        pool.shutdown(wait=False)
        self._vignetting: dict[str, np.ndarray] = {}  # each camera's layer, made once

    @property
    def valid(self) -> np.ndarray:
        """The first camera's ``valid`` layer (H, W) float32: 1 where the model lifts the
        pixel, else 0 (:meth:`valid_of` gives a rig camera's)."""
        return self.valid_of(self.spec.frame_cameras[0].name)

    def valid_of(self, camera: str) -> np.ndarray:
        """The ``valid`` layer of the camera called ``camera`` ("" for a one-camera spec)."""
        return self._valid[camera].result()

    def render(self, frame: Frame, geometry: bool = True) -> dict[str, np.ndarray]:
        """One frame's layers: R, G, B (float32 (H, W) views of the interleaved (H, W, 3)
        ``RGB``) and, unless ``geometry`` is False, the geometry layers and ``valid``."""
        with interrupts.native_section():
            return self._render(frame, geometry)

    def _render(self, frame: Frame, geometry: bool) -> dict[str, np.ndarray]:
        mi, spec = self.mi, self.spec
        camera = frame.camera_model or spec.camera
        sampler = {"type": "independent", "sample_count": spec.render.spp}
        table = frame_pose_table(spec, frame)
        sensor = mi.load_dict(omnidir_sensor_dict(camera, frame.T_world_cam, sampler,
                                                  exposure=frame.timing.exposure > 0,
                                                  lens=frame.lens))
        if table is not None:  # rolling shutter, exposure, time offset: a pose per ray
            sensor.set_pose_table(table.positions, table.quaternions, table.row_step,
                                  table.exposure_steps)
        seed = (spec.seed * 100003 + frame.stream) % 2**32  # Mitsuba takes a 32-bit seed
        # the geometry pass, scheduled first, is launched with the render's own kernel
        scheduled = schedule_geometry(mi, self.scene, sensor) if geometry else None
        rgb = np.array(mi.render(self.scene, sensor=sensor, seed=seed))
        layers = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2], INTERLEAVED_RGB: rgb}
        if scheduled is None:
            return layers
        layers.update(geometry_arrays(scheduled, camera.width, camera.height))
        layers["valid"] = self.valid_of(frame.camera)
        if VIGNETTING_CHANNEL in exr_channels(spec):  # V of each pixel centre's chief ray
            if frame.camera not in self._vignetting:
                self._vignetting[frame.camera] = vignetting_layer(camera, frame.lens)
            layers[VIGNETTING_CHANNEL] = self._vignetting[frame.camera]
        return layers


def _float_mask(camera: CameraModelBase) -> np.ndarray:
    """:func:`valid_mask` as float32 (the EXR layer)."""
    return valid_mask(camera).astype(np.float32)
