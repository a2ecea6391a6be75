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
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.response import apply_response
from omnisynth.render.scene import Frame

ViewRenderer = Callable[[np.ndarray], np.ndarray]
"""T_world_cam (4x4) -> 8-bit RGB view (H, W, 3)."""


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
    after the spec's camera response (seeded, so a pose always gives the same image)."""

    renderer = FrameRenderer(dataclasses.replace(
        spec.dataset, camera=camera,
        render=dataclasses.replace(spec.dataset.render, spp=spec.step_spp)))

    def render_rgb(t_world_cam: np.ndarray) -> np.ndarray:
        layers = renderer.render(Frame(index=0, T_world_cam=t_world_cam, targets=()),
                                 geometry=False)
        rgb = np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)
        return apply_response(rgb, spec.dataset.response, np.random.default_rng(0))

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
