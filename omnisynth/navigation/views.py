"""Rendering for navigation: the teach drive's memory (a dataset) and the control-step views."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.navigation.spec import NavigationSpec
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.dataset import write_dataset
from omnisynth.render.encode import INTERLEAVED_RGB, frame_exposure
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.response import apply_response
from omnisynth.render.scene import Frame

ViewRenderer = Callable[[np.ndarray], np.ndarray]
"""T_world_cam (4x4) -> 8-bit RGB view (H, W, 3) (a raw Bayer sensor's: its mosaic in all three
channels, see :func:`view_renderer`)."""


def teach(spec: NavigationSpec, memory: Path, overwrite: bool = False,
          progress: Callable[[int, int, str], None] | None = None,
          executor: Any = None) -> dict[str, Any]:
    """Drive the teach path and write its views as a dataset in ``memory`` (resumable;
    ``executor``: render.executors, local by default); dataset.json's ``key_images`` lists
    the frames kept as key images."""

    extra = {"key_images": spec.key_frame_ids(),
             "key_image_rule": f"every {spec.key_spacing} m of the teach path",
             "teach_step_m": spec.teach_step}
    return write_dataset(spec.dataset, memory, progress=progress, extra=extra,
                         overwrite=overwrite, executor=executor)


def view_renderer(spec: NavigationSpec, camera: UnifiedCamera) -> ViewRenderer:
    """A renderer of the spec's scene seen by ``camera`` at ``step_spp`` samples per pixel,
    after the spec's camera response (seeded, so a pose always gives the same image) as the
    memory's images have it (render.encode.png_bytes): the fixed pattern of the dataset's
    seed (its one camera's), and with auto-exposure the view's own k on the posters
    (render.encode.frame_exposure, which needs the geometry layers: rendered only then). A
    raw Bayer sensor's view is its 8-bit mosaic repeated in R, G and B: its gray
    (:func:`gray_renderer`; OpenCV's weights sum to 1 in fixed point, so equal channels give
    the value back exactly) is the mosaic, what :func:`key_images` reads from the memory."""

    view_spec = dataclasses.replace(
        spec.dataset, camera=camera,
        render=dataclasses.replace(spec.dataset.render, spp=spec.step_spp))
    renderer = FrameRenderer(view_spec)
    response = spec.dataset.response
    geometry = response.auto_exposure is not None  # the board mask needs the first hits

    def render_rgb(t_world_cam: np.ndarray) -> np.ndarray:
        layers = renderer.render(Frame(index=0, T_world_cam=t_world_cam, targets=()),
                                 geometry=geometry)
        exposure = frame_exposure(view_spec, layers)[0]  # None without auto-exposure
        image = apply_response(layers[INTERLEAVED_RGB], response, np.random.default_rng(0),
                               exposure=exposure, pattern_seed=spec.dataset.seed)
        if image.ndim == 2:  # a raw Bayer mosaic: gray in three channels
            image = np.repeat(image[..., None], 3, axis=2)
        return image

    return render_rgb


def gray_renderer(render_rgb: ViewRenderer) -> ViewRenderer:
    """The same views in 8-bit gray (what the detecting tracker looks at)."""
    import cv2

    return lambda t_world_cam: cv2.cvtColor(render_rgb(t_world_cam), cv2.COLOR_RGB2GRAY)


def key_images(spec: NavigationSpec, memory: Path) -> list[np.ndarray]:
    """The memory's key images, 8-bit gray, in key order."""
    import cv2

    return [cv2.imread(str(memory / "images" / f"{fid}.png"), cv2.IMREAD_GRAYSCALE)
            for fid in spec.key_frame_ids()]
