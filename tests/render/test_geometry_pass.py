"""render/geometry_pass.py against Mitsuba's own ``aov`` integrator (depth, position,
sh_normal at one unjittered sample per pixel, the way the layers were made before): the same
floats, bit for bit, on the board, the textured room, a distorted and skewed lens, and a
user's Mitsuba scene file (meshes, a sphere lamp, flipped normals)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.geometry_pass import GEOMETRY_CHANNELS, geometry_layers
from omnisynth.render.overrides import Overrides, apply_overrides
from omnisynth.render.scene import build_frames, centre_sampler, omnidir_sensor_dict
from omnisynth.render.spec import load_spec, parse_spec
from tests.conftest import SCENES
from tests.render.test_mitsuba_file import SCENE_XML, spec_dict


def _aov_layers(mi, scene, spec, frame) -> dict[str, np.ndarray]:
    sensor = mi.load_dict(omnidir_sensor_dict(spec.camera, frame.T_world_cam, centre_sampler()))
    aov = mi.load_dict({"type": "aov", "aovs": "dd:depth,pp:position,nn:sh_normal"})
    image = np.array(mi.render(scene, sensor=sensor, integrator=aov))
    return {name: image[..., k] for k, name in enumerate(GEOMETRY_CHANNELS)}


def _assert_same_bits(mi, spec, frames=3):
    renderer = FrameRenderer(spec)
    for frame in build_frames(spec)[:frames]:
        sensor = mi.load_dict(omnidir_sensor_dict(spec.camera, frame.T_world_cam,
                                                  {"type": "independent", "sample_count": 4}))
        ours = geometry_layers(mi, renderer.scene, sensor)
        theirs = _aov_layers(mi, renderer.scene, spec, frame)
        for name in GEOMETRY_CHANNELS:
            assert ours[name].dtype == np.float32 and ours[name].shape == theirs[name].shape
            same = ours[name].view(np.uint32) == theirs[name].view(np.uint32)
            assert same.all(), f"frame {frame.id} {name}: {np.count_nonzero(~same)} pixels differ"
        # not vacuous: the frame sees geometry (a calibration board fills a few % of a view)
        assert np.count_nonzero(ours["distance"] > 0) > 200


@pytest.mark.parametrize("name", ["orifl190_calib.toml", "room_views.toml",
                                  "distorted_calib.toml"])
def test_the_geometry_layers_are_the_aov_integrators(mitsuba_llvm, name):
    spec = apply_overrides(load_spec(SCENES / name), Overrides(resolution=(160, 120)))
    _assert_same_bits(mitsuba_llvm, spec)


def test_the_geometry_layers_of_a_mitsuba_scene_file_are_the_aov_integrators(tmp_path,
                                                                              mitsuba_llvm):
    (tmp_path / "tex").mkdir()
    cv2.imwrite(str(tmp_path / "tex" / "wall.png"), np.random.default_rng(4).integers(
        40, 220, size=(64, 64, 3), dtype=np.uint8))
    (tmp_path / "scene.xml").write_text(SCENE_XML)
    _assert_same_bits(mitsuba_llvm, parse_spec(spec_dict(), base=tmp_path), frames=2)
