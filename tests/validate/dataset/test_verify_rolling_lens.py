"""A rolling shutter with a lens on (issue 23's rolling-shutter truth, issue 24's lens): a
dataset written by render/dataset.py whose camera has a 100 us line delay, vignetting and a
thin-lens aperture. The geometry layers are the chief ray's (docs/DESIGN.md, "Time"), so the
EXR positions reprojected at each row's time still agree with the truth corners within 0.01 px
and equal, value for value, those of the same camera without its lens; ``verify`` (quick,
records and full) passes such a dataset, also for a kb4 camera and a rig whose first camera
has the lens (both refused before: the ``lens`` key was "not part of a kb4 camera's record",
and the rig's ``camera`` record "unlike rig.cameras[0].camera"), and names an edited corner
time or lens record in one line (before, any edit of the lens record passed)."""

from __future__ import annotations

import json
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from omnisynth.render.exr import read_exr
from omnisynth.validate.dataset.verify import verify_dataset
from tests.render.test_frame_renderer import exr_corners, moving_spec
from tests.validate.dataset.test_verify import MODES, _edit

LENS = {"vignetting": [-0.2], "aperture_radius": 0.004, "focus_distance": 0.4}
"""Vignetting 1 - 0.2 theta^2 and a 4 mm pupil focused at 0.4 m: the board at about 0.7 m
is blurred by a circle of confusion of about 0.4 px (the record's blur says how much)."""
ROLLING = {"shutter": "rolling", "line_delay": 100e-6}
"""test_frame_renderer's rolling shutter: 100 us a row, some 0.05 px of motion a row."""
GEOMETRY = ("distance", "position.X", "position.Y", "position.Z", "normal.X", "normal.Y",
            "normal.Z", "valid")


def _lens_data(name: str) -> dict:
    """The spec data of ``name``: "omnidir" (test_frame_renderer's moving 96 x 72 omnidir
    camera, 3 frames, with ROLLING and LENS), "plain" (the same without the lens), "kb4"
    (test_verify's rolling kb4 with LENS), "rig" (its rolling left camera with LENS beside a
    right one without)."""
    from tests.validate.dataset.test_verify import _timed_data

    if name in ("omnidir", "plain"):
        return moving_spec({**ROLLING, **({"lens": LENS} if name == "omnidir" else {})})
    data = _timed_data("rolling" if name == "kb4" else "rig")
    (data["camera"] if name == "kb4" else data["cameras"][0])["lens"] = LENS
    return data


@pytest.fixture(scope="module")
def bases(tmp_path_factory, mitsuba_llvm):
    """A fresh dataset of each _lens_data case but "plain" (1 spp, tiny: 2 to 4 s each)."""
    from omnisynth.render.dataset import write_dataset
    from omnisynth.render.spec import parse_spec

    out = {}
    for name in ("omnidir", "kb4", "rig"):
        out[name] = tmp_path_factory.mktemp(f"rolling_lens_{name}") / "ds"
        write_dataset(parse_spec(_lens_data(name)), out[name])
    return out


def _modes(root) -> dict[str, list[str]]:
    return {mode: verify_dataset(root, **kwargs) for mode, kwargs in MODES.items()}


def test_the_lens_is_on(bases):
    """What the other tests rely on: the records hold the lens, a blur that is not nothing
    and the vignetting layer, which darkens the rim."""
    root = bases["omnidir"]
    raw = json.loads((root / "dataset.json").read_text())
    assert raw["camera"]["lens"]["aperture_radius"] == LENS["aperture_radius"]
    assert raw["camera"]["timing"]["line_delay"] == ROLLING["line_delay"]
    blur = raw["frames"][1]["targets"][0]["blur"]
    assert blur["coc_radius_px"] > 0.1, blur
    vignetting = read_exr(root / "exr" / "0001.exr")["vignetting"]
    assert vignetting.max() <= 1.0 and vignetting[vignetting > 0].min() < 0.9


def test_rolling_truth_corners_are_where_the_exr_sees_them_with_a_lens(bases):
    """Every frame: each visible corner of dataset.json (corners_px, at its own row's time)
    against the EXR's positions, found as test_frame_renderer does; and the global-shutter
    projection (every corner at t_frame) is off by more than 0.1 px, so the check can tell."""
    from omnisynth.render.spec import parse_spec

    root = bases["omnidir"]
    raw = json.loads((root / "dataset.json").read_text())
    spec = parse_spec(_lens_data("omnidir"))
    placed = spec.targets[0]
    T_target_world = np.linalg.inv(placed.T_world_target)
    worst, worst_global, seen_total = 0.0, 0.0, 0
    for frame in raw["frames"]:
        target = frame["targets"][0]
        valid = np.array(target["corners_valid"])
        truth = SimpleNamespace(
            corners_px=np.array([c if c is not None else [np.nan, np.nan]
                                 for c in target["corners_px"]], dtype=float),
            corners_valid=valid, object_points=np.array(target["object_points"]))
        seen = exr_corners(read_exr(root / frame["exr"]), truth, T_target_world)
        ok = np.isfinite(seen[:, 0])
        seen_total += int(ok.sum())
        if not ok.any():
            continue
        worst = max(worst, float(np.linalg.norm(seen[ok] - truth.corners_px[ok], axis=1).max()))
        world = (placed.T_world_target @ np.c_[truth.object_points, np.ones(len(valid))].T).T
        cam = (np.array(frame["T_cam_world"]) @ world.T).T[:, :3]
        global_uv, _ = spec.camera.project(cam)
        worst_global = max(worst_global, float(np.linalg.norm(seen[ok] - global_uv[ok],
                                                              axis=1).max()))
    assert seen_total >= 30
    # 0.01 px: the bound (what is left is the bilinear cell's curvature, about 1e-3 px
    # on this lens, and float32 positions: test_frame_renderer's budget, the lens adding none)
    assert worst < 0.01, worst
    assert worst_global > 0.1, worst_global


def test_the_lens_changes_no_geometry_layer(bases):
    """The same rolling-shutter camera rendered without its lens (FrameRenderer, frame 1):
    every geometry layer equal to the dataset's, the colour not (the lens is in the colour
    only)."""
    from omnisynth.render.frame_renderer import FrameRenderer
    from omnisynth.render.scene import build_frames
    from omnisynth.render.spec import parse_spec

    plain = parse_spec(_lens_data("plain"))
    layers = FrameRenderer(plain).render(build_frames(plain)[1])
    lensed = read_exr(bases["omnidir"] / "exr" / "0001.exr")
    for name in GEOMETRY:
        assert np.array_equal(np.asarray(layers[name], np.float32), lensed[name]), name
    assert not np.array_equal(np.asarray(layers["G"], np.float32), lensed["G"])


@pytest.mark.parametrize("name", ["omnidir", "kb4", "rig"])
def test_a_fresh_rolling_lens_dataset_passes_every_check(bases, name):
    assert _modes(bases[name]) == {"quick": [], "records": [], "full": []}


def _bump_corner_time(raw):
    target = raw["frames"][2]["targets"][0]
    target["corner_times_ns"][target["corners_valid"].index(True)] += 1.0  # 10 x tolerance


def _entry(raw, k):
    return raw["rig"]["cameras"][k]


EDITS = [  # (id, dataset, change of dataset.json, the one line of records and full)
    ("corner-time", "omnidir", _bump_corner_time,
     "dataset.json: frames[2] (0002).targets[0] (board).corner_times_ns["),
    ("vignetting", "omnidir",
     lambda raw: raw["camera"]["lens"].__setitem__("vignetting_coefficients", [-0.3]),
     "dataset.json: camera.lens.vignetting_coefficients[0]: -0.3, unlike the spec's camera's "
     "lens"),
    ("aperture", "omnidir", lambda raw: raw["camera"]["lens"].__setitem__("aperture_radius",
                                                                          0.003),
     "dataset.json: camera.lens.aperture_radius: 0.003, unlike the spec's camera's lens"),
    ("focus", "kb4", lambda raw: raw["camera"]["lens"].__setitem__("focus_distance", 0.5),
     "dataset.json: camera.lens.focus_distance: 0.5, unlike the spec's camera's lens"),
    ("lens-missing", "omnidir", lambda raw: raw["camera"].pop("lens"),
     "dataset.json: camera.lens: missing, but the spec's camera has a lens"),
    ("rig-lens", "rig", lambda raw: _entry(raw, 0)["lens"].__setitem__("psf_sigma", [0.5]),
     "dataset.json: rig.cameras[0].lens.psf_sigma: "),
    ("lens-where-the-spec-has-none", "rig",
     lambda raw: _entry(raw, 1).__setitem__("lens", dict(_entry(raw, 0)["lens"])),
     "dataset.json: rig.cameras[1].lens: the spec's cameras[1] has the default lens"),
    ("lens-in-a-rig-camera-record", "rig",
     lambda raw: _entry(raw, 1)["camera"].__setitem__("lens", dict(_entry(raw, 0)["lens"])),
     "dataset.json: rig.cameras[1].camera.lens: a rig camera's lens is its entry's"),
]


@pytest.mark.parametrize(("name", "change", "line"), [e[1:] for e in EDITS],
                         ids=[e[0] for e in EDITS])
def test_an_edited_corner_time_or_lens_record_is_one_line(bases, tmp_path, name, change, line):
    root = tmp_path / name
    shutil.copytree(bases[name], root)
    _edit(root, change)
    problems = _modes(root)
    assert problems["quick"] == []  # a value only the spec can tell
    for mode in ("records", "full"):
        assert len(problems[mode]) == 1 and problems[mode][0].startswith(line), (mode, problems)
