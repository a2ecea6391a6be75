"""Exact synthetic projections of the paper's camera (no rendering), as solver views."""

from __future__ import annotations

import numpy as np

from omnisynth.render.cameras import ORIFL190, UnifiedCamera
from omnisynth.render.spec import load_spec
from omnisynth.render.synthetic import synthetic_corners
from omnisynth.validate.records import View
from tests.conftest import SCENES


def synthetic_views(n_views: int = 20, sigma: float = 0.0, seed: int = 0,
                    camera: UnifiedCamera = ORIFL190, pose_seed: int = 1
                    ) -> tuple[list[View], dict[str, np.ndarray]]:
    """Views of the calibration spec's board; returns the views and T_cam_target by id."""
    spec = load_spec(SCENES / "orifl190_calib.toml")
    corners = synthetic_corners(spec, n_views, sigma, seed, pose_seed, camera)
    views = [View(c.id, c.object_points, c.image_points) for c in corners]
    return views, {c.id: c.T_cam_target for c in corners}
