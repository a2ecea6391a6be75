"""[scene] mitsuba = "scene.xml" (render/mitsuba_file.py): a user's Mitsuba 3 scene file
under our fisheye, with our target and light on top; its geometry layers reproject to the
pixel centres within the bounds of tests/render/test_sensor.py (the same test, the same bound)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from omnisynth.render.dataset import write_dataset
from omnisynth.render.dataset_format import DatasetError
from omnisynth.render.spec import parse_spec
from omnisynth.render.spec_fields import SpecError
from tests.render.test_sensor import _load, assert_hits_reproject

SCENE_XML = """<scene version="3.0.0">
  <!-- the user's own camera and integrator: replaced by ours -->
  <sensor type="perspective"><float name="fov" value="40"/>
    <film type="hdrfilm"><integer name="width" value="32"/><integer name="height" value="32"/>
    </film></sensor>
  <integrator type="direct"/>
  <bsdf type="diffuse" id="walls">
    <texture type="bitmap" name="reflectance"><string name="filename" value="tex/wall.png"/>
    </texture></bsdf>
  <!-- a 6 x 4 x 8 m box seen from inside, a sphere lamp and a small mesh-free block -->
  <shape type="cube"><transform name="to_world"><scale x="3" y="2" z="4"/></transform>
    <boolean name="flip_normals" value="true"/><ref id="walls"/></shape>
  <shape type="sphere"><point name="center" x="0.5" y="-1.2" z="1.0"/>
    <float name="radius" value="0.3"/>
    <emitter type="area"><rgb name="radiance" value="8"/></emitter></shape>
  <shape type="cube"><transform name="to_world"><scale value="0.3"/>
    <translate x="-1.0" y="0.8" z="2.0"/></transform>
    <bsdf type="diffuse"><rgb name="reflectance" value="0.2, 0.6, 0.3"/></bsdf></shape>
  <emitter type="constant"><rgb name="radiance" value="0.05"/></emitter>
</scene>
"""


def spec_dict(**scene) -> dict:
    return {"name": "xml_room",
            "camera": {"width": 160, "height": 120, "fu": 217.65, "fv": 217.09,
                       "u0": 81.84, "v0": 57.97, "xi": 2.916},
            "render": {"spp": 2, "max_depth": 3},
            "scene": {"environment": 0.0, "mitsuba": "scene.xml",
                      "lights": [{"position": [0.0, -1.0, -1.0], "radius": 0.2,
                                  "radiance": 6.0}], **scene},
            "targets": [{"id": "board", "inner_corners": [6, 4], "square_size": 0.1,
                         "border": 0.05, "position": [-0.3, -0.3, 3.95]}],
            "views": {"mode": "list", "frames": [
                {"origin": [0.0, 0.3, 0.0], "target": [0.0, 0.1, 1.0]},
                {"origin": [1.0, 0.5, -1.0], "target": [2.0, 1.0, -2.5]}]}}


@pytest.fixture(scope="module")
def xml_dataset(tmp_path_factory, mitsuba_llvm):
    root = tmp_path_factory.mktemp("xml")
    (root / "tex").mkdir()
    rng = np.random.default_rng(4)
    cv2.imwrite(str(root / "tex" / "wall.png"),
                rng.integers(40, 220, size=(64, 64, 3), dtype=np.uint8))
    (root / "scene.xml").write_text(SCENE_XML)
    spec = parse_spec(spec_dict(), base=root)
    out = root / "ds"
    write_dataset(spec, out)
    return out


@pytest.mark.slow
def test_a_mitsuba_scene_files_geometry_reprojects_to_the_pixel_centres(xml_dataset):
    data = _load(xml_dataset)
    for frame in data["frames"]:
        assert_hits_reproject(data, frame, beyond_90=500)  # the closed box
    # the user's sensor is gone: our fisheye's size; the box's walls (its texture, found
    # beside the file) and the green block are seen, and our board is on top
    image = cv2.imread(str(xml_dataset / data["frames"][0]["image"]))
    assert image.shape == (120, 160, 3) and image.std() > 10
    board = data["frames"][0]["targets"][0]
    assert sum(board["corners_valid"]) == 24
    assert data["inputs"]["scene.xml"]["text"] == SCENE_XML


@pytest.mark.slow
def test_the_dataset_verifies_without_the_scene_file(xml_dataset, tmp_path):
    import shutil

    from omnisynth.validate.dataset.verify import verify_dataset

    shutil.copytree(xml_dataset, tmp_path / "moved")
    assert verify_dataset(tmp_path / "moved") == []
    data = json.loads((tmp_path / "moved" / "dataset.json").read_text())
    entry = data["inputs"]["scene.xml"]  # another scene file (a brighter lamp): another run
    entry["text"] = entry["text"].replace('value="8"', 'value="9"')
    (tmp_path / "moved" / "dataset.json").write_text(json.dumps(data))
    assert any("run_key" in p for p in verify_dataset(tmp_path / "moved"))


@pytest.mark.parametrize(("text", "message"), [
    ("not xml at all", "scene.mitsuba: not an XML file"),
    ("<shape type='cube'/>", "scene.mitsuba: not a Mitsuba 3 scene file (its root must be "
                             "<scene version=\"3.0.0\">, got <shape>)"),
])
def test_a_file_that_is_not_a_scene_is_refused_at_spec_time(tmp_path, text, message):
    (tmp_path / "scene.xml").write_text(text)
    with pytest.raises(SpecError) as err:
        parse_spec(spec_dict(), base=tmp_path)
    assert str(err.value).startswith(message)


def test_a_scene_mitsuba_cannot_load_is_refused_before_the_folder_is_touched(tmp_path,
                                                                             mitsuba_llvm):
    (tmp_path / "scene.xml").write_text(
        '<scene version="3.0.0"><shape type="obj"><string name="filename" '
        'value="missing.obj"/></shape></scene>')
    spec = parse_spec(spec_dict(), base=tmp_path)
    with pytest.raises((SpecError, DatasetError)) as err:
        write_dataset(spec, tmp_path / "ds")
    assert str(err.value).startswith("scene.mitsuba: Mitsuba cannot load")
    assert not (tmp_path / "ds").exists()
