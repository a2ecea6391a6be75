"""The navigation's step views (omnisynth/navigation/views.py) under the sensor's effects: a raw
Bayer sensor's view is its mosaic (gray in three channels), an auto-exposed view has its own
k on the posters, the fixed pattern is the dataset's (its seed), as the memory's images."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from omnisynth.navigation import load_navigation_spec
from omnisynth.navigation.robot import camera_pose
from omnisynth.navigation.views import gray_renderer, view_renderer
from omnisynth.render.encode import board_mask
from omnisynth.render.response import apply_response, auto_exposure, base_exposure
from omnisynth.render.scene import Frame
from omnisynth.render.spec import parse_spec
from tests.conftest import SCENES

NOISE = {"full_well": 2000.0, "read_noise": 2.0}


def _spec(response: dict):
    """scenes/navigation.toml at 64 x 48 (its camera scaled), 1 spp, with ``response``."""
    spec = load_navigation_spec(SCENES / "navigation.toml", keys=2)
    source = dict(spec.dataset.source, response=response)
    dataset = parse_spec(source)  # the spec's [response] parsed as a spec's is
    camera = spec.dataset.camera.scaled(64, 48)
    dataset = dataclasses.replace(spec.dataset, response=dataset.response, camera=camera,
                                  render=dataclasses.replace(spec.dataset.render, spp=1))
    spec = dataclasses.replace(spec, dataset=dataset, step_spp=1)
    return spec, camera, camera_pose(spec.key_poses()[1], spec.camera_height)


def _layers(spec, camera, pose, geometry):
    """The view's layers as view_renderer renders them (the same seed: the same image)."""
    from omnisynth.render.frame_renderer import FrameRenderer

    view = dataclasses.replace(spec.dataset, camera=camera,
                               render=dataclasses.replace(spec.dataset.render, spp=1))
    layers = FrameRenderer(view).render(Frame(index=0, T_world_cam=pose, targets=()),
                                        geometry=geometry)
    return view, layers


def test_a_raw_bayer_view_is_its_mosaic_and_its_gray_the_mosaic(mitsuba_llvm):
    spec, camera, pose = _spec({"noise": NOISE, "bayer": {"pattern": "RGGB", "output": "raw"},
                                "fixed_pattern": {"prnu": 0.02, "dsnu": 4.0}})
    view = view_renderer(spec, camera)(pose)
    gray = gray_renderer(view_renderer(spec, camera))(pose)
    _, layers = _layers(spec, camera, pose, geometry=False)
    mosaic = apply_response(layers["RGB"], spec.dataset.response, np.random.default_rng(0),
                            pattern_seed=spec.dataset.seed)
    assert mosaic.shape == (48, 64) and view.shape == (48, 64, 3)
    assert all(np.array_equal(view[..., c], mosaic) for c in range(3))
    assert np.array_equal(gray, mosaic)


def test_the_views_fixed_pattern_is_the_datasets(mitsuba_llvm):
    """Seeded by the dataset's seed (8), not by the view's noise generator's (0)."""
    spec, camera, pose = _spec({"noise": NOISE, "fixed_pattern": {"prnu": 0.05, "dsnu": 20.0}})
    view = view_renderer(spec, camera)(pose)
    _, layers = _layers(spec, camera, pose, geometry=False)
    for seed, same in ((spec.dataset.seed, True), (0, False)):
        expected = apply_response(layers["RGB"], spec.dataset.response,
                                  np.random.default_rng(0), pattern_seed=seed)
        assert np.array_equal(view, expected) == same


def test_an_auto_exposed_view_has_its_own_exposure(mitsuba_llvm):
    spec, camera, pose = _spec({"auto_exposure": {"statistic": "mean", "target": 0.5}})
    response = spec.dataset.response
    view = view_renderer(spec, camera)(pose)
    view_spec, layers = _layers(spec, camera, pose, geometry=True)
    board = board_mask(view_spec, layers)
    k, record = auto_exposure(layers["RGB"], board, response)
    assert record["board_pixels"] > 0 and k != pytest.approx(base_exposure(response))
    assert np.array_equal(view, apply_response(layers["RGB"], response, None, exposure=k))
    assert not np.array_equal(view, apply_response(layers["RGB"], response, None))
