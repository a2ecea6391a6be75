"""Exact synthetic corner projections (no rendering), for solver tests and benchmarks."""

from __future__ import annotations

import dataclasses

import numpy as np

from omnisynth.core.geometry import transform_points
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.render.poses import random_views
from omnisynth.render.spec_types import AroundTargetViews, DatasetSpec


@dataclasses.dataclass(frozen=True)
class SyntheticView:
    id: str
    object_points: np.ndarray  # (N, 3) metres, target frame
    image_points: np.ndarray  # (N, 2) pixels: exact projection + N(0, sigma^2) noise
    T_cam_target: np.ndarray


def synthetic_corners(spec: DatasetSpec, n_views: int, sigma_px: float = 0.0, seed: int = 0,
                      pose_seed: int = 1, camera: UnifiedCamera | None = None
                      ) -> list[SyntheticView]:
    """The spec's target seen from ``n_views`` of its random poses (seeded by ``pose_seed``),
    corners projected with ``camera`` (default: the spec's) plus noise seeded by ``seed``."""
    if not isinstance(spec.views, AroundTargetViews):
        raise ValueError("synthetic_corners needs a spec with views.mode = 'around_target'")
    camera = camera or spec.camera
    placed = next(t for t in spec.targets if t.board.id == spec.views.target)
    views_spec = dataclasses.replace(spec.views, count=n_views)
    poses = random_views(camera, placed, views_spec, np.random.default_rng(pose_seed))
    obj = placed.board.object_points()
    rng = np.random.default_rng(seed)
    out = []
    for k, pose in enumerate(poses):
        uv, _ = camera.project(transform_points(pose, obj))
        out.append(SyntheticView(f"v{k:02d}", obj, uv + rng.normal(0.0, sigma_px, uv.shape),
                                 pose))
    return out
