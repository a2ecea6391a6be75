"""``omnisynth verify``: every corruption the issue lists is caught with a line naming the file;
validate and motion refuse a dataset that fails the quick check unless --no-verify."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from omnisynth.commands import main
from omnisynth.render.dataset_folder import sha256_file
from omnisynth.render.exr import read_exr, write_exr
from omnisynth.validate.dataset.verify import verify_dataset, verify_inputs
from omnisynth.validate.errors import ValidationError
from tests.conftest import ROOT, with_render

SHA = "sha256 does not match dataset.json (changed or replaced)"


@pytest.fixture
def dataset(calib8_dataset, tmp_path):
    """A private copy of the 8-frame calibration dataset (written with --frames 8)."""
    out = tmp_path / "ds"
    shutil.copytree(calib8_dataset, out)
    return out


@pytest.fixture(scope="module")
def two_frames_base(calib8_dataset, tmp_path_factory):
    """The dataset's first 2 frames, as ``render --frames 2`` writes them (quick to verify)."""
    out = tmp_path_factory.mktemp("two") / "ds"
    raw = json.loads((calib8_dataset / "dataset.json").read_text())
    raw["frames"] = raw["frames"][:2]
    keep = {f[key] for f in raw["frames"] for key in ("image", "exr")}
    raw["files"] = {name: digest for name, digest in raw["files"].items() if name in keep}
    keep |= {f"frames/{f['id']}.json" for f in raw["frames"]}  # the writer's sidecars
    for name in keep:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(calib8_dataset / name, out / name)
    (out / "dataset.json").write_text(json.dumps(raw, indent=1))
    return out


@pytest.fixture
def two_frames(two_frames_base, tmp_path):
    out = tmp_path / "two"
    shutil.copytree(two_frames_base, out)
    return out


def _edit(root, change):
    """Apply ``change`` to dataset.json's content and write it back."""
    raw = json.loads((root / "dataset.json").read_text())
    change(raw)
    (root / "dataset.json").write_text(json.dumps(raw, indent=1))


def _relist(root, *names):
    """Record the files' current sha256 in dataset.json (so only other checks can fail)."""
    def change(raw):
        for name in names:
            raw["files"][name] = sha256_file(root / name)
    _edit(root, change)


def _first_visible(raw, frame):
    return raw["frames"][frame]["targets"][0]["corners_valid"].index(True)


def test_the_unmodified_dataset_passes_both_checks(calib8_dataset, two_frames):
    for root in (calib8_dataset, two_frames):  # 8 and 2 of the spec's 25 frames
        assert verify_dataset(root) == []
        assert verify_dataset(root, full=False) == []
        verify_inputs(root)  # does not raise


def test_a_zeroed_checksum(two_frames):
    _edit(two_frames, lambda raw: raw["files"].update({"images/0001.png": "0" * 64}))
    for full in (True, False):
        assert verify_dataset(two_frames, full=full) == [f"images/0001.png: {SHA}"]


def test_two_swapped_pngs(two_frames):
    a, b = two_frames / "images/0000.png", two_frames / "images/0001.png"
    data_a, data_b = a.read_bytes(), b.read_bytes()
    a.write_bytes(data_b)
    b.write_bytes(data_a)
    assert verify_dataset(two_frames, full=False) == [f"images/0000.png: {SHA}",
                                                      f"images/0001.png: {SHA}"]
    problems = verify_dataset(two_frames)
    assert f"images/0000.png: {SHA}" in problems and f"images/0001.png: {SHA}" in problems
    # each image is also another frame's camera response, not its own EXR's
    assert any(p.startswith("images/0001.png: is not the camera response of exr/0001.exr")
               for p in problems)
    assert all(p.startswith(("images/0000.png", "images/0001.png")) for p in problems)


def test_a_png_at_half_size(two_frames):
    path = two_frames / "images/0001.png"
    with Image.open(path) as img:
        img.resize((320, 240)).save(path)
    _relist(two_frames, "images/0001.png")
    line = "images/0001.png: 320x240 pixels, the camera's size is 640x480"
    assert verify_dataset(two_frames, full=False) == [line]
    assert verify_dataset(two_frames) == [line]


def test_a_truncated_exr(two_frames, capfd):
    path = two_frames / "exr/0001.exr"
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    _relist(two_frames, "exr/0001.exr")
    capfd.readouterr()
    problems = verify_dataset(two_frames)
    assert len(problems) == 1 and problems[0].startswith("exr/0001.exr: not a readable EXR (")
    assert capfd.readouterr().err == ""  # OpenEXR's own complaints are kept off the terminal


def test_an_exr_missing_a_layer(two_frames):
    path = two_frames / "exr/0000.exr"
    layers = read_exr(path)
    del layers["normal.Z"]
    write_exr(path, layers)
    _relist(two_frames, "exr/0000.exr")
    line = "exr/0000.exr: missing layer(s) normal.Z"
    assert verify_dataset(two_frames, full=False) == [line]
    assert verify_dataset(two_frames) == [line]


def test_an_edited_xi_in_every_camera_form(two_frames):
    def change(raw):
        cam = raw["camera"]
        cam["xi"] = cam["parameters"]["xi"] = cam["kalibr"]["intrinsics"][0] = 2.95
    _edit(two_frames, change)
    assert verify_dataset(two_frames, full=False) == []  # checksums and sizes are intact
    problems = verify_dataset(two_frames)
    assert "dataset.json: camera.xi: 2.95, but the spec's camera at 640x480 has 2.916" in problems
    assert any(p.startswith("dataset.json: run_key: does not match") for p in problems)
    corner_lines = [p for p in problems if ".corners_px[" in p and "from the spec's" in p]
    assert len(corner_lines) == 2  # every frame's truth moves
    assert not any("camera.K/D/xi" in p or "camera.kalibr" in p for p in problems)


def test_camera_forms_that_disagree(two_frames):
    _edit(two_frames, lambda raw: raw["camera"]["K"][0].__setitem__(0, 871.0))
    problems = verify_dataset(two_frames)
    assert problems == ["dataset.json: camera.K/D/xi: gives fu = 871.0, but "
                        "camera.parameters.fu is 870.6"]


def test_an_edited_pose(two_frames):
    _edit(two_frames, lambda raw: raw["frames"][1]["T_cam_world"][0].__setitem__(
        3, raw["frames"][1]["T_cam_world"][0][3] + 0.01))
    assert verify_dataset(two_frames, full=False) == []
    problems = verify_dataset(two_frames)
    assert len(problems) == 1
    assert problems[0].startswith("dataset.json: frames[1] (0001).T_cam_world: differs from "
                                  "the spec's pose by 0.01 ")


def test_an_edited_corner(two_frames):
    raw = json.loads((two_frames / "dataset.json").read_text())
    k = _first_visible(raw, 1)
    _edit(two_frames, lambda raw: raw["frames"][1]["targets"][0]["corners_px"][k].__setitem__(
        0, raw["frames"][1]["targets"][0]["corners_px"][k][0] + 0.5))
    problems = verify_dataset(two_frames)
    assert len(problems) == 1
    assert problems[0].startswith(f"dataset.json: frames[1] (0001).targets[0] (board)."
                                  f"corners_px[{k}]: 0.5 px from the spec's projection")


def test_a_corner_moved_by_less_than_the_tolerance_passes(two_frames):
    raw = json.loads((two_frames / "dataset.json").read_text())
    k = _first_visible(raw, 1)
    _edit(two_frames, lambda raw: raw["frames"][1]["targets"][0]["corners_px"][k].__setitem__(
        0, raw["frames"][1]["targets"][0]["corners_px"][k][0] + 1e-8))
    assert verify_dataset(two_frames) == []


def test_a_missing_file(two_frames):
    (two_frames / "exr/0001.exr").unlink()
    line = "exr/0001.exr: missing (dataset.json lists it)"
    assert verify_dataset(two_frames, full=False) == [line]
    assert verify_dataset(two_frames) == [line]


def test_a_dropped_frame(two_frames):
    _edit(two_frames, lambda raw: raw["frames"].pop(0))
    problems = verify_dataset(two_frames)
    assert problems[0] == ("dataset.json: frames[0] (0001).id: the spec's frame 0 is '0000' "
                           "(frames missing or out of order)")


@pytest.mark.parametrize(("content", "expected"), [
    ("{not json", "dataset.json: not JSON ("),
    ("[1, 2, 3]", "dataset.json: not a JSON object (a list); not an omnisynth dataset"),
    ('{"format": "something-else"}', "dataset.json: format: expected 'omnisynth-dataset'"),
    ('{"format": "omnisynth-dataset", "format_version": 99}',
     "dataset.json: format_version: 99 is not a version"),
])
def test_dataset_json_that_is_not_a_dataset(two_frames, content, expected):
    (two_frames / "dataset.json").write_text(content)
    problems = verify_dataset(two_frames)
    assert len(problems) == 1 and problems[0].startswith(expected), problems


def test_dataset_json_without_frames(two_frames):
    _edit(two_frames, lambda raw: raw.pop("frames"))
    problems = verify_dataset(two_frames)
    assert problems[0] == "dataset.json: frames: missing"


def test_an_unfinished_render(two_frames):
    (two_frames / "dataset.json").unlink()
    problems = verify_dataset(two_frames)
    assert len(problems) == 1 and "run the same render command again to resume" in problems[0]


def _set(path, value):
    def change(raw):
        obj = raw
        for key in path[:-1]:
            obj = obj[key]
        obj[path[-1]] = value
    return change


GARBAGE = [
    (("camera",), [], "camera"), (("camera", "width"), "640", "camera.width"),
    (("camera", "parameters", "fu"), "870.6", "camera.parameters.fu"),
    (("camera", "parameters"), None, "camera.parameters"),
    (("camera", "K"), [[1, 2], [3]], "camera.K"), (("camera", "kalibr"), 7, "camera.kalibr"),
    (("files",), ["images/0000.png"], "files"),
    (("files", "../../etc/passwd"), "0" * 64, "'../../etc/passwd'"),
    (("files", "images/0000.png"), 12, "files['images/0000.png']"),
    (("frames",), {"0": {}}, "frames"), (("frames", 0), "0000", "frames[0]"),
    (("frames", 0, "id"), 0, "frames[0].id"), (("frames", 0, "image"), None, "frames[0].image"),
    (("frames", 0, "T_cam_world"), [[math.nan] * 4] * 4, "frames[0] (0000).T_cam_world"),
    (("frames", 0, "T_cam_world"), [["1"] * 4] * 4, "frames[0] (0000).T_cam_world"),
    (("frames", 0, "targets"), 5, "frames[0] (0000).targets"),
    (("frames", 0, "targets", 0), [], "frames[0] (0000).targets[0]"),
    (("frames", 0, "targets", 0, "corners_px"), [[None]], "corners_px"),
    (("frames", 0, "targets", 0, "corners_valid"), "all", "corners_valid"),
    (("frames", 0, "targets", 0, "object_points"), {}, "object_points"),
    (("render",), "fast", "render"), (("render", "spp"), "32", "render.spp"),
    (("render", "variant"), "cuda_magic", "render.variant"),
    (("render", "exr_channels"), ["R"], "render.exr_channels"),
    (("seed",), -1, "seed"), (("seed",), True, "seed"),
    (("spec",), "a spec", "spec"), (("spec", "views"), [], "spec"),
    (("spec", "camera", "xi"), math.nan, "spec"),
    (("response",), None, "response"), (("targets",), [{}], "targets"),
    (("motions",), [1], "motions"), (("software",), {"numpy": 2}, "software"),
    (("run_key",), None, "run_key"),
]


@pytest.mark.parametrize(("path", "value", "named"), GARBAGE,
                         ids=[f"{'.'.join(map(str, p))}={v!r:.12}" for p, v, _ in GARBAGE])
def test_malformed_dataset_json_is_a_problem_line_naming_the_key(two_frames, path, value, named):
    _edit(two_frames, _set(path, value))  # unedited it passes (the first test)
    problems = verify_dataset(two_frames)  # never raises
    assert problems, "not caught"
    assert any(p.startswith("dataset.json: ") and named in p for p in problems), problems


def test_a_folder_being_written_by_another_process(two_frames):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time\nfrom omnisynth.core import locking\n"
         "locking.acquire(sys.argv[1]); locking.record_writer(sys.argv[1])\n"
         "print('locked', flush=True); time.sleep(60)", str(two_frames)],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        problems = verify_dataset(two_frames)
        assert problems == [f"{two_frames} is being written by process {holder.pid}: verify "
                            "it when the writer has finished"]
        with pytest.raises(ValidationError, match=f"process {holder.pid}"):
            verify_inputs(two_frames)
    finally:
        holder.kill()
        holder.wait()
    assert verify_dataset(two_frames) == []  # the lock went with its holder


def _verify_in_a_child(root) -> set[str]:
    """Verify ``root`` in a fresh interpreter; the Mitsuba modules it imported."""
    code = ("import sys\nfrom omnisynth.validate.dataset.verify import verify_dataset\n"
            f"assert verify_dataset({str(root)!r}) == []\n"
            "print(sorted(m for m in ('mitsuba', 'drjit') if m in sys.modules))\n")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True)
    assert run.returncode == 0, run.stderr
    return set(json.loads(run.stdout.strip().replace("'", '"')))


def test_verify_imports_mitsuba_only_to_trace_what_hides_corners(calib_spec, tmp_path,
                                                                  mitsuba_llvm):
    """A board with sphere lights (scenes/aprilgrid_calib.toml) is verified from numpy (no
    Mitsuba, no Dr.Jit: the spheres' closed form decides what they hide); a furnished room
    (the default) needs Mitsuba's ray test to re-derive which corners it hides
    (render/occlusion.py), and only then."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import load_spec

    lights = load_spec(ROOT / "scenes" / "aprilgrid_calib.toml")
    assert lights.scene.lights and lights.scene.room is None
    write_dataset(with_render(lights, spp=1), tmp_path / "alone", frame_limit=1)
    assert _verify_in_a_child(tmp_path / "alone") == set()
    write_dataset(with_render(calib_spec, spp=1), tmp_path / "room", frame_limit=1)
    assert _verify_in_a_child(tmp_path / "room") == {"mitsuba", "drjit"}


def test_verify_inputs_refuses_with_one_line(two_frames):
    _edit(two_frames, lambda raw: raw["files"].update({"images/0000.png": "0" * 64}))
    (two_frames / "exr/0001.exr").unlink()
    with pytest.raises(ValidationError) as err:
        verify_inputs(two_frames)
    message = str(err.value)
    assert "\n" not in message
    assert message == (f"{two_frames}: failed verification (2 problems; first: "
                       f"images/0000.png: {SHA}); run 'omnisynth verify {two_frames}' for all, "
                       "or pass --no-verify")


# -- the command line ---------------------------------------------------------------------------


def test_verify_command_ok(two_frames, capsys):
    assert main(["verify", str(two_frames)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1
    assert out[0].startswith(f"{two_frames}: ok (2 frames, 4 files, checked in")
    assert main(["verify", "--quick", str(two_frames)]) == 0
    assert "quick check in" in capsys.readouterr().out


def test_verify_command_prints_one_line_per_problem_and_exits_1(two_frames, capsys):
    _edit(two_frames, lambda raw: raw["files"].update({"images/0000.png": "0" * 64}))
    (two_frames / "exr/0001.exr").unlink()
    for quick in ([], ["--quick"]):
        assert main(["verify", *quick, str(two_frames)]) == 1
        out = capsys.readouterr().out.splitlines()
        assert out[:2] == [f"images/0000.png: {SHA}",
                           "exr/0001.exr: missing (dataset.json lists it)"]
        assert len(out) == 3 and out[2].startswith(f"{two_frames}: 2 problems (checked in")


def test_validate_refuses_a_corrupted_dataset(two_frames, tmp_path, capsys):
    _edit(two_frames, lambda raw: raw["files"].update({"images/0001.png": "0" * 64}))
    assert main(["validate", str(two_frames), "--calibrator", "omnisynth", "--noise", "0.3",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"omnisynth: error: {two_frames}: failed "
                                               "verification (1 problem; first: images/0001.png")
    assert not (tmp_path / "r").exists()  # refused before the report folder is made


@pytest.mark.slow
def test_validate_with_no_verify_runs_on_a_corrupted_dataset(dataset, tmp_path):
    _edit(dataset, lambda raw: raw["files"].update({"images/0003.png": "0" * 64}))
    assert main(["validate", str(dataset), "--calibrator", "omnisynth", "--noise", "0.3",
                 "--out", str(tmp_path / "r"), "--no-verify"]) == 0
    assert (tmp_path / "r" / "report.json").is_file()


@pytest.mark.slow
def test_motion_refuses_a_corrupted_dataset_unless_no_verify(table3_dataset, tmp_path, capsys):
    data = tmp_path / "t3"
    shutil.copytree(table3_dataset, data)
    (data / "images/0001.png").write_bytes(b"not a png")
    assert main(["motion", str(data), "--detector", "truth", "--out", str(tmp_path / "m")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "failed verification" in err[0] and "images/0001.png" in err[0]
    assert main(["motion", str(data), "--detector", "truth", "--out", str(tmp_path / "m"),
                 "--no-verify"]) == 0
    cases = json.loads((tmp_path / "m" / "motion.json").read_text())["cases"]
    assert set(cases) == {"a", "b", "c"}


@pytest.mark.slow
def test_a_navigation_memory_passes_and_its_truth_is_checked(tmp_path):
    from omnisynth.navigation import load_navigation_spec
    from omnisynth.navigation.views import teach
    from tests.conftest import SCENES

    memory = tmp_path / "memory"
    teach(load_navigation_spec(SCENES / "navigation.toml", keys=2), memory)
    assert verify_dataset(memory) == []
    raw = json.loads((memory / "dataset.json").read_text())
    frame = next(k for k, f in enumerate(raw["frames"]) if any(
        t["corners_valid"].count(True) for t in f["targets"]))
    target = next(k for k, t in enumerate(raw["frames"][frame]["targets"])
                  if True in t["corners_valid"])
    corner = raw["frames"][frame]["targets"][target]["corners_valid"].index(True)
    raw["frames"][frame]["targets"][target]["corners_px"][corner][1] += 0.25
    (memory / "dataset.json").write_text(json.dumps(raw))
    problems = verify_dataset(memory)
    assert len(problems) == 1 and f"corners_px[{corner}]: 0.25 px" in problems[0], problems
    # the memory's embedded spec holds its teach views: a moved pose is caught as well
    raw["frames"][frame]["targets"][target]["corners_px"][corner][1] -= 0.25
    raw["frames"][0]["T_world_cam"][1][3] += 0.01
    (memory / "dataset.json").write_text(json.dumps(raw))
    assert any("frames[0]" in p and "T_world_cam" in p for p in verify_dataset(memory))


# -- the dataset card (README.md, contact_sheet.png) ---------------------------------------------


def test_the_card_files_are_checked_like_every_listed_file(dataset, capsys):
    assert {"README.md", "contact_sheet.png"} <= set(
        json.loads((dataset / "dataset.json").read_text())["files"])
    with open(dataset / "README.md", "a") as fh:
        fh.write("edited\n")
    (dataset / "contact_sheet.png").unlink()
    for full in (True, False):
        assert verify_dataset(dataset, full=full) == [
            "README.md: sha256 does not match dataset.json (changed or replaced)",
            "contact_sheet.png: missing (dataset.json lists it)"]


def test_a_dataset_written_before_the_card_still_verifies(dataset, capsys):
    """What an older omnisynth wrote: no card files and none in ``files``."""
    _edit(dataset, lambda raw: [raw["files"].pop(name) for name in ("README.md",
                                                                    "contact_sheet.png")])
    (dataset / "README.md").unlink()
    (dataset / "contact_sheet.png").unlink()
    assert verify_dataset(dataset) == []
    assert main(["verify", str(dataset)]) == 0
    assert capsys.readouterr().out.startswith(f"{dataset}: ok (8 frames, 16 files, checked")


# -- the records' check before every validation (issue 26, item 6) ------------------------------


def _edit_xi(raw):
    raw["camera"]["xi"] += 0.1  # the form validate reads (K, D, xi), the others left alone


def _edit_corner(raw):
    k = _first_visible(raw, 1)
    raw["frames"][1]["targets"][0]["corners_px"][k][0] += 0.5


def _edit_pose(raw):
    raw["frames"][1]["T_cam_world"][0][3] += 0.01


@pytest.mark.parametrize(("change", "field"), [
    (_edit_xi, "camera.K/D/xi: gives xi = "),
    (_edit_corner, "frames[1] (0001).targets[0] (board).corners_px["),
    (_edit_pose, "frames[1] (0001).T_cam_world: differs from the spec's pose"),
])
def test_validate_refuses_a_dataset_whose_truth_was_edited(two_frames, tmp_path, capsys, change,
                                                           field):
    # checksums and sizes are intact (dataset.json lists no digest of itself): the quick check
    # passes, the records' check that validate runs first does not
    _edit(two_frames, change)
    assert verify_dataset(two_frames, full=False) == []
    assert main(["validate", str(two_frames), "--calibrator", "omnisynth", "--noise", "0.3",
                 "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"omnisynth: error: {two_frames}: failed verification (")
    assert f"first: dataset.json: {field}" in err[0]
    assert not (tmp_path / "r").exists()


def test_the_records_check_decodes_no_image(two_frames):
    # a PNG whose pixels are not the response of its EXR (relisted, so the checksum holds) is
    # found by the full check only: the records' check reads no pixel
    image = Image.open(two_frames / "images/0000.png")
    pixels = np.asarray(image).copy()
    pixels[10:20, 10:20] = 255 - pixels[10:20, 10:20]
    Image.fromarray(pixels).save(two_frames / "images/0000.png")
    _relist(two_frames, "images/0000.png")
    assert verify_dataset(two_frames, full=False, records=True) == []
    verify_inputs(two_frames)  # does not raise
    assert any("is not the camera response" in p for p in verify_dataset(two_frames))


def test_frames_checked_in_parallel_give_the_lines_of_one_thread(dataset):
    # problems in several frames, of several kinds: the same lines, in the same order
    shutil.copy(dataset / "images/0001.png", dataset / "images/0002.png")  # a checksum
    (dataset / "exr/0004.exr").unlink()
    _edit(dataset, _edit_corner)
    _edit(dataset, lambda raw: raw["frames"][6]["T_cam_world"][1].__setitem__(3, 9.0))
    one = verify_dataset(dataset, workers=1)
    assert len(one) >= 4
    for workers in (2, 3, 8):
        done: list[int] = []
        assert verify_dataset(dataset, workers=workers,
                              progress=lambda d, t, done=done: done.append(d)) == one
        assert done == list(range(1, 9))


# -- datasets of format 1 (Poisson noise) still verify under their own rule ---------------------


def _as_format_1(root):
    """Turn a format-3 dataset into what format 1's writer made of the same frames: each PNG
    re-made from its EXR by format 1's response, format_version and software.omnisynth_format
    1, the run key of that software, the PNGs' new sha256."""
    import dataclasses

    from omnisynth.render.cameras import UnifiedCamera
    from omnisynth.render.dataset_format import run_key
    from omnisynth.render.encode import png_bytes
    from omnisynth.render.spec import parse_spec
    from omnisynth.render.spec_types import RenderSettings

    raw = json.loads((root / "dataset.json").read_text())
    render = RenderSettings(**{k: raw["render"][k] for k in ("spp", "variant", "max_depth")})
    spec = dataclasses.replace(parse_spec(raw["spec"]), render=render, seed=raw["seed"],
                               camera=UnifiedCamera.from_dict(raw["camera"]["parameters"]))
    for k, frame in enumerate(raw["frames"]):
        layers = read_exr(root / frame["exr"])
        (root / frame["image"]).write_bytes(png_bytes(spec, k, layers, version=1))
        raw["files"][frame["image"]] = sha256_file(root / frame["image"])
    raw["format_version"] = 1
    raw["software"]["omnisynth_format"] = "1"
    raw["run_key"] = run_key(spec, raw["software"])
    (root / "dataset.json").write_text(json.dumps(raw, indent=1))


def test_a_format_1_dataset_verifies_by_its_own_rule(two_frames):
    assert json.loads((two_frames / "dataset.json").read_text())["format_version"] == 3
    _as_format_1(two_frames)
    assert verify_dataset(two_frames) == []
    verify_inputs(two_frames)
    # the same PNGs called format 2: the response check finds the other noise
    _edit(two_frames, lambda raw: raw.__setitem__("format_version", 2))
    problems = verify_dataset(two_frames)
    assert any(p.startswith("images/0000.png: is not the camera response of exr/0000.exr")
               for p in problems), problems


def test_a_format_2_dataset_called_format_1_fails_the_response_check(two_frames):
    _edit(two_frames, lambda raw: raw.__setitem__("format_version", 1))
    problems = verify_dataset(two_frames)
    assert [p.split(" (")[0] for p in problems] == [
        "images/0000.png: is not the camera response of exr/0000.exr's R, G, B",
        "images/0001.png: is not the camera response of exr/0001.exr's R, G, B"]


def _as_format_2(root):
    """Turn a format-3 dataset into what format 2's writer made of the same frames: each EXR
    written again with ZIP (the same values), format_version and software.omnisynth_format 2,
    the run key of that software, the EXRs' new sha256 (format 2's PNGs are format 3's)."""
    import dataclasses

    from omnisynth.render.cameras import UnifiedCamera
    from omnisynth.render.dataset_format import run_key
    from omnisynth.render.encode import exr_bytes
    from omnisynth.render.spec import parse_spec
    from omnisynth.render.spec_types import RenderSettings

    raw = json.loads((root / "dataset.json").read_text())
    for frame in raw["frames"]:
        layers = read_exr(root / frame["exr"])
        (root / frame["exr"]).write_bytes(exr_bytes(layers, version=2))
        raw["files"][frame["exr"]] = sha256_file(root / frame["exr"])
    render = RenderSettings(**{k: raw["render"][k] for k in ("spp", "variant", "max_depth")})
    spec = dataclasses.replace(parse_spec(raw["spec"]), render=render, seed=raw["seed"],
                               camera=UnifiedCamera.from_dict(raw["camera"]["parameters"]))
    raw["format_version"] = 2
    raw["software"]["omnisynth_format"] = "2"
    raw["run_key"] = run_key(spec, raw["software"])
    (root / "dataset.json").write_text(json.dumps(raw, indent=1))


def test_a_format_3_dataset_has_rle_exrs_and_a_format_2_one_verifies_with_zip(two_frames):
    from omnisynth.render.exr import exr_compression

    raw = json.loads((two_frames / "dataset.json").read_text())
    assert [exr_compression(two_frames / f["exr"]) for f in raw["frames"]] == ["rle", "rle"]
    before = {f["exr"]: read_exr(two_frames / f["exr"]) for f in raw["frames"]}
    _as_format_2(two_frames)
    assert [exr_compression(two_frames / f["exr"]) for f in raw["frames"]] == ["zip", "zip"]
    for name, layers in before.items():  # the same values, other bytes
        after = read_exr(two_frames / name)
        assert all(after[c].tobytes() == v.tobytes() for c, v in layers.items()), name
    assert verify_dataset(two_frames) == []
    verify_inputs(two_frames)


@pytest.mark.parametrize("version", [0, 4, "2", 2.0, True])
def test_an_unknown_format_version_is_refused(two_frames, version):
    _edit(two_frames, lambda raw: raw.__setitem__("format_version", version))
    problems = verify_dataset(two_frames, full=False)
    assert len(problems) == 1
    assert problems[0].startswith("dataset.json: format_version: ")
    assert problems[0].endswith("is not a version this omnisynth reads (it reads 1, 2, 3; it "
                                "writes 3)")


# ---------------------------------------------------------------------------------------------
# rigs (issue 22): every check per camera
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rig_base(tmp_path_factory, mitsuba_llvm):
    """tests/render/test_spec_cameras.py's rig: cameras 'left' (64x48) and 'right' (48x40,
    another pose and intrinsics), 2 poses at 1 spp, with sensor noise (so each PNG depends on
    its frame's random stream)."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import rig_data

    out = tmp_path_factory.mktemp("rig") / "ds"
    write_dataset(parse_spec(rig_data()), out)
    return out


@pytest.fixture
def rig(rig_base, tmp_path):
    out = tmp_path / "rig"
    shutil.copytree(rig_base, out)
    return out


def test_a_fresh_rig_dataset_passes_every_check(rig_base):
    raw = json.loads((rig_base / "dataset.json").read_text())
    assert [c["camera"]["width"] for c in raw["rig"]["cameras"]] == [64, 48]  # two sizes
    assert raw["response"]["noise"] is not None
    assert verify_dataset(rig_base) == []
    assert verify_dataset(rig_base, full=False) == []
    assert verify_dataset(rig_base, workers=3) == []
    verify_inputs(rig_base)


def _problems_of(root, change=None, full=True):
    if change is not None:
        _edit(root, change)
    return verify_dataset(root, full=full)


def _swap_frames(raw):
    raw["frames"][0], raw["frames"][1] = raw["frames"][1], raw["frames"][0]


def _shift_rig_pose(raw):
    raw["frames"][1]["T_world_rig"][0][3] += 1e-3


def _shift_camera_pose(raw):
    raw["rig"]["cameras"][1]["T_rig_cam"][0][3] += 1e-3


def _edit_rig_focal(raw):
    camera = raw["rig"]["cameras"][1]["camera"]
    camera["parameters"]["fu"] = camera["K"][0][0] = camera["kalibr"]["intrinsics"][1] = 66.0


def _edit_first_camera_record(raw):
    raw["camera"]["parameters"]["fu"] = raw["camera"]["K"][0][0] = 88.0
    raw["camera"]["kalibr"]["intrinsics"][1] = 88.0


def _edit_spec_camera(raw):
    raw["spec"]["cameras"][1]["fv"] = 73.0


RIG_EDITS = [
    ("camera-unknown", lambda raw: raw["frames"][1].__setitem__("camera", "middle"),
     ["dataset.json: frames[1].camera: must name one of the rig's cameras ('left', 'right'), "
      "got 'middle'"]),
    ("camera-missing", lambda raw: raw["frames"][2].pop("camera"),
     ["dataset.json: frames[2].camera: must name one of the rig's cameras"]),
    ("same-camera-twice", lambda raw: raw["frames"][1].__setitem__("camera", "left"),
     ["dataset.json: frames[1].id: '0000' appears twice for camera 'left'",
      "dataset.json: frames[1] (left/0000).image: 'right/images/0000.png', but frame "
      "left/0000's image is left/images/0000.png"]),
    ("image-of-another-camera", lambda raw: raw["frames"][1].__setitem__(
        "image", "left/images/0000.png"),
     ["dataset.json: frames[1] (right/0000).image: 'left/images/0000.png', but frame "
      "right/0000's image is right/images/0000.png",
      "left/images/0000.png: 64x48 pixels, the camera's size is 48x40"]),
    ("one-camera-name", lambda raw: raw["frames"][3].__setitem__("exr", "exr/0001.exr"),
     ["dataset.json: frames[3] (right/0001).exr: 'exr/0001.exr', but frame right/0001's exr "
      "is right/exr/0001.exr"]),
    ("out-of-order", _swap_frames,
     ["dataset.json: frames[0] (right/0000).camera: the spec's frame 0 is 'left/0000' (frames "
      "missing or out of order)"]),
    ("a-camera-of-the-last-pose-dropped", lambda raw: raw["frames"].pop(),
     ["dataset.json: frames: 3 frames is not a whole number of rig poses (each pose has 2 "
      "cameras)"]),
    ("rig-pose", _shift_rig_pose,
     ["dataset.json: frames[1] (right/0000).T_world_rig: differs from the spec's pose"]),
    ("rig-camera-pose", _shift_camera_pose,
     ["dataset.json: rig.cameras[1].T_rig_cam: differs from the spec's cameras[1] pose"]),
    ("rig-camera-focal", _edit_rig_focal,
     ["dataset.json: rig.cameras[1].camera.fu: 66.0, but the spec's cameras[1] at 48x40 has "
      "65.0", "dataset.json: run_key: does not match"]),
    ("camera-is-not-the-first", _edit_first_camera_record,
     ["dataset.json: camera.K[0][0]: 88.0, unlike rig.cameras[0].camera (the first "
      "camera's record)", "dataset.json: run_key: does not match"]),
    ("rig-camera-forms", lambda raw: raw["rig"]["cameras"][1]["camera"]["K"][1].__setitem__(
        1, 70.0),
     ["dataset.json: rig.cameras[1].camera.K/D/xi: gives fv = 70.0, but "
      "rig.cameras[1].camera.parameters.fv is 72.0"]),
    ("rig-camera-size", lambda raw: raw["rig"]["cameras"][1]["camera"].__setitem__(
        "width", 64),
     ["dataset.json: rig.cameras[1].camera.width: 64, but "
      "rig.cameras[1].camera.parameters.width is 48",
      "right/images/0000.png: 48x40 pixels, the camera's size is 64x40"]),
    ("spec-camera", _edit_spec_camera,
     ["dataset.json: rig.cameras[1].camera.fv: 72.0, but the spec's cameras[1] at 48x40 has "
      "73.0", "dataset.json: run_key: does not match"]),
    ("rig-dropped", lambda raw: raw.pop("rig"),
     ["dataset.json: frames[0].camera: a one-camera dataset's frames name no camera",
      "dataset.json: rig: missing, but the spec has [[cameras]] (a rig)"]),
    ("rig-name-reserved", lambda raw: raw["rig"]["cameras"][1].__setitem__("name", "images"),
     ["dataset.json: rig.cameras[1].name: 'images' is not a camera folder"]),
    ("rig-names-twice", lambda raw: raw["rig"]["cameras"][1].__setitem__("name", "left"),
     ["dataset.json: rig.cameras[1].name: 'left' names another camera too"]),
    ("rig-folder", lambda raw: raw["rig"]["cameras"][1].__setitem__("folder", "cam1"),
     ["dataset.json: rig.cameras[1].folder: 'cam1', but the folder of camera 'right' is "
      "'right'"]),
    ("rig-T-garbage", lambda raw: raw["rig"]["cameras"][0].__setitem__("T_rig_cam", "eye"),
     ["dataset.json: rig.cameras[0].T_rig_cam: must be a 4x4 array of finite numbers"]),
    ("rig-not-an-object", lambda raw: raw.__setitem__("rig", []),
     ["dataset.json: rig: must be an object, got a list"]),
    ("rig-no-cameras", lambda raw: raw["rig"].__setitem__("cameras", []),
     ["dataset.json: rig.cameras: must list 1 to 16 cameras, got 0"]),
    ("rig-model", lambda raw: raw["rig"]["cameras"][1]["camera"].__setitem__("model", "kb4"),
     ["dataset.json: rig.cameras[1].camera.parameters: unknown key(s)"]),
    ("rig-model-unknown", lambda raw: raw["rig"]["cameras"][1]["camera"].__setitem__(
        "model", "fisheye"),
     ["dataset.json: rig.cameras[1].camera.model: must be one of omnidir"]),
]


@pytest.mark.parametrize(("change", "expected"), [e[1:] for e in RIG_EDITS],
                         ids=[e[0] for e in RIG_EDITS])
def test_an_edited_rig_dataset_fails_with_lines_naming_the_camera(rig, change, expected):
    problems = _problems_of(rig, change)
    for line in expected:
        assert any(p.startswith(line) for p in problems), (line, problems)
    with pytest.raises(ValidationError, match="failed verification"):
        verify_inputs(rig)  # the records' check sees every one of them


def test_a_png_of_another_camera_fails_its_header_check(rig):
    shutil.copy(rig / "left/images/0001.png", rig / "right/images/0001.png")
    _relist(rig, "right/images/0001.png")
    line = "right/images/0001.png: 64x48 pixels, the camera's size is 48x40"
    assert verify_dataset(rig, full=False) == [line]
    assert verify_dataset(rig) == [line]


def test_an_exr_of_another_camera_fails_the_size_check(rig):
    shutil.copy(rig / "left/exr/0000.exr", rig / "right/exr/0000.exr")
    _relist(rig, "right/exr/0000.exr")
    line = "right/exr/0000.exr: 64x48 pixels, the camera's size is 48x40"
    assert verify_dataset(rig, full=False) == [line]
    assert any(p.startswith("right/exr/0000.exr: layer(s) ") and "48x40" in p
               for p in verify_dataset(rig))


def test_each_camera_has_its_own_valid_mask(rig):
    path = rig / "right/exr/0001.exr"
    layers = read_exr(path)
    layers["valid"][0, 0] = 1.0 - layers["valid"][0, 0]
    write_exr(path, layers)
    _relist(rig, "right/exr/0001.exr")
    assert verify_dataset(rig) == [
        "right/exr/0001.exr: valid layer differs from the camera's validity mask at 1 pixel(s)"]


def test_the_png_noise_is_the_frames_own_stream(rig):
    """right/0001's PNG re-made from its EXR with the noise of the pose's index (the first
    camera's stream, what a verifier ignoring the rig would expect) is refused."""
    from omnisynth.render.exr import read_exr_rgb
    from omnisynth.render.response import apply_response
    from omnisynth.render.spec import parse_spec

    raw = json.loads((rig / "dataset.json").read_text())
    spec = parse_spec(raw["spec"])
    rgb = read_exr_rgb(rig / "right/exr/0001.exr")[1]
    for stream, ok in ((1 * 2 + 1, True), (1, False)):  # frame_stream(1, 1, 2) = 3
        png = apply_response(rgb, spec.response, np.random.default_rng([spec.seed, stream]))
        Image.fromarray(png).save(rig / "right/images/0001.png")
        _relist(rig, "right/images/0001.png")
        problems = verify_dataset(rig)
        if ok:
            assert problems == []
        else:
            assert [p.split(" (")[0] for p in problems] == [
                "right/images/0001.png: is not the camera response of right/exr/0001.exr's "
                "R, G, B"]


def test_an_unfinished_rig_render_says_resume(rig):
    (rig / "dataset.json").unlink()
    problems = verify_dataset(rig)
    assert len(problems) == 1 and "left/frames/ exists" in problems[0]
    assert "run the same render command again" in problems[0]


def test_a_one_camera_frame_naming_a_camera_or_a_rig_pose_is_refused(two_frames):
    def change(raw):
        raw["frames"][0]["camera"] = "left"
        raw["frames"][1]["T_world_rig"] = raw["frames"][1]["T_world_cam"]
    problems = _problems_of(two_frames, change)
    assert problems == [
        "dataset.json: frames[0].camera: a one-camera dataset's frames name no camera (there "
        "is no rig), got 'left'",
        "dataset.json: frames[1] (0001).T_world_rig: a one-camera dataset's frames have none "
        "(there is no rig)"]


def test_a_rig_dataset_of_the_first_poses_verifies(tmp_path, mitsuba_llvm):
    """``render --frames 1`` of a 3-pose rig: both cameras of the first pose, verified."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import rig_data

    out = tmp_path / "ds"
    write_dataset(parse_spec(rig_data(count=3)), out, frame_limit=1)
    assert verify_dataset(out) == []


def test_a_rig_with_a_kb4_camera_verifies_and_its_record_is_checked(tmp_path, mitsuba_llvm):
    """A kb4 camera (render/sensor.py renders every registry model) beside an omnidir one:
    its record has no K/D/xi, its truth and valid mask are the kb4 model's, and an edited k1
    is caught against the spec."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import LEFT, rig_data

    fish = {"name": "fish", "model": "kb4", "width": 48, "height": 40, "fx": 14.3, "fy": 14.3,
            "cx": 23.5, "cy": 19.5, "k1": 0.0083, "k2": 0.0012, "k3": -0.0004, "k4": 3e-5,
            "position": [0.064, 0.0, 0.0]}  # tests/render/cameras' kb4-monotonic, scaled
    out = tmp_path / "ds"
    write_dataset(parse_spec(rig_data([LEFT, fish])), out)
    raw = json.loads((out / "dataset.json").read_text())
    record = raw["rig"]["cameras"][1]["camera"]
    assert record["model"] == "kb4" and "K" not in record and "kalibr" not in record
    assert verify_dataset(out) == []
    verify_inputs(out)
    _edit(out, lambda raw: raw["rig"]["cameras"][1]["camera"]["parameters"].__setitem__(
        "k1", 0.009))
    problems = verify_dataset(out)
    assert problems[0] == ("dataset.json: rig.cameras[1].camera.k1: 0.009, but the spec's "
                           "cameras[1] at 48x40 has 0.0083")


# ---------------------------------------------------------------------------------------------
# the sensor's effects (issue 24 item 3): raw Bayer, auto-exposure, each camera's fixed pattern
# ---------------------------------------------------------------------------------------------

SENSOR_NOISE = {"full_well": 2000.0, "read_noise": 2.0}
SENSOR_EFFECTS = {
    "raw": {"noise": SENSOR_NOISE, "bayer": {"pattern": "RGGB", "output": "raw"},
            "fixed_pattern": {"prnu": 0.02, "dsnu": 5.0}},
    "ea": {"noise": SENSOR_NOISE, "bayer": {"pattern": "GRBG", "output": "ea"}},
    "vng": {"noise": SENSOR_NOISE, "bayer": {"pattern": "BGGR", "output": "vng"}},
    "auto": {"noise": SENSOR_NOISE, "gain": 6.0, "exposure_s": 0.01, "sensitivity": 5e4,
             "fixed_pattern": {"prnu": 0.02}, "auto_exposure": {"statistic": "mean",
                                                                 "target": 0.4}},
    "auto-raw": {"noise": SENSOR_NOISE, "bayer": {"pattern": "GBRG", "output": "raw"},
                 "auto_exposure": {"statistic": "percentile", "percentile": 90.0,
                                   "target": 0.7}},
}
"""A [response] of each effect (and two together) on rig_data's one 64 x 48 camera, 2 poses."""


@pytest.fixture(scope="module")
def sensor_bases(tmp_path_factory, mitsuba_llvm):
    """Each SENSOR_EFFECTS response's dataset, written by the dataset writer (1 spp)."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import one_camera_data

    out = {}
    for name, response in SENSOR_EFFECTS.items():
        data = one_camera_data()
        data["response"] = response
        out[name] = tmp_path_factory.mktemp(name) / "ds"
        write_dataset(parse_spec(data), out[name])
    return out


@pytest.fixture
def sensor(sensor_bases, tmp_path):
    """A private copy of one effect's dataset: ``sensor(name)``."""
    def copy_of(name):
        out = tmp_path / name
        shutil.copytree(sensor_bases[name], out)
        return out
    return copy_of


@pytest.mark.parametrize("name", list(SENSOR_EFFECTS))
def test_a_fresh_dataset_of_each_sensor_effect_verifies(sensor_bases, name):
    root = sensor_bases[name]
    raw = json.loads((root / "dataset.json").read_text())
    with Image.open(root / "images/0000.png") as img:
        assert img.mode == ("L" if name.endswith("raw") else "RGB")
    if name.startswith("auto"):  # the board is seen, so k is the frame's own
        assert all(f["auto_exposure"]["board_pixels"] > 0 for f in raw["frames"])
        assert len({f["auto_exposure"]["exposure"] for f in raw["frames"]}) == 2
    assert verify_dataset(root) == []
    assert verify_dataset(root, full=False) == []
    verify_inputs(root)


def test_an_rgb_png_where_the_response_is_raw_bayer_is_one_line(sensor):
    root = sensor("raw")
    path = root / "images/0001.png"
    with Image.open(path) as img:
        mosaic = np.asarray(img)
    Image.fromarray(np.repeat(mosaic[..., None], 3, axis=2)).save(path)  # the same values
    _relist(root, "images/0001.png")
    line = "images/0001.png: not 8-bit grayscale, the raw Bayer mosaic dataset.json's "
    for full in (True, False):
        problems = verify_dataset(root, full=full)
        assert len(problems) == 1 and problems[0].startswith(line), problems
        assert problems[0].endswith("(bit depth 8, PNG colour type 2)")


def test_a_grayscale_png_where_the_response_is_rgb_is_one_line(sensor):
    root = sensor("ea")
    path = root / "images/0000.png"
    with Image.open(path) as img:
        img.convert("L").save(path)
    _relist(root, "images/0000.png")
    for full in (True, False):
        assert verify_dataset(root, full=full) == [
            "images/0000.png: not 8-bit RGB (bit depth 8, PNG colour type 0; 8-bit grayscale "
            "is a raw Bayer mosaic, which dataset.json's response does not give)"]


def test_a_raw_png_whose_record_says_rgb_is_refused_by_the_spec(sensor):
    """dataset.json's response edited to say demosaiced: the records' check finds the record
    unlike the spec's, and the header check (which reads the record) the PNGs unlike the
    record; the PNGs are still the spec's response (no line of the full check's own)."""
    root = sensor("raw")
    _edit(root, lambda raw: raw["response"]["bayer"].__setitem__("output", "bilinear"))
    header = ("not 8-bit RGB (bit depth 8, PNG colour type 0; 8-bit grayscale is a raw Bayer "
              "mosaic, which dataset.json's response does not give)")
    assert verify_dataset(root) == [
        "dataset.json: response.bayer.output: 'bilinear', unlike the spec's [response]",
        f"images/0000.png: {header}", f"images/0001.png: {header}"]


@pytest.mark.parametrize("name", ["raw", "auto", "auto-raw"])
def test_an_edited_pixel_is_one_line(sensor, name):
    root = sensor(name)
    path = root / "images/0001.png"
    with Image.open(path) as img:
        pixels = np.array(img)
    pixels[20, 30] = np.where(pixels[20, 30] > 127, pixels[20, 30] - 9, pixels[20, 30] + 9)
    Image.fromarray(pixels).save(path)
    _relist(root, "images/0001.png")
    assert verify_dataset(root) == ["images/0001.png: is not the camera response of "
                                    "exr/0001.exr's R, G, B (off by up to 9 levels of 255)"]


@pytest.mark.parametrize("name", ["auto", "auto-raw"])
def test_an_edited_recorded_exposure_is_one_line(sensor, name):
    """k x 1.001 (a change no 8-bit level need show: the re-derivation catches it), then k
    x 1.2 (the PNG would differ too: the line is the record's, the PNG is checked at the
    EXR's k)."""
    root = sensor(name)
    raw = json.loads((root / "dataset.json").read_text())
    k = raw["frames"][1]["auto_exposure"]["exposure"]
    for factor in (1.001, 1.2):
        _edit(root, lambda raw, edited=k * factor: raw["frames"][1]["auto_exposure"]
              .__setitem__("exposure", edited))
        problems = verify_dataset(root)
        assert len(problems) == 1, problems
        assert problems[0] == (f"dataset.json: frames[1] (0001).auto_exposure.exposure: "
                               f"{k * factor!r}, but exr/0001.exr's board gives {k!r} "
                               "(relative tolerance 1e-09)")
        assert verify_dataset(root, full=False, records=True) == []  # no EXR read: well formed


def test_an_edited_board_statistic_is_one_line(sensor):
    root = sensor("auto")
    _edit(root, lambda raw: raw["frames"][0]["auto_exposure"].__setitem__("board_pixels", 7))
    problems = verify_dataset(root)
    assert len(problems) == 1
    assert problems[0].startswith("dataset.json: frames[0] (0000).auto_exposure.board_pixels: "
                                  "7, but exr/0000.exr's board gives ")


@pytest.mark.parametrize("value, got", [
    ("missing", "missing (the spec's response has auto-exposure: every frame records its "
                "exposure)"),
    (0.0, "exposure: must be a positive finite number (the frame's chosen exposure), got 0.0"),
    (-1.5, "exposure: must be a positive finite number (the frame's chosen exposure), got "
           "-1.5"),
    ("2", "exposure: must be a positive finite number (the frame's chosen exposure), got '2'"),
    (True, "exposure: must be a positive finite number (the frame's chosen exposure), got "
           "True"),
    (math.inf, "exposure: must be a positive finite number (the frame's chosen exposure), got "
               "inf"),
])
def test_a_missing_or_malformed_recorded_exposure_names_the_frame(sensor, value, got):
    root = sensor("auto")

    def change(raw):
        if value == "missing":
            del raw["frames"][1]["auto_exposure"]
        else:
            raw["frames"][1]["auto_exposure"]["exposure"] = value
    _edit(root, change)
    where = "dataset.json: frames[1] (0001).auto_exposure"
    expected = [f"{where}: {got}" if value == "missing" else f"{where}.{got}"]
    assert verify_dataset(root) == expected
    assert verify_dataset(root, full=False, records=True) == expected


def test_an_auto_exposure_record_without_auto_exposure_is_refused(sensor):
    root = sensor("raw")
    _edit(root, lambda raw: raw["frames"][0].__setitem__("auto_exposure", {"exposure": 1.0}))
    assert verify_dataset(root) == [
        "dataset.json: frames[0] (0000).auto_exposure: the spec's response has no "
        "auto-exposure, so its frames record none"]


@pytest.fixture(scope="module")
def twin_rig_base(tmp_path_factory, mitsuba_llvm):
    """rig_data's LEFT and a twin of its size and intrinsics 5 cm beside it, with a strong
    fixed pattern (5 % PRNU, 20 e- DSNU) and noise, 2 poses."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import LEFT, rig_data

    data = rig_data([LEFT, dict(LEFT, name="twin", position=[0.05, 0.0, 0.0])])
    data["response"] = {"noise": SENSOR_NOISE, "fixed_pattern": {"prnu": 0.05, "dsnu": 20.0}}
    out = tmp_path_factory.mktemp("twins") / "ds"
    write_dataset(parse_spec(data), out)
    return out


def test_each_rig_camera_is_verified_with_its_own_fixed_pattern(twin_rig_base, tmp_path):
    """twin/0001's PNG re-made from its EXR with its own pattern passes, with the first
    camera's pattern (what a dataset written before patterns were per camera holds) fails."""
    from omnisynth.render.exr import read_exr_rgb
    from omnisynth.render.response import apply_response
    from omnisynth.render.spec import parse_spec

    root = tmp_path / "twins"
    shutil.copytree(twin_rig_base, root)
    assert verify_dataset(root) == []
    spec = parse_spec(json.loads((root / "dataset.json").read_text())["spec"])
    rgb = read_exr_rgb(root / "twin/exr/0001.exr")[1]
    for camera, ok in ((1, True), (0, False)):
        png = apply_response(rgb, spec.response, np.random.default_rng([spec.seed, 3]),
                             pattern_seed=spec.seed, pattern_camera=camera)
        Image.fromarray(png).save(root / "twin/images/0001.png")
        _relist(root, "twin/images/0001.png")
        problems = verify_dataset(root)
        if ok:
            assert problems == []
        else:
            assert [p.split(" (")[0] for p in problems] == [
                "twin/images/0001.png: is not the camera response of twin/exr/0001.exr's R, G, "
                "B"]


# ---------------------------------------------------------------------------------------------
# the IMU (issue 23): its record, its files and the frames' velocities, as strictly as images
# ---------------------------------------------------------------------------------------------

MODES = {"quick": {"full": False}, "records": {"full": False, "records": True}, "full": {}}
"""verify_dataset's three checks: the quick one, the records' (validate's) and the full one."""


@pytest.fixture(scope="module")
def imu_bases(tmp_path_factory, mitsuba_llvm):
    """tests/render/test_spec_imu.py's 3-frame spline sequence with an IMU (64x48, 1 spp), on
    one camera and on tests/render/test_spec_cameras.py's two-camera rig."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec
    from tests.render.test_spec_cameras import LEFT, RIGHT
    from tests.render.test_spec_imu import imu_data

    out = {}
    for name, data in (("one", imu_data()), ("rig", imu_data(rig=[LEFT, RIGHT]))):
        out[name] = tmp_path_factory.mktemp(f"imu_{name}") / "ds"
        write_dataset(parse_spec(data), out[name])
    return out


@pytest.fixture
def imu_ds(imu_bases, tmp_path):
    """A private copy of the one-camera IMU dataset."""
    out = tmp_path / "imu"
    shutil.copytree(imu_bases["one"], out)
    return out


def _all_modes(root):
    return {mode: verify_dataset(root, **kwargs) for mode, kwargs in MODES.items()}


@pytest.mark.parametrize("name", ["one", "rig"])
def test_a_fresh_imu_dataset_passes_every_check(imu_bases, name):
    root = imu_bases[name]
    raw = json.loads((root / "dataset.json").read_text())
    assert sorted(raw["imu"]["sha256"]) == ["imu0/data.csv", "imu0/truth.csv"]
    assert all(raw["files"][n] == d for n, d in raw["imu"]["sha256"].items())
    assert all("v_world_rig" in f and "omega_rig" in f for f in raw["frames"])
    assert ("rig" in raw) == (name == "rig")
    assert _all_modes(root) == {"quick": [], "records": [], "full": []}
    verify_inputs(root)


def _edit_sample(root, name="imu0/data.csv", line=5, column=3, delta=1e-3):
    """Add ``delta`` to one value of an IMU file and record the file's new sha256 in files and
    in imu.sha256 (so only the re-derivation from the spec can catch it); the expected line."""
    path = root / name
    lines = path.read_text().split("\n")
    header = lines[0].split(",")
    values = lines[line].split(",")
    values[column] = repr(float(values[column]) + delta)
    lines[line] = ",".join(values)
    path.write_text("\n".join(lines))
    digest = sha256_file(path)
    _edit(root, lambda raw: (raw["files"].__setitem__(name, digest),
                             raw["imu"]["sha256"].__setitem__(name, digest)))
    return (f"{name}: is not the IMU the spec makes (render.dataset_format.imu_files): line "
            f"{line + 1} (t = {values[0]} ns), column {header[column]!r}: {values[column]!r}")


@pytest.mark.parametrize(("name", "column"), [("imu0/data.csv", 3), ("imu0/truth.csv", 9)])
def test_an_edited_imu_sample_with_its_checksums_updated_fails_the_full_check(imu_ds, name,
                                                                             column):
    expected = _edit_sample(imu_ds, name, column=column)
    problems = _all_modes(imu_ds)
    assert problems["quick"] == [] and problems["records"] == []  # the checksums agree
    assert len(problems["full"]) == 1 and problems["full"][0].startswith(expected), problems


def test_an_imu_file_of_fewer_samples_names_the_line_counts(imu_ds):
    path = imu_ds / "imu0/data.csv"
    path.write_bytes(b"".join(path.read_bytes().splitlines(keepends=True)[:-1]))
    _relist(imu_ds, "imu0/data.csv")
    _edit(imu_ds, lambda raw: raw["imu"]["sha256"].__setitem__("imu0/data.csv",
                                                              raw["files"]["imu0/data.csv"]))
    samples = json.loads((imu_ds / "dataset.json").read_text())["imu"]["samples"]
    assert verify_dataset(imu_ds) == [
        f"imu0/data.csv: is not the IMU the spec makes (render.dataset_format.imu_files): "
        f"{samples} lines, the spec's IMU has {samples + 1}"]


def test_an_imu_file_grown_past_the_read_cap_is_one_line(imu_ds):
    from omnisynth.validate.dataset.verify_full import IMU_FILE_SLACK

    path = imu_ds / "imu0/truth.csv"
    size = path.stat().st_size
    with open(path, "ab") as fh:
        fh.write(b"0," * IMU_FILE_SLACK)
    _relist(imu_ds, "imu0/truth.csv")
    _edit(imu_ds, lambda raw: raw["imu"]["sha256"].__setitem__("imu0/truth.csv",
                                                              raw["files"]["imu0/truth.csv"]))
    assert verify_dataset(imu_ds) == [
        f"imu0/truth.csv: is not the IMU the spec makes (render.dataset_format.imu_files): more "
        f"than {size + IMU_FILE_SLACK} bytes, the spec's IMU makes {size}"]


def _set_noise(raw):
    noise = raw["imu"]["noise"]
    noise["gyroscope_random_walk"] *= 1 + 1e-9  # below POSE_ATOL in absolute terms: exact
    return repr(noise["gyroscope_random_walk"])


IMU_EDITS = [  # (id, change of dataset.json, the line of records and full, quick: "same" or None)
    ("rate", lambda raw: raw["imu"].__setitem__("rate_hz", 100.0),
     "dataset.json: imu.rate_hz: 100.0, unlike the spec's [imu]", None),
    ("noise", _set_noise, "dataset.json: imu.noise.gyroscope_random_walk: ", None),
    ("T_rig_imu", lambda raw: raw["imu"]["T_rig_imu"][1].__setitem__(3, -0.021),
     "dataset.json: imu.T_rig_imu[1][3]: -0.021, unlike the spec's [imu]", None),
    ("seed", lambda raw: raw["imu"].__setitem__("seed", raw["imu"]["seed"] + 1),
     "dataset.json: imu.seed: ", None),
    ("gravity", lambda raw: raw["imu"]["gravity"].__setitem__(1, 9.81),
     "dataset.json: imu.gravity[1]: 9.81, unlike the spec's [imu]", None),
    ("bias", lambda raw: raw["imu"]["accel_bias0"].__setitem__(2, 0.0),
     "dataset.json: imu.accel_bias0[2]: 0.0, unlike the spec's [imu]", None),
    ("span", lambda raw: raw["imu"].__setitem__("samples", raw["imu"]["samples"] - 1),
     "dataset.json: imu.samples: ", None),
    ("knots", lambda raw: raw["imu"]["spline"].__setitem__("knot_ns", 40000000),
     "dataset.json: imu.spline.knot_ns: 40000000, unlike the spec's [imu]", None),
    ("record-removed", lambda raw: raw.pop("imu"),
     "dataset.json: imu: missing, but the spec has [imu]", "same"),
    ("not-an-object", lambda raw: raw.__setitem__("imu", []),
     "dataset.json: imu: must be an object, got a list", "same"),
    ("digest-unlike-files", lambda raw: raw["imu"]["sha256"].__setitem__("imu0/truth.csv",
                                                                         "0" * 64),
     "dataset.json: imu.sha256['imu0/truth.csv']: '0000", "same"),
    ("digest-missing", lambda raw: raw["imu"]["sha256"].pop("imu0/truth.csv"),
     "dataset.json: imu.sha256: must name exactly imu0/data.csv, imu0/truth.csv", "same"),
    ("file-unlisted", lambda raw: raw["files"].pop("imu0/truth.csv"),
     "dataset.json: imu.sha256['imu0/truth.csv']: imu0/truth.csv is not listed in files",
     "same"),
    ("velocity", lambda raw: raw["frames"][1]["v_world_rig"].__setitem__(0, 0.5),
     "dataset.json: frames[1] (0001).v_world_rig: differs from the spec's spline by ", None),
    ("angular-velocity", lambda raw: raw["frames"][2]["omega_rig"].__setitem__(2, 1.0),
     "dataset.json: frames[2] (0002).omega_rig: differs from the spec's spline by ", None),
    ("velocity-missing", lambda raw: raw["frames"][0].pop("v_world_rig"),
     "dataset.json: frames[0] (0000).v_world_rig: must be a 3 array of finite numbers", None),
]


@pytest.mark.parametrize(("change", "line", "quick"), [e[1:] for e in IMU_EDITS],
                         ids=[e[0] for e in IMU_EDITS])
def test_an_edited_imu_record_or_frame_velocity_is_one_line(imu_ds, change, line, quick):
    _edit(imu_ds, change)
    problems = _all_modes(imu_ds)
    for mode in ("records", "full"):
        assert len(problems[mode]) == 1 and problems[mode][0].startswith(line), (mode, problems)
    if quick is None:  # a value only the spec can tell: the quick check reads no spec
        assert problems["quick"] == []
    else:  # the record's place and its digests: the quick check's, which the others run
        assert problems["quick"] == problems["records"]
    with pytest.raises(ValidationError, match="failed verification"):
        verify_inputs(imu_ds)


def test_a_foreign_file_listed_in_the_imu_folder_is_one_line(imu_ds):
    (imu_ds / "imu0/extra.csv").write_text("1,2,3\n")
    _relist(imu_ds, "imu0/extra.csv")
    assert _all_modes(imu_ds) == dict.fromkeys(MODES, [
        "dataset.json: files: 'imu0/extra.csv' is not one of the IMU's files (imu0/data.csv, "
        "imu0/truth.csv)"])


def test_a_missing_imu_file_is_one_line(imu_ds):
    (imu_ds / "imu0/truth.csv").unlink()
    assert _all_modes(imu_ds) == dict.fromkeys(MODES, [
        "imu0/truth.csv: missing (dataset.json lists it)"])


def test_a_spurious_imu_record_or_velocity_is_one_line(imu_bases, two_frames):
    """two_frames' spec has no [imu] and no spline: an IMU record copied from another dataset
    is one line in every check, a frame's velocity one line in the records' checks."""
    imu = json.loads((imu_bases["one"] / "dataset.json").read_text())["imu"]
    _edit(two_frames, lambda raw: raw.__setitem__("imu", imu))
    assert _all_modes(two_frames) == dict.fromkeys(MODES, [
        "dataset.json: imu: the spec has no [imu], so the dataset has no IMU record"])
    _edit(two_frames, lambda raw: (raw.pop("imu"), raw["frames"][1].__setitem__(
        "omega_rig", [0.0, 0.0, 0.0])))
    assert _all_modes(two_frames) == {"quick": [], **dict.fromkeys(("records", "full"), [
        "dataset.json: frames[1] (0001).omega_rig: only the frames of a spline sequence "
        "(views.interpolation = 'bspline') carry one"])}


def test_imu_files_listed_without_an_imu_are_one_line(imu_bases, two_frames):
    for name in ("imu0/data.csv", "imu0/truth.csv"):
        (two_frames / name).parent.mkdir(exist_ok=True)
        shutil.copy(imu_bases["one"] / name, two_frames / name)
    _relist(two_frames, "imu0/data.csv", "imu0/truth.csv")
    assert _all_modes(two_frames) == dict.fromkeys(MODES, [
        "dataset.json: files: imu0/data.csv, imu0/truth.csv listed, but the spec has no [imu] "
        "(the dataset has no IMU)"])


def test_a_rig_imu_datasets_velocity_is_checked_for_every_camera(imu_bases, tmp_path):
    root = tmp_path / "rig"
    shutil.copytree(imu_bases["rig"], root)
    def change(raw):
        raw["frames"][3]["v_world_rig"][0] += 1e-6
    _edit(root, change)
    assert [p.split(" by ")[0] for p in verify_dataset(root, full=False, records=True)] == [
        "dataset.json: frames[3] (right/0001).v_world_rig: differs from the spec's spline"]


# ---------------------------------------------------------------------------------------------
# camera timing (issue 23 item 3): time_offset, exposure, a rolling shutter
# ---------------------------------------------------------------------------------------------

TIMED_KB4 = {"model": "kb4", "width": 64, "height": 48, "fx": 19.0, "fy": 19.0, "cx": 31.5,
             "cy": 23.5, "k1": 0.0083, "k2": 0.0012, "k3": -0.0004, "k4": 3e-5,
             "shutter": "rolling", "line_delay": 30e-6, "time_offset": 0.002}
"""A 64 x 48 kb4 camera (a model whose record has a fixed key set) with a 30 us rolling
shutter and a 2 ms offset."""


def _timed_data(name):
    """tests/render/test_spec_imu.py's 3-frame spline sequence (64x48, 1 spp, no IMU) with
    ``name``'s timing: "rolling" (TIMED_KB4), "exposure" (the omnidir camera, 10 ms, -1 ms
    offset), "rig" (a rolling left camera beside a default right one)."""
    from tests.render.test_spec_cameras import LEFT, RIGHT
    from tests.render.test_spec_imu import imu_data

    if name == "rig":
        data = imu_data(rig=[{**LEFT, "shutter": "rolling", "line_delay": 30e-6,
                              "time_offset": 0.002}, RIGHT])
    else:
        data = imu_data()
        data["camera"] = (dict(TIMED_KB4) if name == "rolling" else
                          {**data["camera"], "exposure": 0.01, "time_offset": -0.001})
    del data["imu"]
    return data


@pytest.fixture(scope="module")
def timed_bases(tmp_path_factory, mitsuba_llvm):
    """A fresh dataset of each of _timed_data's timings."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec

    out = {}
    for name in ("rolling", "exposure", "rig"):
        out[name] = tmp_path_factory.mktemp(f"timed_{name}") / "ds"
        write_dataset(parse_spec(_timed_data(name)), out[name])
    return out


@pytest.mark.parametrize("name", ["rolling", "exposure", "rig"])
def test_a_fresh_timed_dataset_passes_every_check(timed_bases, name):
    root = timed_bases[name]
    raw = json.loads((root / "dataset.json").read_text())
    assert "timing" in raw["camera"]  # the first camera is timed in all three
    if name == "rig":
        assert ["timing" in e for e in raw["rig"]["cameras"]] == [True, False]
    timed = [f for f in raw["frames"] if f.get("camera", "left") == "left"]
    assert timed and all("t_frame_ns" in f for f in timed)
    rolling = name != "exposure"
    assert all(("corner_times_ns" in t) == rolling for f in timed for t in f["targets"])
    assert _all_modes(root) == {"quick": [], "records": [], "full": []}
    verify_inputs(root)


def _bump_corner_time(delta, frame=2):
    """A change adding ``delta`` ns to the first visible corner's time of ``frame``."""
    def change(raw):
        target = raw["frames"][frame]["targets"][0]
        target["corner_times_ns"][target["corners_valid"].index(True)] += delta
    return change


def _copy_timing(raw):
    """The first camera's timing record (a timing to put where the spec has none)."""
    return dict(raw["camera"]["timing"])


TIMING_EDITS = [  # (id, dataset, change of dataset.json, the one line of records and full)
    ("line_delay", "rolling",
     lambda raw: raw["camera"]["timing"].__setitem__("line_delay", 3.1e-5),
     "dataset.json: camera.timing.line_delay: 3.1e-05, unlike the spec's camera's timing"),
    ("time_offset", "exposure",
     lambda raw: raw["camera"]["timing"].__setitem__("time_offset", 0.0),
     "dataset.json: camera.timing.time_offset: 0.0, unlike the spec's camera's timing"),
    ("exposure", "exposure",
     lambda raw: raw["camera"]["timing"].__setitem__("exposure", 0.02),
     "dataset.json: camera.timing.exposure: 0.02, unlike the spec's camera's timing"),
    ("timing-missing", "rolling", lambda raw: raw["camera"].pop("timing"),
     "dataset.json: camera.timing: missing, but the spec's camera has a timing"),
    ("rig-line_delay", "rig",
     lambda raw: raw["rig"]["cameras"][0]["timing"].__setitem__("line_delay", 3.1e-5),
     "dataset.json: rig.cameras[0].timing.line_delay: 3.1e-05, unlike the spec's cameras[0]'s "
     "timing"),
    ("rig-time_offset-of-camera", "rig",
     lambda raw: raw["camera"]["timing"].__setitem__("time_offset", 0.003),
     "dataset.json: camera.timing.time_offset: 0.003, unlike the spec's cameras[0]'s timing"),
    ("timing-where-the-spec-has-none", "rig",
     lambda raw: raw["rig"]["cameras"][1].__setitem__("timing", _copy_timing(raw)),
     "dataset.json: rig.cameras[1].timing: the spec's cameras[1] has the default timing"),
    ("timing-in-a-rig-camera-record", "rig",
     lambda raw: raw["rig"]["cameras"][1]["camera"].__setitem__("timing", _copy_timing(raw)),
     "dataset.json: rig.cameras[1].camera.timing: a rig camera's timing is its entry's"),
    ("t_frame_ns", "exposure",
     lambda raw: raw["frames"][1].__setitem__("t_frame_ns", raw["frames"][1]["t_frame_ns"] + 1),
     "dataset.json: frames[1] (0001).t_frame_ns: 99000001, not the spec's t_frame (99000000 ns"),
    ("t_frame_ns-missing", "rolling", lambda raw: raw["frames"][0].pop("t_frame_ns"),
     "dataset.json: frames[0] (0000).t_frame_ns: missing, not the spec's t_frame (2000000 ns"),
    ("t_frame_ns-of-an-untimed-camera", "rig",
     lambda raw: raw["frames"][1].__setitem__("t_frame_ns", raw["frames"][1]["timestamp_ns"]),
     "dataset.json: frames[1] (right/0000).t_frame_ns: only the frames of a camera with a "
     "timing"),
    ("corner-time", "rolling", _bump_corner_time(1.0),
     "dataset.json: frames[2] (0002).targets[0] (board).corner_times_ns["),
    ("rig-corner-time", "rig", _bump_corner_time(-1.0),
     "dataset.json: frames[2] (left/0001).targets[0] (board).corner_times_ns["),
    ("corner-times-of-a-global-shutter", "exposure",
     lambda raw: raw["frames"][0]["targets"][0].__setitem__(
         "corner_times_ns", [0.0] * len(raw["frames"][0]["targets"][0]["corners_valid"])),
     "dataset.json: frames[0] (0000).targets[0] (board).corner_times_ns: only a rolling "
     "shutter's targets carry one"),
    ("corner-times-missing", "rolling",
     lambda raw: raw["frames"][1]["targets"][0].pop("corner_times_ns"),
     "dataset.json: frames[1] (0001).targets[0] (board).corner_times_ns: must list 30 times"),
]


@pytest.mark.parametrize(("name", "change", "line"), [e[1:] for e in TIMING_EDITS],
                         ids=[e[0] for e in TIMING_EDITS])
def test_an_edited_timing_record_or_frame_time_is_one_line(timed_bases, tmp_path, name,
                                                            change, line):
    root = tmp_path / name
    shutil.copytree(timed_bases[name], root)
    _edit(root, change)
    problems = _all_modes(root)
    assert problems["quick"] == []  # a value only the spec can tell
    for mode in ("records", "full"):
        assert len(problems[mode]) == 1 and problems[mode][0].startswith(line), (mode, problems)
    with pytest.raises(ValidationError, match="failed verification"):
        verify_inputs(root)


def test_a_corner_time_moved_by_less_than_the_tolerance_passes(timed_bases, tmp_path):
    """CORNER_TIME_TOL_ROWS x 30 us = 0.03 ns: 0.01 ns passes, 0.05 ns does not."""
    from omnisynth.validate.dataset.verify_full import CORNER_TIME_TOL_ROWS

    tol = CORNER_TIME_TOL_ROWS * 30_000
    root = tmp_path / "rolling"
    shutil.copytree(timed_bases["rolling"], root)
    _edit(root, _bump_corner_time(tol / 3))
    assert verify_dataset(root, full=False, records=True) == []
    _edit(root, _bump_corner_time(tol))  # now 4/3 of the tolerance away
    assert len(verify_dataset(root, full=False, records=True)) == 1
