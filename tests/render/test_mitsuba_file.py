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
    # the scene's texture is only a sha256 in dataset.json: Mitsuba cannot load the embedded
    # XML, so which corners its shapes hide is not re-derived, and verify says so
    notes: list[str] = []
    assert verify_dataset(tmp_path / "moved", notes=notes) == []
    assert any(n.startswith("corners_hidden: not re-derived") for n in notes), notes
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
        '<scene version="3.0.0"><shape type="no_such_plugin"/></scene>')
    spec = parse_spec(spec_dict(), base=tmp_path)
    with pytest.raises((SpecError, DatasetError)) as err:
        write_dataset(spec, tmp_path / "ds")
    assert str(err.value).startswith("scene.mitsuba: Mitsuba cannot load")
    assert not (tmp_path / "ds").exists()


def _scene(tmp_path, body: str, name: str = "scene.xml") -> None:
    (tmp_path / name).write_text(f'<scene version="3.0.0">{body}</scene>')


def _spec_error(tmp_path, **scene) -> str:
    with pytest.raises(SpecError) as err:
        parse_spec(spec_dict(**scene), base=tmp_path)
    assert "\n" not in str(err.value)
    return str(err.value)


MESH = '<shape type="{kind}"><string name="filename" value="{name}"/></shape>'
TRIANGLE = "v -1 -1 4.5\nv 1 -1 4.5\nv 0 1 4.5\nf 1 2 3\n"
"""A triangle 0.55 m behind the tests' board (z = 3.95): at z = 3, before it, it hid every
corner once the truth knew occlusion."""


def test_a_mesh_outside_the_scene_folder_is_refused_and_no_file_is_echoed(tmp_path):
    """A ply shape named /etc/passwd made Mitsuba print the file's first line in the error;
    now a name outside the scene's folder is refused before any file is opened, and a file
    inside it that is no PLY file is refused without showing its bytes."""
    secret = "root:x:0:0:secret-line"
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "passwd").write_text(secret + "\n")
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "link.ply").symlink_to(tmp_path / "outside" / "passwd")
    (tmp_path / "scenes" / "fake.ply").write_text(secret + "\n")
    cases = {"/etc/passwd": "must name a file inside the scene file's folder (a relative path "
                            "without '..')",
             "../outside/passwd": "must name a file inside the scene file's folder",
             "$mesh": "a $parameter in a file name is not supported",
             "link.ply": "outside the scene file's folder",
             "fake.ply": "not a ply file (it does not start with b'ply\\n'); the file's bytes "
                         "are not shown"}
    for name, why in cases.items():
        _scene(tmp_path / "scenes", MESH.format(kind="ply", name=name))
        message = _spec_error(tmp_path, mitsuba="scenes/scene.xml")
        assert message.startswith('scene.mitsuba: scenes/scene.xml: <shape type="ply"> <string '
                                  'name="filename">: '), message
        assert why in message and "secret" not in message and "root:" not in message, message


@pytest.mark.parametrize("body, why", [
    ('<path value="/etc"/>', "<path> elements are not supported"),
    ('<shape type="obj"><string name="$n" value="m.obj"/></shape>',
     "a $parameter in a property's name is not supported"),
    ('<include filename="scene.xml"/>', "includes nested more than 15 deep"),
    ('<shape type="obj"><string name="filename" value="fifo.obj"/></shape>',
     "fifo.obj: not a regular file"),
    ('<shape type="obj"><string name="filename" value="m\x01.obj"/></shape>', ""),
])
def test_what_a_scene_may_name_is_checked_at_spec_time(tmp_path, body, why):
    import os

    os.mkfifo(tmp_path / "fifo.obj")
    (tmp_path / "scene.xml").write_text(f'<scene version="3.0.0">{body}</scene>')
    message = _spec_error(tmp_path)
    assert message.startswith("scene.mitsuba: ") and why in message, message


def test_a_fifo_a_device_or_a_nul_as_the_scene_file_is_one_line(tmp_path):
    """A FIFO hung the spec's reading and /dev/zero read until memory ran out; a NUL in the
    name raised ValueError: embedded null byte."""
    import os

    from tests.render.test_trajectory import in_child

    os.mkfifo(tmp_path / "fifo.xml")
    for name, why in (("fifo.xml", "not a regular file"), ("/dev/zero", "not a regular file"),
                      ("a\x00b.xml", "no NUL byte")):
        code = ("from pathlib import Path\nfrom omnisynth.render.spec import parse_spec\n"
                "from omnisynth.render.spec_fields import SpecError\n"
                "from tests.render.test_mitsuba_file import spec_dict\n"
                f"try:\n    parse_spec(spec_dict(mitsuba={name!r}), base=Path({str(tmp_path)!r}))\n"
                "except SpecError as err:\n    print(err)\n")
        line = in_child(code, timeout=30).strip()
        assert line.startswith("scene.mitsuba: ") and why in line, line


def _mesh_scene(root) -> None:
    """A scene that includes a file holding an obj mesh and a bitmap texture."""
    (root / "parts").mkdir(exist_ok=True)
    (root / "parts" / "mesh.obj").write_text(TRIANGLE)
    cv2.imwrite(str(root / "parts" / "wall.png"), np.full((8, 8, 3), 128, np.uint8))
    (root / "parts" / "shapes.xml").write_text(
        '<scene version="3.0.0"><sensor type="perspective"/>'
        '<shape type="obj"><string name="filename" value="parts/mesh.obj"/>'
        '<bsdf type="diffuse"><texture type="bitmap" name="reflectance">'
        '<string name="filename" value="parts/wall.png"/></texture></bsdf></shape></scene>')
    _scene(root, '<include filename="parts/shapes.xml"/>')


def test_the_files_a_scene_includes_and_loads_are_inputs_of_the_run_key(tmp_path):
    """An included file and an obj mesh were not in the run key: with the mesh changed between
    two runs the dataset mixed frames of both and verify said ok. Now the included text is
    embedded, the mesh and the texture are hashed, and any change is another key; a dataset's
    own record reproduces the key (what verify parses)."""
    import hashlib

    from omnisynth.render.dataset_format import run_key

    _mesh_scene(tmp_path)
    spec = parse_spec(spec_dict(), base=tmp_path)
    mesh = spec.inputs["parts/mesh.obj"]
    assert mesh == {"sha256": hashlib.sha256(TRIANGLE.encode()).hexdigest(),
                    "size": len(TRIANGLE), "what": '<shape type="obj">'}
    assert spec.inputs["parts/wall.png"]["what"] == '<texture type="bitmap">'
    assert "text" in spec.inputs["parts/shapes.xml"]
    versions = {"mitsuba": "x"}
    key = run_key(spec, versions)
    again = parse_spec(spec.source, inputs=json.loads(json.dumps(spec.inputs)))  # verify's way
    assert run_key(again, versions) == key
    for name, change in (("parts/mesh.obj", TRIANGLE.replace("v 0 1 4.5", "v 0 2 4.5")),
                         ("parts/shapes.xml", (tmp_path / "parts" / "shapes.xml").read_text()
                          .replace("perspective", "thinlens"))):
        before = (tmp_path / name).read_text()
        (tmp_path / name).write_text(change)
        assert run_key(parse_spec(spec_dict(), base=tmp_path), versions) != key, name
        (tmp_path / name).write_text(before)
    assert run_key(parse_spec(spec_dict(), base=tmp_path), versions) == key


def test_mitsuba_loads_the_checked_scene_and_refuses_a_file_changed_since(tmp_path,
                                                                          mitsuba_llvm):
    """The include is spliced in from its recorded text and every name made absolute; a mesh
    changed after the spec was read (a run's frames would mix two meshes) is refused."""
    from omnisynth.render.mitsuba_file import scene_file_objects, scene_xml

    _mesh_scene(tmp_path)
    spec = parse_spec(spec_dict(), base=tmp_path)
    xml = scene_xml(spec)
    assert "<include" not in xml and "<sensor" not in xml
    assert f'value="{(tmp_path / "parts" / "mesh.obj").resolve()}"' in xml
    assert len([k for k in scene_file_objects(spec) if "shape" in k]) == 1
    (tmp_path / "parts" / "mesh.obj").write_text(TRIANGLE.replace("v 0 1 4.5", "v 0 2 4.5"))
    with pytest.raises(SpecError, match=r"^scene.mitsuba: parts/mesh.obj changed since the "
                                        r"spec was read .*a changed file is a new run$"):
        scene_file_objects(spec)


def test_mitsubas_own_error_never_quotes_a_files_bytes(tmp_path, mitsuba_llvm):
    """A file that starts as a PLY file and is not one: Mitsuba quotes the token it cannot
    parse; the message keeps the file's name and drops the token."""
    (tmp_path / "bad.ply").write_text("ply\nsecret-token here\n")
    _scene(tmp_path, MESH.format(kind="ply", name="bad.ply"))
    spec = parse_spec(spec_dict(), base=tmp_path)
    with pytest.raises(SpecError) as err:
        write_dataset(spec, tmp_path / "ds", dry_run=True)
    assert str(err.value).startswith("scene.mitsuba: Mitsuba cannot load")
    assert "secret" not in str(err.value) and "bad.ply" in str(err.value), err.value


@pytest.mark.slow
def test_a_changed_mesh_is_a_new_run_not_a_resumed_one(tmp_path, mitsuba_llvm):
    """Rendering again after the mesh changed: the finished dataset is not taken as this
    run's (the run-key mismatch: refused without --overwrite), and it lists the mesh's sha256
    as an input that verify cannot re-read from the dataset."""
    from omnisynth.render.dataset_format import input_files

    _mesh_scene(tmp_path)
    small = spec_dict()
    small["camera"] = {"width": 64, "height": 48, "fu": 87.1, "fv": 86.8, "u0": 32.7,
                       "v0": 23.2, "xi": 2.916}
    small["render"] = {"spp": 1, "max_depth": 2}
    small["views"]["frames"] = small["views"]["frames"][:1]
    data = write_dataset(parse_spec(small, base=tmp_path), tmp_path / "ds")
    listed = {f.name: f for f in input_files(data)}
    assert listed["parts/mesh.obj"].embedded is False and listed["scene.xml"].embedded
    from omnisynth.validate.dataset.verify import verify_dataset

    notes: list[str] = []  # verify says what it cannot check: the mesh is only a sha256
    assert verify_dataset(tmp_path / "ds", notes=notes) == []
    assert any(n.startswith("inputs[parts/mesh.obj]") and "cannot be checked" in n
               for n in notes), notes
    original = (tmp_path / "ds" / "dataset.json").read_bytes()
    record = json.loads(original)
    scene = next(k for k in record["inputs"] if k.endswith("scene.xml"))
    record["inputs"][scene]["text"] += "<!-- edited -->"  # embedded text no longer its sha256
    (tmp_path / "ds" / "dataset.json").write_text(json.dumps(record))
    assert any("inputs[" in p and "does not match its sha256" in p
               for p in verify_dataset(tmp_path / "ds", full=False, records=True))
    (tmp_path / "ds" / "dataset.json").write_bytes(original)
    (tmp_path / "parts" / "mesh.obj").write_text(TRIANGLE.replace("v 0 1 4.5", "v 0 2 4.5"))
    with pytest.raises(DatasetError, match="different spec or settings"):
        write_dataset(parse_spec(small, base=tmp_path), tmp_path / "ds")
