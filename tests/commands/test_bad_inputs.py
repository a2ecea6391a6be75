"""Every bad input of every command is refused the same way (issue 9): ONE line on stderr,
``omnisynth: error: ...`` (argparse: ``omnisynth SUB: error: ...``), exit status 2, naming the
field, the flag or the file; never a traceback; and nothing on disk changed.

One table, :data:`CASES`, each case a command line with placeholders and the files it needs:

    {tmp}     the case's own empty folder (also the working directory while it runs)
    {ds}      a dataset: the session's ``calib8_dataset`` / ``table3_dataset`` (read-only,
              every case against it passes ``--out`` inside {tmp}), or a copy in {tmp}/ds
              when the case lets the command pick its default output folder
    {scenes}  the shipped specs (scenes/)

The command runs in-process (``omnisynth.commands.main``; argparse errors inside
``pytest.raises(SystemExit)``), its stderr from capsys plus the Python warnings a shell would
show (pytest keeps warnings off stderr). Cases marked ``isolate`` run in a forked child with
its address space limited, because a missing refusal there allocates without bound.

Each case asserts the exit status, that stderr is exactly one non-empty line holding the
expected substrings, that no "Traceback" is printed, and that a snapshot (relative path, kind,
size, mtime_ns) of {tmp} and of the dataset read is the same before and after (so the --out
folder was not created either).
"""

from __future__ import annotations

import contextlib
import faulthandler
import io
import json
import os
import pickle
import re
import resource
import select
import shutil
import signal
import subprocess
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

from omnisynth.commands import main
from tests.conftest import SCENES
from tests.stderr_capture import printed_warnings

DIR = object()
"""A ``files`` value: make an empty folder at that name."""

HAS_GPU = Path("/dev/nvidia0").exists() or shutil.which("nvidia-smi") is not None
ONE_LINE = re.compile(r"^omnisynth( [a-z]+){0,2}: error: \S")  # "omnisynth camera convert: "

# Safety nets: flags appended to cases whose input must be refused at spec time, so that a
# case whose refusal is missing renders one tiny frame instead of a whole dataset.
RENDER_SAFE = ("--frames", "1", "--spp", "1", "--resolution", "40x30")
NAV_SAFE = ("--keys", "2")


@dataclass(frozen=True)
class Edit:
    """A shipped spec with one text replacement (the test fails if ``old`` is not there)."""

    scene: str
    old: str
    new: str

    def text(self) -> str:
        text = (SCENES / f"{self.scene}.toml").read_text()
        if self.old not in text:
            pytest.fail(f"stale case: {self.old!r} is not in scenes/{self.scene}.toml")
        return text.replace(self.old, self.new, 1)


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    expect: tuple[str, ...]
    files: tuple[tuple[str, object], ...] = ()  # name -> str | bytes | Edit | DIR
    dataset: str | None = None  # "calib8" | "table3"
    copy: bool = False  # copy the dataset into {tmp}/ds (the command writes beside it)
    usage: bool = False  # an argparse error: SystemExit(2) from parse_args
    gpu_absent: bool = False  # only meaningful on a machine without a GPU
    isolate: bool = False  # run in a forked child with limited memory (see _run_forked)

    def param(self) -> object:
        marks = [pytest.mark.skipif(HAS_GPU, reason="a GPU is present")] if self.gpu_absent \
            else []
        return pytest.param(self, id=self.id, marks=marks)


CASES: list[Case] = []


def add(*cases: Case) -> None:
    CASES.extend(cases)


# ---------------------------------------------------------------------------------------------
# render: broken spec files
# ---------------------------------------------------------------------------------------------


def render_spec(id_: str, scene: str, old: str, new: str, *expect: str,
                extra: tuple[str, ...] = RENDER_SAFE, gpu_absent: bool = False) -> Case:
    return Case(f"render-spec-{id_}", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                       *extra), expect,
                files=(("spec.toml", Edit(scene, old, new)),), gpu_absent=gpu_absent)


C, R, T = "orifl190_calib", "room_views", "table3"
CAMERA_KEYS = ("width = 640\nheight = 480\nfu = 870.60\nfv = 868.34\nu0 = 327.37\n"
               "v0 = 231.87\nxi = 2.916\n")
"""The keys of orifl190_calib's [camera] (a rig camera's table in the rig cases)."""
N, W = "navigation", "navigation_wall"
add(
    # camera: wrong type, string number, bool, NaN/inf, range, missing / unknown keys
    render_spec("fu-string", C, "fu = 870.60", 'fu = "870.6"', "camera.fu"),
    render_spec("fu-bool", C, "fu = 870.60", "fu = true", "camera.fu"),
    render_spec("fu-nan", C, "fu = 870.60", "fu = nan", "camera.fu"),
    render_spec("fu-inf", C, "fu = 870.60", "fu = inf", "camera.fu"),
    render_spec("fu-negative", C, "fu = 870.60", "fu = -870.6", "camera.fu"),
    render_spec("fu-list", C, "fu = 870.60", "fu = [870.6]", "camera.fu"),
    render_spec("fu-huge-integer", C, "fu = 870.60", "fu = 1" + "0" * 400, "camera.fu"),
    render_spec("fu-degenerate", C, "fu = 870.60", "fu = 1e-9", "camera:"),
    render_spec("xi-degenerate", C, "\nxi = 2.916", "\nxi = 1e6", "camera:"),
    render_spec("xi-negative", C, "\nxi = 2.916", "\nxi = -0.5", "camera.xi"),
    render_spec("xi-string", C, "\nxi = 2.916", '\nxi = "2.916"', "camera.xi"),
    render_spec("width-zero", C, "width = 640", "width = 0", "camera.width"),
    render_spec("width-float", C, "width = 640", "width = 640.5", "camera.width"),
    render_spec("height-string", C, "height = 480", 'height = "480"', "camera.height"),
    render_spec("width-huge", C, "width = 640", "width = 1" + "0" * 30, "camera.width"),
    render_spec("camera-missing-fu", C, "fu = 870.60\n", "", "camera", "fu"),
    render_spec("camera-unknown-key", C, "[camera]", "[camera]\nfocal = 3.0", "camera", "focal"),
    render_spec("camera-not-a-table", C, "[camera]\nwidth = 640", "camera = 3\n[camera_]\n"
                "width = 640", "spec", "camera_"),
    render_spec("camera-bad-model", C, "[camera]\n", '[camera]\nmodel = "fisheye"\n',
                "camera.model", "fisheye", "kb4"),
    # [[cameras]]: a rig (render/spec_cameras.py)
    render_spec("rig-and-camera", C, "[camera]\n", f"[[cameras]]\n{CAMERA_KEYS}[camera]\n",
                "[camera]", "[[cameras]]", "not both"),
    render_spec("rig-no-camera", C, f"[camera]\n{CAMERA_KEYS}", "", "spec", "[[cameras]]",
                "neither"),
    render_spec("rig-duplicate-name", C, "[camera]\n", f'[[cameras]]\nname = "a"\n{CAMERA_KEYS}'
                '[[cameras]]\nname = "a"\n', "cameras[1].name", "'a'"),
    render_spec("rig-reserved-name", C, "[camera]\n", '[[cameras]]\nname = "images"\n',
                "cameras[0].name", "images"),
    render_spec("rig-not-rigid", C, "[camera]\n", "[[cameras]]\nT_rig_cam = [[1, 0.01, 0, 0], "
                "[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n", "cameras[0].T_rig_cam", "rigid"),
    render_spec("rig-pose-twice", C, "[camera]\n", "[[cameras]]\nposition = [0, 0, 0]\n"
                "T_rig_cam = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n",
                "cameras[0]", "T_rig_cam", "position", "not both"),
    render_spec("rig-17-cameras", C, "[camera]\n", f"[[cameras]]\n{CAMERA_KEYS}" * 16
                + "[[cameras]]\n", "cameras", "at most 16", "17"),
    render_spec("rig-bad-model", C, "[camera]\n", '[[cameras]]\nmodel = "fisheye"\n',
                "cameras[0].model", "fisheye"),
    render_spec("rig-missing-fu", C, f"[camera]\n{CAMERA_KEYS}", f"[[cameras]]\n{CAMERA_KEYS}"
                "[[cameras]]\n" + CAMERA_KEYS.replace("fu = 870.60\n", ""), "cameras[1]",
                "missing", "fu"),
    # render
    render_spec("spp-zero", C, "spp = 16", "spp = 0", "render.spp"),
    render_spec("spp-string", C, "spp = 16", 'spp = "32"', "render.spp"),
    render_spec("spp-float", C, "spp = 16", "spp = 32.0", "render.spp"),
    render_spec("spp-too-large", C, "spp = 16", "spp = 100000", "render.spp"),
    render_spec("variant-mono", C, 'variant = "llvm_ad_rgb"', 'variant = "llvm_ad_mono"',
                "render.variant"),
    render_spec("variant-scalar-mono", C, 'variant = "llvm_ad_rgb"', 'variant = "scalar_mono"',
                "render.variant"),
    render_spec("variant-number", C, 'variant = "llvm_ad_rgb"', "variant = 3", "render.variant"),
    render_spec("variant-cuda-without-gpu", C, 'variant = "llvm_ad_rgb"',
                'variant = "cuda_ad_rgb"', "render.variant", gpu_absent=True),
    render_spec("max-depth-zero", C, "max_depth = 2", "max_depth = 0", "render.max_depth"),
    render_spec("render-unknown-key", C, "max_depth = 2", "max_depth = 2\nsamples = 4",
                "render", "samples"),
    # response
    render_spec("exposure-zero", C, "exposure = 1.0", "exposure = 0.0", "response.exposure"),
    render_spec("exposure-inf", C, "exposure = 1.0", "exposure = inf", "response.exposure"),
    render_spec("curve-unknown", C, 'curve = "srgb"', 'curve = "log"', "response.curve"),
    render_spec("full-well-negative", C, "full_well = 4000.0", "full_well = -1.0",
                "response.noise.full_well"),
    render_spec("noise-not-a-table", C, "noise = { full_well = 4000.0, read_noise = 3.0 }",
                "noise = 3", "response.noise"),
    render_spec("bayer-pattern-unknown", C, 'curve = "srgb"',
                'curve = "srgb"\nbayer = { pattern = "RGBG" }', "response.bayer.pattern", "RGGB"),
    render_spec("prnu-too-large", C, 'curve = "srgb"',
                'curve = "srgb"\nfixed_pattern = { prnu = 0.5 }', "response.fixed_pattern.prnu",
                "[0.0, 0.2]"),
    render_spec("gain-without-noise", C, "noise = { full_well = 4000.0, read_noise = 3.0 }",
                "gain = 4.0", "response.gain", "[response.noise]"),
    render_spec("curve-points-falling", C, 'curve = "srgb"',
                'curve = "measured"\ncurve_points = [[0, 0], [0.5, 0.8], [1, 0.6]]',
                "response.curve_points", "never fall"),
    # scene, targets
    render_spec("environment-negative", C, "environment = 0.45", "environment = -1.0",
                "scene.environment"),
    render_spec("light-radius-zero", C, "radius = 0.2", "radius = 0.0", "scene.lights[0].radius"),
    render_spec("light-position-2", C, "position = [0.3, -0.9, -1.2]", "position = [0.3, -0.9]",
                "scene.lights[0].position"),
    render_spec("light-position-inf", C, "position = [0.3, -0.9, -1.2]",
                "position = [inf, -0.9, -1.2]", "scene.lights[0].position"),
    render_spec("inner-corners-1", C, "inner_corners = [8, 6]", "inner_corners = [8]",
                "targets[0].inner_corners"),
    render_spec("inner-corners-small", C, "inner_corners = [8, 6]", "inner_corners = [1, 6]",
                "targets[0].inner_corners"),
    render_spec("square-size-string", C, "square_size = 0.05", 'square_size = "0.05"',
                "targets[0].square_size"),
    render_spec("target-missing-id", C, 'id = "board"\n', "", "targets[0].id"),
    # views (around_target)
    render_spec("count-zero", C, "count = 25", "count = 0", "views.count"),
    render_spec("count-float", C, "count = 25", "count = 2.5", "views.count"),
    render_spec("distance-one-value", C, "distance = [0.3, 0.75]", "distance = [0.3]",
                "views.distance"),
    render_spec("distance-nan", C, "distance = [0.3, 0.75]", "distance = [0.3, nan]",
                "views.distance"),
    render_spec("distance-reversed", C, "distance = [0.3, 0.75]", "distance = [0.75, 0.3]",
                "views.distance"),
    render_spec("off-axis-200", C, "off_axis_deg = [0.0, 90.0]", "off_axis_deg = [0.0, 200.0]",
                "views.off_axis_deg"),
    render_spec("tilt-90", C, "tilt_deg = [0.0, 50.0]", "tilt_deg = [0.0, 90.0]",
                "views.tilt_deg"),
    render_spec("margin-negative", C, "margin_px = 6.0", "margin_px = -1.0", "views.margin_px"),
    render_spec("mode-unknown", C, 'mode = "around_target"', 'mode = "spiral"', "views.mode"),
    render_spec("target-unknown", C, 'target = "board"', 'target = "nope"', "views.target"),
    # top level
    render_spec("seed-negative", C, "seed = 2007", "seed = -1", "spec.seed"),
    render_spec("seed-float", C, "seed = 2007", "seed = 1.5", "spec.seed"),
    render_spec("name-number", C, 'name = "orifl190_calib"', "name = 3", "spec.name"),
    render_spec("top-unknown-key", C, "seed = 2007", "seed = 2007\nframes = 3", "spec",
                "frames"),
    render_spec("views-missing", C, "[views]", "[views_gone]", "spec", "views"),
    # room_views (list mode)
    render_spec("room-size-negative", R, "size = [5.0, 3.0, 6.0]", "size = [5.0, -3.0, 6.0]",
                "scene.room.size"),
    render_spec("room-texture-seed-negative", R, "texture_seed = 5", "texture_seed = -5",
                "scene.room.texture_seed"),
    render_spec("frame-origin-2", R, "origin = [0.0, 0.2, 0.0]", "origin = [0.0, 0.2]",
                "views.frames[0].origin"),
    render_spec("frame-origin-is-target", R, "target = [0.0, 0.2, 1.0]",
                "target = [0.0, 0.2, 0.0]", "views.frames[0]"),
    render_spec("frame-unknown-key", R, "origin = [0.0, 0.2, 0.0]",
                "origin = [0.0, 0.2, 0.0]\nfov = 90", "views.frames[0]", "fov"),
    # table3 (motions mode)
    render_spec("motion-distance-negative", T, "distance = 0.35", "distance = -0.35",
                "views.motions[0].distance"),
    render_spec("motion-rotation-400", T, "rotation_deg = -40.0", "rotation_deg = 400.0",
                "views.motions[1].rotation_deg"),
    render_spec("motion-direction-zero", T, "direction = [0.843, -0.334, 0.422]",
                "direction = [0.0, 0.0, 0.0]", "views.motions[0].direction"),
    render_spec("motion-name-duplicate", T, 'name = "b"', 'name = "a"', "views.motions[1].name"),
    render_spec("base-origin-1e200", T, "origin = [0.0, 0.0, 0.0]", "origin = [1e200, 0.0, 0.0]",
                "views.base"),
    render_spec("base-up-along-view", T, "up = [0.0, -1.0, 0.0]", "up = [0.0, 0.0, 1.0]",
                "views.base"),
    # a navigation spec is not a dataset spec
    render_spec("navigation-spec", "navigation", 'name = "navigation"', 'name = "navigation"',
                "spec", "robot"),
)

# Inputs whose refusal, if missing, allocates without bound: run in a forked child whose
# address space is limited, so that a missing refusal fails the case (as "out of memory")
# instead of exhausting a machine shared with others. check_camera_usable sizes its grid for
# moderate aspect ratios: 2^50 x 480 makes it ask for ~20 GB; a teach_step of 1e-9 m asks
# np.arange for 3e9 arc lengths.
add(
    Case("render-spec-width-2^50", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                    *RENDER_SAFE), ("camera.width",),
         files=(("spec.toml", Edit(C, "width = 640", f"width = {2**50}")),), isolate=True),
    Case("render-resolution-2^50x480", ("render", "{scenes}/orifl190_calib.toml", "--out",
                                        "{tmp}/out", "--resolution", f"{2**50}x480"),
         ("--resolution",), isolate=True),
    Case("navigate-spec-teach-step-1e-9", ("navigate", "{tmp}/nav.toml", "--out", "{tmp}/nav"),
         ("route.teach_step",),
         files=(("nav.toml", Edit(N, "teach_step = 0.25", "teach_step = 1e-9")),),
         isolate=True),
)

# render: the [dataset] table (the dataset card's licence, authors, description)


def dataset_table(id_: str, table: str, *expect: str) -> Case:
    return render_spec(f"dataset-{id_}", C, "seed = 2007\n", f"seed = 2007\n{table}\n",
                       *expect)


add(
    dataset_table("not-a-table", "dataset = 3", "dataset", "expected a table"),
    dataset_table("unknown-key", "[dataset]\nlicence = 'MIT'", "dataset", "'licence'"),
    dataset_table("license-number", "[dataset]\nlicense = 4", "dataset.license"),
    dataset_table("license-empty", "[dataset]\nlicense = ''", "dataset.license"),
    dataset_table("license-not-spdx", "[dataset]\nlicense = 'MIT OR'", "dataset.license",
                  "SPDX"),
    dataset_table("license-two-words", "[dataset]\nlicense = 'creative commons'",
                  "dataset.license", "SPDX"),
    dataset_table("license-two-lines", "[dataset]\nlicense = \"MIT\\nOR Apache-2.0\"",
                  "dataset.license", "one line"),
    dataset_table("authors-a-string", "[dataset]\nauthors = 'Ada'", "dataset.authors", "list"),
    dataset_table("authors-number", "[dataset]\nauthors = ['Ada', 3]", "dataset.authors[1]"),
    dataset_table("authors-empty-name", "[dataset]\nauthors = ['  ']", "dataset.authors[0]"),
    dataset_table("authors-long-name", "[dataset]\nauthors = ['" + "a" * 300 + "']",
                  "dataset.authors[0]", "200 characters"),
    dataset_table("description-number", "[dataset]\ndescription = 3", "dataset.description"),
    dataset_table("description-control", "[dataset]\ndescription = \"a\\u0007b\"",
                  "dataset.description", "control characters"),
)

# render: files that are not spec files
add(
    Case("render-empty-file", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out"),
         ("spec",), files=(("spec.toml", ""),)),
    Case("render-binary-file", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out"),
         ("spec.toml", "not a text file"), files=(("spec.toml", bytes(range(256))),)),
    Case("render-not-utf8", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out"),
         ("spec.toml",), files=(("spec.toml", b'name = "caf\xe9"\n'),)),
    Case("render-not-toml", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out"),
         ("spec.toml", "TOML"), files=(("spec.toml", "name = [\n"),)),
    Case("render-json-not-toml", ("render", "{tmp}/spec.json", "--out", "{tmp}/out"),
         ("spec.json",), files=(("spec.json", '{"name": "x"}\n'),)),
    Case("render-directory", ("render", "{tmp}/specs", "--out", "{tmp}/out"),
         ("specs",), files=(("specs", DIR),)),
    Case("render-missing-file", ("render", "{tmp}/none.toml", "--out", "{tmp}/out"),
         ("none.toml",)),
)

# render: bad flags (on the shipped calibration spec)


def render_flags(id_: str, flags: tuple[str, ...], *expect: str, usage: bool = False,
                 gpu_absent: bool = False) -> Case:
    return Case(f"render-{id_}", ("render", "{scenes}/orifl190_calib.toml", "--out",
                                  "{tmp}/out", *flags), expect, usage=usage,
                gpu_absent=gpu_absent)


add(
    render_flags("spp-0", ("--spp", "0"), "--spp"),
    render_flags("spp-negative", ("--spp", "-1"), "--spp"),
    render_flags("spp-text", ("--spp", "abc"), "--spp", usage=True),
    render_flags("spp-float", ("--spp", "1.5"), "--spp", usage=True),
    # render.spp is at most 65536; the flag that overrides it should be too (--dry-run: a
    # missing refusal costs nothing)
    render_flags("spp-above-spec-limit", ("--spp", "70000", "--dry-run"), "--spp"),
    render_flags("frames-0", ("--frames", "0"), "--frames"),
    render_flags("frames-negative", ("--frames", "-1"), "--frames"),
    render_flags("frames-text", ("--frames", "abc"), "--frames", usage=True),
    render_flags("seed-negative", ("--seed", "-1"), "--seed"),
    render_flags("seed-text", ("--seed", "x"), "--seed", usage=True),
    render_flags("resolution-0x10", ("--resolution", "0x10"), "--resolution"),
    render_flags("resolution-10x0", ("--resolution", "10x0"), "--resolution"),
    render_flags("resolution-negative", ("--resolution", "-640x480"), "--resolution"),
    render_flags("resolution-abc", ("--resolution", "abc"), "--resolution", usage=True),
    render_flags("resolution-one-number", ("--resolution", "640"), "--resolution", usage=True),
    render_flags("resolution-three-numbers", ("--resolution", "640x480x3"), "--resolution",
                 usage=True),
    # within the largest image size (65536), beyond this machine's memory
    render_flags("resolution-too-large-for-memory", ("--resolution", "60000x60000"),
                 "60000x60000", "GiB of memory"),
    render_flags("resolution-beyond-image-limit", ("--resolution", "100000x100000"),
                 "--resolution", "camera.width", "65536"),
    render_flags("resolution-absurd", ("--resolution", "4611686018427387904x480"),
                 "--resolution", "camera.width"),
    render_flags("variant-mono", ("--variant", "llvm_ad_mono"), "--variant"),
    render_flags("variant-spectral", ("--variant", "scalar_spectral"), "--variant"),
    render_flags("variant-unknown", ("--variant", "vulkan"), "--variant"),
    render_flags("variant-empty", ("--variant", ""), "--variant"),
    render_flags("variant-cuda-without-gpu", ("--variant", "cuda_ad_rgb", *RENDER_SAFE),
                 "cuda_ad_rgb", gpu_absent=True),
    render_flags("unknown-flag", ("--bogus",), "--bogus", usage=True),
    Case("render-missing-out", ("render", "{scenes}/orifl190_calib.toml"), ("--out",),
         usage=True),
    Case("render-missing-spec", ("render", "--out", "{tmp}/out"), ("SPEC",), usage=True),
    Case("render-out-is-a-file", ("render", "{scenes}/orifl190_calib.toml", "--out",
                                  "{tmp}/afile", *RENDER_SAFE), ("--out", "afile"),
         files=(("afile", "not a folder\n"),)),
    Case("render-out-holds-foreign-files", ("render", "{scenes}/orifl190_calib.toml", "--out",
                                            "{tmp}/mine", *RENDER_SAFE), ("--out", "mine"),
         files=(("mine", DIR), ("mine/notes.txt", "my notes\n"))),
    Case("render-out-holds-another-dataset", ("render", "{scenes}/table3.toml", "--out", "{ds}",
                                              *RENDER_SAFE), ("--out",),
         dataset="calib8", copy=True),
)

# render: executors, sequences, Mitsuba scene files (issue 13)
S = "room_sequence"
TUM_SPEC = """name = "walk"
[camera]
width = 80
height = 60
fu = 108.8
fv = 108.5
u0 = 40.9
v0 = 29.0
xi = 2.916
[scene]
environment = 0.5
[views]
mode = "trajectory"
file = "walk.tum"
"""
add(
    render_flags("workers-with-local", ("--workers", "2", *RENDER_SAFE), "--workers",
                 "--executor ray"),
    render_flags("ray-address-with-local", ("--ray-address", "10.0.0.1:6379", *RENDER_SAFE),
                 "--ray-address", "--executor ray"),
    render_flags("executor-unknown", ("--executor", "dask"), "--executor", usage=True),
    render_flags("workers-text", ("--executor", "ray", "--workers", "two"), "--workers",
                 usage=True),
    render_flags("workers-0", ("--executor", "ray", "--workers", "0", *RENDER_SAFE),
                 "--workers", "[1, 4096]"),
    render_flags("ray-address-no-port", ("--executor", "ray", "--ray-address", "headnode",
                                         *RENDER_SAFE), "--ray-address", "HOST:PORT"),
    render_flags("ray-address-port-0", ("--executor", "ray", "--ray-address", "10.0.0.1:0",
                                        *RENDER_SAFE), "--ray-address", "65535"),
    # nothing listens on port 1 of this machine: refused at once, before the folder exists
    render_flags("ray-address-nobody-there", ("--executor", "ray", "--ray-address",
                                              "127.0.0.1:1", *RENDER_SAFE),
                 "--ray-address 127.0.0.1:1", "no Ray cluster answers"),
    render_spec("rate-0", S, "rate_hz = 30.0", "rate_hz = 0.0", "views.rate_hz"),
    render_spec("rate-string", S, "rate_hz = 30.0", 'rate_hz = "30"', "views.rate_hz"),
    render_spec("rate-missing", S, "rate_hz = 30.0", "", "views.rate_hz", "required"),
    render_spec("waypoint-time-backwards", S, "time = 10.0", "time = 8.0",
                "views.waypoints[8].time", "greater than"),
    render_spec("waypoint-time-negative", S, "time = 0.0", "time = -1.0",
                "views.waypoints[0].time"),
    render_spec("waypoint-unknown-key", S, "time = 1.25", "time = 1.25\nspeed = 2",
                "views.waypoints[1]", "'speed'"),
    render_spec("waypoint-degenerate", S, "target = [1.0, 0.25, -1.5]",
                "target = [0.0, 0.2, -1.7]", "views.waypoints[0]", "define a frame"),
    render_spec("waypoints-and-file", S, "rate_hz = 30.0", 'rate_hz = 30.0\nfile = "x.tum"',
                "views", "exactly one of views.file"),
    render_spec("rate-too-many-frames", S, "rate_hz = 30.0", "rate_hz = 1e6",
                "views.rate_hz", "1000000"),
    render_spec("mitsuba-missing-file", S, "environment = 0.0",
                'environment = 0.0\nmitsuba = "none.xml"', "scene.mitsuba", "none.xml"),
    render_spec("mitsuba-not-a-string", S, "environment = 0.0",
                "environment = 0.0\nmitsuba = 3", "scene.mitsuba", "file name"),
    Case("render-spec-mitsuba-not-xml", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                         *RENDER_SAFE), ("scene.mitsuba", "not an XML file"),
         files=(("spec.toml", Edit(S, "environment = 0.0",
                                   'environment = 0.0\nmitsuba = "scene.xml"')),
                ("scene.xml", "<scene version='3.0.0'>\n"))),
    Case("render-spec-mitsuba-unloadable", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                            *RENDER_SAFE),
         ("scene.mitsuba", "Mitsuba cannot load"),
         files=(("spec.toml", Edit(S, "environment = 0.0",
                                   'environment = 0.0\nmitsuba = "scene.xml"')),
                ("scene.xml", "<scene version='3.0.0'><shape type='nosuchshape'/></scene>"))),
    Case("render-spec-tum-missing", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                     *RENDER_SAFE), ("views.file", "walk.tum"),
         files=(("spec.toml", TUM_SPEC),)),
    Case("render-spec-tum-seven-numbers", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                           *RENDER_SAFE), ("views.file line 2", "8 numbers"),
         files=(("spec.toml", TUM_SPEC), ("walk.tum", "# t x y z qx qy qz qw\n1 0 0 0 0 0 1\n"))),
    Case("render-spec-tum-w-first", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                     *RENDER_SAFE), ("views.file line 1", "quaternion"),
         files=(("spec.toml", TUM_SPEC), ("walk.tum", "1 0 0 0 1 0.5 0.5 0.5\n"))),
    Case("render-spec-tum-binary", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                    *RENDER_SAFE), ("views.file", "NUL byte"),
         files=(("spec.toml", TUM_SPEC), ("walk.tum", bytes(range(256))))),
    Case("render-spec-tum-not-utf8", ("render", "{tmp}/spec.toml", "--out", "{tmp}/out",
                                      *RENDER_SAFE), ("views.file", "UTF-8"),
         files=(("spec.toml", TUM_SPEC), ("walk.tum", bytes(range(1, 256))))),
)

# render: the [imu] table (issue 23; render/spec_imu.py), on room_sequence made a C2 spline
IMU_AT = "[views]\n"


def imu_spec(id_: str, table: str, *expect: str, bspline: bool = True) -> Case:
    """room_sequence with ``table`` as its [imu] (and interpolation = "bspline" unless not)."""
    views = '[views]\ninterpolation = "bspline"\n' if bspline else "[views]\n"
    return render_spec(f"imu-{id_}", S, IMU_AT, f"[imu]\n{table}\n\n{views}", *expect)


add(
    imu_spec("rate-0", "rate_hz = 0.0", "imu.rate_hz", "(0.0, "),
    imu_spec("noise-negative", "accelerometer_noise_density = -2e-3",
             "imu.accelerometer_noise_density"),
    imu_spec("without-bspline", "rate_hz = 200.0", "imu:", 'interpolation = "bspline"',
             bspline=False),
    imu_spec("T-not-rigid", "T_rig_imu = [[2.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], "
             "[0, 0, 0, 1]]", "imu.T_rig_imu", "rigid"),
    imu_spec("unknown-key", "rate = 200.0", "imu", "'rate'"),
)

# render: a camera's lens (issue 24; render/spec_lens.py), on orifl190_calib's [camera]
LENS_AT = "xi = 2.916\n"


def lens_spec(id_: str, table: str, *expect: str) -> Case:
    """orifl190_calib with ``table`` as its [camera.lens]."""
    return render_spec(f"lens-{id_}", C, LENS_AT, f"xi = 2.916\n\n[camera.lens]\n{table}\n",
                       *expect)


add(
    lens_spec("vignetting-unknown", 'vignetting = "cos3"', "camera.lens.vignetting", "cos4"),
    lens_spec("aperture-without-focus", "aperture_radius = 0.002",
              "camera.lens.focus_distance", "required"),
    lens_spec("aperture-negative", "aperture_radius = -0.002\nfocus_distance = 1.0",
              "camera.lens.aperture_radius"),
    lens_spec("psf-negative", "psf_sigma = [-1.0]", "camera.lens.psf_sigma[0]"),
    lens_spec("unknown-key", "aperture = 0.002", "camera.lens", "'aperture'"),
)

# ---------------------------------------------------------------------------------------------
# navigate: broken navigation specs and flags
# ---------------------------------------------------------------------------------------------

def nav_spec(id_: str, scene: str, old: str, new: str, *expect: str,
             extra: tuple[str, ...] = NAV_SAFE) -> Case:
    return Case(f"navigate-spec-{id_}", ("navigate", "{tmp}/nav.toml", "--out", "{tmp}/nav",
                                         *extra), expect,
                files=(("nav.toml", Edit(scene, old, new)),))


add(
    nav_spec("camera-height-zero", N, "camera_height = 0.40", "camera_height = 0.0",
             "robot.camera_height"),
    nav_spec("camera-height-string", N, "camera_height = 0.40", 'camera_height = "0.40"',
             "robot.camera_height"),
    nav_spec("camera-height-nan", N, "camera_height = 0.40", "camera_height = nan",
             "robot.camera_height"),
    nav_spec("robot-missing", N, "\n[robot]\ncamera_height = 0.40", "\n", "robot"),
    nav_spec("robot-unknown-key", N, "\n[robot]\n", "\n[robot]\nwheels = 4\n", "robot",
             "wheels"),
    nav_spec("keys-one", N, "keys = 4", "keys = 1", "route.keys", extra=()),
    nav_spec("keys-too-many", N, "keys = 4", "keys = 100", "route.keys", extra=()),
    nav_spec("keys-bool", N, "keys = 4", "keys = true", "route.keys", extra=()),
    nav_spec("segments-empty", N, "segments = [[1.2, 0.0], [1.6, -30.0], [0.6, 0.0]]",
             "segments = []", "route.segments"),
    nav_spec("segment-one-value", N, "segments = [[1.2, 0.0], [1.6, -30.0], [0.6, 0.0]]",
             "segments = [[1.2], [1.6, -30.0], [0.6, 0.0]]", "route.segments[0]"),
    nav_spec("segment-negative", N, "segments = [[1.2, 0.0], [1.6, -30.0], [0.6, 0.0]]",
             "segments = [[-1.2, 0.0], [1.6, -30.0], [0.6, 0.0]]", "route.segments[0]"),
    nav_spec("key-spacing-zero", N, "key_spacing = 1.0", "key_spacing = 0.0",
             "route.key_spacing"),
    nav_spec("teach-step-inf", N, "teach_step = 0.25", "teach_step = inf", "route.teach_step"),
    nav_spec("start-two-values", N, "start = [0.0, 0.0, 0.0]", "start = [0.0, 0.0]",
             "route.start"),
    nav_spec("speed-zero", N, "speed = 0.1", "speed = 0.0", "navigation.speed"),
    nav_spec("dt-minus-inf", N, "dt = 0.2", "dt = -inf", "navigation.dt"),
    nav_spec("step-resolution-tiny", N, "step_resolution = [320, 240]",
             "step_resolution = [4, 4]", "navigation.step_resolution"),
    nav_spec("step-resolution-one", N, "step_resolution = [320, 240]",
             "step_resolution = [320]", "navigation.step_resolution"),
    nav_spec("min-points-3", N, "min_points = 12", "min_points = 3", "navigation.min_points"),
    nav_spec("step-spp-zero", W, "step_spp = 12", "step_spp = 0", "navigation.step_spp"),
    nav_spec("step-spp-bool", W, "step_spp = 12", "step_spp = true", "navigation.step_spp"),
    nav_spec("navigation-unknown-key", N, "\n[navigation]\n", "\n[navigation]\nturbo = true\n",
             "navigation", "turbo"),
    nav_spec("views-given", N, "\n[robot]\n", '\n[views]\nmode = "list"\n\n[robot]\n', "views"),
    nav_spec("camera-fu-string", W, "fu = 1741.20", 'fu = "1741.2"', "camera.fu"),
    nav_spec("camera-degenerate", N, "\nxi = 2.916", "\nxi = 1e6", "camera:"),
    nav_spec("spec-variant-mono", N, "max_depth = 3", 'max_depth = 3\nvariant = "scalar_mono"',
             "render.variant"),
    Case("navigate-dataset-spec", ("navigate", "{scenes}/orifl190_calib.toml", "--out",
                                   "{tmp}/nav"), ("views",)),
    Case("navigate-empty-file", ("navigate", "{tmp}/nav.toml", "--out", "{tmp}/nav"),
         ("robot",), files=(("nav.toml", ""),)),
    Case("navigate-binary-file", ("navigate", "{tmp}/nav.toml", "--out", "{tmp}/nav"),
         ("nav.toml", "not a text file"), files=(("nav.toml", b"\x00\xff\xfe" * 50),)),
    Case("navigate-not-toml", ("navigate", "{tmp}/nav.toml", "--out", "{tmp}/nav"),
         ("nav.toml", "TOML"), files=(("nav.toml", "[robot\n"),)),
    Case("navigate-directory", ("navigate", "{tmp}/specs", "--out", "{tmp}/nav"),
         ("specs",), files=(("specs", DIR),)),
    Case("navigate-missing-file", ("navigate", "{tmp}/none.toml", "--out", "{tmp}/nav"),
         ("none.toml",)),
)


def nav_flags(id_: str, flags: tuple[str, ...], *expect: str, usage: bool = False,
              gpu_absent: bool = False) -> Case:
    return Case(f"navigate-{id_}", ("navigate", "{scenes}/navigation.toml", "--out",
                                    "{tmp}/nav", *flags), expect, usage=usage,
                gpu_absent=gpu_absent)


add(
    nav_flags("keys-1", ("--keys", "1"), "--keys"),
    nav_flags("keys-0", ("--keys", "0"), "--keys"),
    nav_flags("keys-1000", ("--keys", "1000"), "--keys"),
    nav_flags("keys-text", ("--keys", "two"), "--keys", usage=True),
    nav_flags("variant-mono", ("--variant", "llvm_ad_mono"), "--variant"),
    nav_flags("variant-cuda-without-gpu", ("--variant", "cuda_ad_rgb", *NAV_SAFE),
              "cuda_ad_rgb", gpu_absent=True),
    nav_flags("tracker-unknown", ("--tracker", "magic"), "--tracker", usage=True),
    nav_flags("calibration-unknown-word", ("--calibration", "opencv"), "--calibration"),
    Case("navigate-missing-out", ("navigate", "{scenes}/navigation.toml"), ("--out",),
         usage=True),
    Case("navigate-out-is-a-file", ("navigate", "{scenes}/navigation.toml", "--out",
                                    "{tmp}/afile", *NAV_SAFE), ("--out", "afile"),
         files=(("afile", "x\n"),)),
)

# ---------------------------------------------------------------------------------------------
# validate / motion: bad flags
# ---------------------------------------------------------------------------------------------


def validate_flags(id_: str, flags: tuple[str, ...], *expect: str, usage: bool = False
                   ) -> Case:
    return Case(f"validate-{id_}", ("validate", "{ds}", "--out", "{tmp}/report", *flags),
                expect, dataset="calib8", usage=usage)


ONE = ("--calibrator", "omnisynth")
add(
    validate_flags("noise-negative", ("--noise", "-1", *ONE), "--noise"),
    validate_flags("noise-nan", ("--noise", "nan", *ONE), "--noise"),
    validate_flags("noise-inf", ("--noise", "inf", *ONE), "--noise"),
    validate_flags("noise-text", ("--noise", "lots", *ONE), "--noise", usage=True),
    validate_flags("xi-tol-0", ("--xi-tol", "0", "--expect-xi", "2.9", *ONE), "--xi-tol"),
    validate_flags("xi-tol-negative", ("--xi-tol", "-0.1", *ONE), "--xi-tol"),
    validate_flags("xi-tol-inf", ("--xi-tol", "inf", *ONE), "--xi-tol"),
    validate_flags("expect-xi-negative", ("--expect-xi", "-1", *ONE), "--expect-xi"),
    validate_flags("expect-xi-nan", ("--expect-xi", "nan", *ONE), "--expect-xi"),
    validate_flags("loss-scale-0", ("--loss-scale", "0", *ONE), "--loss-scale"),
    validate_flags("loss-scale-nan", ("--loss-scale", "nan", *ONE), "--loss-scale"),
    validate_flags("seed-negative", ("--seed", "-1", "--noise", "0.1", *ONE), "--seed"),
    validate_flags("seed-float", ("--seed", "1.5", *ONE), "--seed", usage=True),
    validate_flags("check-unknown", ("--check", "unknown", "--expect-xi", "2.9"), "--check"),
    validate_flags("check-not-run", ("--check", "opencv-omnidir", "--expect-xi", "2.9", *ONE),
                   "--check"),
    validate_flags("calibrator-unknown", ("--calibrator", "kalibr"), "--calibrator",
                   usage=True),
    validate_flags("photometric-start-unknown", ("--photometric-start", "opencv-omnidir",
                                                 "--calibrator", "omnisynth-photometric"),
                   "--photometric-start", usage=True),
    validate_flags("photometric-blur-0", ("--photometric-blur", "0",
                                          "--calibrator", "omnisynth-photometric"),
                   "--photometric-blur"),
    validate_flags("photometric-blur-nan", ("--photometric-blur", "nan",
                                            "--calibrator", "omnisynth-photometric"),
                   "--photometric-blur"),
    validate_flags("photometric-blur-huge", ("--photometric-blur", "1e9",
                                             "--calibrator", "omnisynth-photometric"),
                   "--photometric-blur"),
    validate_flags("photometric-step-0", ("--photometric-step", "0",
                                          "--calibrator", "omnisynth-photometric"),
                   "--photometric-step"),
    validate_flags("photometric-step-float", ("--photometric-step", "1.5",
                                              "--calibrator", "omnisynth-photometric"),
                   "--photometric-step", usage=True),
    validate_flags("detector-unknown", ("--detector", "magic", *ONE), "--detector",
                   usage=True),
    validate_flags("loss-unknown", ("--loss", "l3", *ONE), "--loss", usage=True),
    validate_flags("unknown-flag", ("--bogus", *ONE), "--bogus", usage=True),
    Case("validate-missing-dataset", ("validate",), ("DATASET",), usage=True),
    Case("validate-out-is-a-file", ("validate", "{ds}", "--out", "{tmp}/afile", *ONE),
         ("--out", "afile"), files=(("afile", "x\n"),), dataset="calib8"),
    Case("motion-calibration-unknown-word", ("motion", "{ds}", "--out", "{tmp}/motion",
                                             "--calibration", "kalibr"), ("--calibration",),
         dataset="table3"),
    Case("motion-detector-unknown", ("motion", "{ds}", "--out", "{tmp}/motion",
                                     "--detector", "magic"), ("--detector",),
         dataset="table3", usage=True),
    Case("motion-dataset-without-motions", ("motion", "{ds}", "--out", "{tmp}/motion"),
         ("dataset.json", "motions"), dataset="calib8"),
    Case("motion-out-is-a-file", ("motion", "{ds}", "--out", "{tmp}/afile"),
         ("--out", "afile"), files=(("afile", "x\n"),), dataset="table3"),
    Case("motion-unknown-flag", ("motion", "{ds}", "--bogus"), ("--bogus",), dataset="table3",
         copy=True, usage=True),
    Case("motion-missing-dataset", ("motion",), ("DATASET",), usage=True),
)

# ---------------------------------------------------------------------------------------------
# fit: bad flags
# ---------------------------------------------------------------------------------------------


def fit_flags(id_: str, flags: tuple[str, ...], *expect: str, usage: bool = False,
              files: tuple[tuple[str, object], ...] = (), dataset: str | None = None) -> Case:
    return Case(f"fit-{id_}", ("fit", "--out", "{tmp}/fit", *flags), expect, usage=usage,
                files=files, dataset=dataset)


add(
    fit_flags("max-rp-inf", ("--max-rp", "inf"), "--max-rp"),
    fit_flags("max-rp-nan", ("--max-rp", "nan"), "--max-rp"),
    fit_flags("max-rp-0", ("--max-rp", "0"), "--max-rp"),
    fit_flags("max-rp-negative", ("--max-rp", "-1"), "--max-rp"),
    fit_flags("max-rp-above-100", ("--max-rp", "101"), "--max-rp"),
    fit_flags("max-rp-overflow", ("--max-rp", "1e309"), "--max-rp"),
    fit_flags("max-rp-text", ("--max-rp", "big"), "--max-rp", usage=True),
    fit_flags("resolution-0x10", ("--resolution", "0x10"), "--resolution"),
    fit_flags("resolution-abc", ("--resolution", "abc"), "--resolution", usage=True),
    fit_flags("resolution-not-the-datasets", ("--camera", "{ds}", "--resolution", "320x240"),
              "--resolution", "640x480", dataset="calib8"),
    fit_flags("camera-without-size", ("--camera", "{tmp}/cam.json"), "--resolution",
              files=(("cam.json", json.dumps({"fu": 870.6, "fv": 868.34, "u0": 327.37,
                                              "v0": 231.87, "xi": 2.916})),)),
    fit_flags("camera-empty-folder", ("--camera", "{tmp}/nothing"), "dataset.json",
              files=(("nothing", DIR),)),
    Case("fit-out-is-a-file", ("fit", "--out", "{tmp}/afile"), ("--out", "afile"),
         files=(("afile", "x\n"),)),
    fit_flags("unknown-flag", ("--bogus",), "--bogus", usage=True),
)

# ---------------------------------------------------------------------------------------------
# calibration files: validate --result, motion --calibration, navigate --calibration,
# fit --camera
# ---------------------------------------------------------------------------------------------

K_ROWS = [[870.6, 0.0, 327.37], [0.0, 868.34, 231.87], [0.0, 0.0, 1.0]]


def opencv_yaml(width: object = 640, height: object = 480, K: str | None = None,
                D: str | None = "[ 0., 0., 0., 0. ]", xi: str | None = "2.916") -> str:
    lines = ["%YAML:1.0", "---"]
    if width is not None:
        lines.append(f"image_width: {width}")
    if height is not None:
        lines.append(f"image_height: {height}")
    k = K or "[ 870.6, 0., 327.37, 0., 868.34, 231.87, 0., 0., 1. ]"
    if K != "":
        rows, cols = (2, 2) if k.count(",") == 3 else (3, 3)
        lines += ["K: !!opencv-matrix", f"   rows: {rows}", f"   cols: {cols}", "   dt: d",
                  f"   data: {k}"]
    if D is not None:
        lines += ["D: !!opencv-matrix", "   rows: 1", "   cols: 4", "   dt: d", f"   data: {D}"]
    if xi is not None:
        lines.append(f"xi: {xi}")
    return "\n".join(lines) + "\n"


def kalibr_yaml(model: str = "omni", intrinsics: str = "[2.916, 870.6, 868.34, 327.37, 231.87]",
                resolution: str = "[640, 480]") -> str:
    return (f"cam0:\n  camera_model: {model}\n  intrinsics: {intrinsics}\n"
            f"  distortion_model: radtan\n  distortion_coeffs: [0.0, 0.0, 0.0, 0.0]\n"
            f"  resolution: {resolution}\n")


def camera_json(**changes: object) -> str:
    record: dict[str, object] = {"width": 640, "height": 480, "K": K_ROWS,
                                 "D": [0.0, 0.0, 0.0, 0.0], "xi": 2.916}
    record.update(changes)
    return json.dumps({"camera": {k: v for k, v in record.items() if v is not None}})


def parameters_json(**changes: object) -> str:
    record: dict[str, object] = {"width": 640, "height": 480, "fu": 870.6, "fv": 868.34,
                                 "u0": 327.37, "v0": 231.87, "xi": 2.916}
    record.update(changes)
    return json.dumps(record)


# (id, file name, content (None: no file; DIR: a folder), extra substrings, size mismatch)
CALIBRATION_FILES: list[tuple[str, str, object, tuple[str, ...], bool]] = [
    ("json-list", "cal.json", "[1, 2, 3]\n", (), False),
    ("yaml-scalar", "cal.yaml", "42\n", (), False),
    ("yaml-list", "cal.yaml", "- 1\n- 2\n", (), False),
    ("opencv-missing-K", "cal.yaml", opencv_yaml(K=""), ("K",), False),
    ("opencv-K-2x2", "cal.yaml", opencv_yaml(K="[ 870.6, 0., 0., 868.34 ]"), ("K",), False),
    ("opencv-xi-inf", "cal.yaml", opencv_yaml(xi=".inf"), ("xi",), False),
    ("opencv-xi-string", "cal.yaml", opencv_yaml(xi='"2.916"'), ("xi",), False),
    ("opencv-truncated", "cal.yaml", opencv_yaml()[:120], (), False),
    ("opencv-wrong-size", "cal.yaml", opencv_yaml(width=320, height=240), ("320x240",), True),
    ("json-xi-string", "cal.json", camera_json(xi="2.916"), ("xi",), False),
    ("json-xi-bool", "cal.json", camera_json(xi=True), ("xi",), False),
    ("json-K-nan", "cal.json", camera_json(K=[[float("nan"), 0, 0], [0, 1, 0], [0, 0, 1]]),
     ("K",), False),
    ("json-D-three", "cal.json", camera_json(D=[0.0, 0.0, 0.0]), ("D",), False),
    ("json-missing-xi", "cal.json", camera_json(xi=None), ("xi",), False),
    ("json-wrong-size", "cal.json", camera_json(width=1280, height=960), ("1280x960",), True),
    ("json-fu-string", "cal.json", parameters_json(fu="870.6"), ("fu",), False),
    ("json-fu-negative", "cal.json", parameters_json(fu=-870.6), ("fu",), False),
    ("json-fu-huge-integer", "cal.json", parameters_json(fu=10**400), ("fu",), False),
    ("json-unknown-key", "cal.json", parameters_json(zoom=2.0), ("zoom",), False),
    ("json-invalid", "cal.json", '{"camera": {"K": [', (), False),
    ("json-nested-deeply", "cal.json", "[" * 100000, (), False),
    ("kalibr-pinhole", "cal.yaml", kalibr_yaml(model="pinhole"), ("camera_model",), False),
    ("kalibr-intrinsics-4", "cal.yaml", kalibr_yaml(intrinsics="[2.916, 870.6, 868.34, 327.37]"),
     ("intrinsics",), False),
    ("kalibr-xi-string", "cal.yaml",
     kalibr_yaml(intrinsics='["2.916", 870.6, 868.34, 327.37, 231.87]'), ("intrinsics",), False),
    ("kalibr-wrong-size", "cal.yaml", kalibr_yaml(resolution="[1280, 960]"), ("1280x960",), True),
    ("yaml-invalid", "cal.yaml", "cam0: [1, 2\n", (), False),
    ("empty", "cal.yaml", "", (), False),
    ("whitespace", "cal.json", "  \n\n", (), False),
    ("binary", "cal.yaml", bytes(range(256)), (), False),
    ("not-utf8", "cal.yaml", b"cam0:\n  camera_model: omni\xe9\xff\n", (), False),
    ("directory", "cal.yaml", DIR, (), False),
    ("missing-file", "none.yaml", None, (), False),
]


def calibration_cases() -> list[Case]:
    out = []
    for id_, name, content, extra, sized in CALIBRATION_FILES:
        files = () if content is None else ((name, content),)
        path = "{tmp}/" + name
        size_names = ("640x480",) if sized else ()
        out += [
            Case(f"validate-result-{id_}", ("validate", "{ds}", "--result", path, "--out",
                                            "{tmp}/report"),
                 ("--result", name, *extra, *size_names), files=files, dataset="calib8"),
            Case(f"motion-calibration-{id_}", ("motion", "{ds}", "--calibration", path,
                                               "--out", "{tmp}/motion"),
                 ("--calibration", name, *extra, *size_names), files=files, dataset="table3"),
            Case(f"navigate-calibration-{id_}", ("navigate", "{scenes}/navigation.toml",
                                                 "--out", "{tmp}/nav", "--calibration", path,
                                                 *NAV_SAFE),
                 ("--calibration", name, *extra, *size_names), files=files),
            # fit takes a camera of any size; a stated size must match --resolution
            Case(f"fit-camera-{id_}", ("fit", "--out", "{tmp}/fit", "--camera", path,
                                       *(("--resolution", "640x480") if sized else ())),
                 (("--resolution",) if sized else () if content is DIR else ("--camera",))
                 + (name, *extra, *size_names),
                 files=files),
        ]
    return out


add(*calibration_cases())

# the default output folder beside the dataset: the dataset is a copy, nothing may appear in it
add(
    Case("validate-result-bad-default-out", ("validate", "{ds}", "--result", "{tmp}/cal.json"),
         ("--result", "cal.json", "xi"), files=(("cal.json", camera_json(xi="2.9")),),
         dataset="calib8", copy=True),
    Case("motion-calibration-bad-default-out", ("motion", "{ds}", "--calibration",
                                                "{tmp}/cal.json"),
         ("--calibration", "cal.json", "xi"), files=(("cal.json", camera_json(xi="2.9")),),
         dataset="table3", copy=True),
    Case("validate-noise-negative-default-out", ("validate", "{ds}", "--noise", "-0.5"),
         ("--noise",), dataset="calib8", copy=True),
)

# ---------------------------------------------------------------------------------------------
# calibrate (real photographs) and twin
# ---------------------------------------------------------------------------------------------


def _png(width: int, height: int, value: int = 128) -> bytes:
    import cv2
    import numpy as np

    return cv2.imencode(".png", np.full((height, width), value, np.uint8))[1].tobytes()


def _jpeg(width: int, height: int) -> bytes:
    import cv2
    import numpy as np

    return cv2.imencode(".jpg", np.full((height, width), 90, np.uint8))[1].tobytes()


KALIBR_BOARD = ("target_type: 'checkerboard'\ntargetCols: 4\ntargetRows: 6\n"
                "rowSpacingMeters: 0.03\ncolSpacingMeters: 0.03\n")
CALIBRATE = ("calibrate", "{tmp}/imgs", "--target", "{tmp}/target.yaml", "--out", "{tmp}/cal")
TARGET = (("target.yaml", KALIBR_BOARD),)
add(
    Case("calibrate-empty-folder", CALIBRATE, ("imgs", "no PNG or JPEG"),
         files=(("imgs", DIR), *TARGET)),
    Case("calibrate-no-such-images", CALIBRATE, ("imgs", "no such file"), files=TARGET),
    Case("calibrate-no-board", CALIBRATE, ("imgs", "no usable board", "2 images"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)), ("imgs/b.png", _png(64, 48, 30)),
                *TARGET)),
    Case("calibrate-mixed-sizes", CALIBRATE, ("mixed sizes", "64x48", "80x60", "b.png"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)), ("imgs/c.png", _png(64, 48)),
                ("imgs/b.png", _png(80, 60)), *TARGET)),
    Case("calibrate-only-a-truncated-jpeg", CALIBRATE, ("a.jpg", "truncated JPEG"),
         files=(("imgs", DIR), ("imgs/a.jpg", _jpeg(64, 48)[:-200]), *TARGET)),
    Case("calibrate-not-an-image", CALIBRATE, ("a.png", "not a readable"),
         files=(("imgs", DIR), ("imgs/a.png", b"no image here"), *TARGET)),
    Case("calibrate-target-wrong-field", CALIBRATE, ("target.yaml", "targetCols"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                ("target.yaml", KALIBR_BOARD.replace("targetCols: 4", "targetCols: four")))),
    Case("calibrate-target-missing-field", CALIBRATE, ("target.yaml", "rowSpacingMeters",
                                                       "missing"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                ("target.yaml", KALIBR_BOARD.replace("rowSpacingMeters: 0.03\n", "")))),
    Case("calibrate-target-unknown-field", CALIBRATE, ("target.yaml", "tagSize", "unknown"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                ("target.yaml", KALIBR_BOARD + "tagSize: 0.03\n"))),
    Case("calibrate-target-circlegrid", CALIBRATE, ("target.yaml", "target_type",
                                                    "checkerboard, aprilgrid"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                ("target.yaml", "target_type: 'circlegrid'\n"))),
    Case("calibrate-target-toml-bad", CALIBRATE[:3] + ("{tmp}/t.toml",) + CALIBRATE[4:],
         ("t.toml", "square_size"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                ("t.toml", "type = 'checkerboard'\ninner_corners = [4, 6]\n"
                           "square_size = -1.0\n"))),
    Case("calibrate-target-missing", CALIBRATE, ("target.yaml", "cannot be read"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)))),
    Case("calibrate-out-exists", CALIBRATE, ("--out", "not empty", "--overwrite"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)), ("cal/report.md", "earlier\n"),
                *TARGET)),
    Case("calibrate-photometric-refused", (*CALIBRATE, "--calibrator", "omnisynth-photometric"),
         ("--calibrator",), files=(("imgs", DIR), *TARGET), usage=True),
    Case("calibrate-detector-unknown", (*CALIBRATE, "--detector", "magic"),
         ("--detector", "classic, sb"), files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                                               *TARGET)),
    Case("calibrate-mask-missing", (*CALIBRATE, "--mask", "{tmp}/nomask.png"),
         ("--mask", "nomask.png"), files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                                          *TARGET)),
    Case("calibrate-out-holds-the-target", (*CALIBRATE[:5], "{tmp}", "--overwrite"),
         ("--out", "holds an input", "a.png"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)), *TARGET)),
    Case("calibrate-out-inside-the-images", (*CALIBRATE[:5], "{tmp}/imgs/report"),
         ("--out", "inside the images folder"),
         files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)), *TARGET)),
    Case("calibrate-out-a-file", (*CALIBRATE[:5], "{tmp}/target.yaml", "--overwrite"),
         ("--out", "not a folder"), files=(("imgs", DIR), ("imgs/a.png", _png(64, 48)),
                                           *TARGET)),
    Case("twin-out-is-the-calibration", ("twin", "{tmp}/cal", "--out", "{tmp}/cal"),
         ("--out", "the calibration folder"),
         files=(("cal", DIR), ("cal/session.json", '{"images": {}}'))),
    Case("twin-session-without-hashes", ("twin", "{tmp}/cal", "--out", "{tmp}/twin"),
         ("session.json", "image_sha256"),
         files=(("cal", DIR), ("cal/session.json", json.dumps({"settings": {
             "images": ["{tmp}/a.png"], "target": "t.yaml", "calibrators": ["omnisynth"],
             "formats": ["json"], "detector": "classic", "mask": "auto", "reference": None,
             "loss": "linear", "loss_scale": 1.0}, "target": {"id": "board", "type":
             "checkerboard", "inner_corners": [4, 6], "square_size": 0.03, "border": 0.03}}
             )))),
    Case("twin-no-session", ("twin", "{tmp}/cal", "--out", "{tmp}/twin"),
         ("cal", "session.json"), files=(("cal", DIR),)),
    Case("twin-spp-zero", ("twin", "{tmp}/cal", "--out", "{tmp}/twin", "--spp", "0"),
         ("--spp",), files=(("cal", DIR),)),
)

# ---------------------------------------------------------------------------------------------
# bad datasets: validate, motion, verify (and fit --camera DATASET)
# ---------------------------------------------------------------------------------------------

BAD_DATASETS: list[tuple[str, tuple[tuple[str, object], ...], str, tuple[str, ...]]] = [
    ("missing-folder", (), "{tmp}/nowhere", ("nowhere",)),
    ("a-file-not-a-folder", (("afile", "x\n"),), "{tmp}/afile", ("afile",)),
    ("no-dataset-json", (("ds", DIR),), "{tmp}/ds", ("dataset.json",)),
    ("unfinished-render", (("ds", DIR), ("ds/frames", DIR)), "{tmp}/ds", ("dataset.json",)),
    ("dataset-json-not-json", (("ds", DIR), ("ds/dataset.json", "{not json")), "{tmp}/ds",
     ("dataset.json",)),
    ("dataset-json-list", (("ds", DIR), ("ds/dataset.json", "[1, 2]\n")), "{tmp}/ds",
     ("dataset.json",)),
    ("dataset-json-empty-object", (("ds", DIR), ("ds/dataset.json", "{}\n")), "{tmp}/ds",
     ("dataset.json",)),
    ("dataset-json-binary", (("ds", DIR), ("ds/dataset.json", bytes(range(256)))), "{tmp}/ds",
     ("dataset.json",)),
    ("dataset-json-is-a-folder", (("ds", DIR), ("ds/dataset.json", DIR)), "{tmp}/ds",
     ("dataset.json",)),
]


def dataset_cases() -> list[Case]:
    out = []
    for id_, files, path, expect in BAD_DATASETS:
        out += [Case(f"validate-dataset-{id_}", ("validate", path, *ONE), expect, files=files),
                Case(f"motion-dataset-{id_}", ("motion", path), expect, files=files)]
        if id_ in ("missing-folder", "a-file-not-a-folder"):  # a folder that is not a dataset
            out.append(Case(f"verify-dataset-{id_}", ("verify", path), expect, files=files))
            # is a failed check (exit 1), not bad input: test_verify_fails_a_broken_folder
        if id_ not in ("missing-folder", "a-file-not-a-folder"):  # those are calibration files
            out.append(Case(f"fit-camera-dataset-{id_}", ("fit", "--out", "{tmp}/fit",
                                                          "--camera", path), expect,
                            files=files))
    return out


add(*dataset_cases())
add(Case("verify-missing-dataset", ("verify",), ("DATASET",), usage=True))

# ---------------------------------------------------------------------------------------------
# outputs never touch inputs (issue 26): an --out that is, lies inside or holds what the
# command reads is refused before any work, --overwrite or not; a report folder that is not
# empty needs --overwrite (a dataset copied into {tmp}/ds: the snapshot sees any change)
# ---------------------------------------------------------------------------------------------

SAME = Edit("table3", "[", "[")  # a shipped spec, unchanged, at a path of the case's choosing
NAV_SAME = Edit("navigation", "[", "[")
add(
    Case("export-out-is-the-dataset", ("export", "{ds}", "--format", "euroc", "--out", "{ds}",
                                       "--overwrite"), ("--out", "is DATASET"),
         dataset="calib8", copy=True),
    Case("export-mrcal-out-is-the-images", ("export", "{ds}", "--format", "mrcal", "--out",
                                            "{ds}/images", "--overwrite"),
         ("--out", "inside DATASET"), dataset="calib8", copy=True),
    Case("export-out-inside-the-dataset", ("export", "{ds}", "--format", "euroc", "--out",
                                           "{ds}/euroc"), ("--out", "inside DATASET"),
         dataset="calib8", copy=True),
    Case("export-out-holds-the-dataset", ("export", "{ds}", "--format", "kalibr", "--out",
                                          "{tmp}", "--overwrite"), ("--out", "holds DATASET"),
         dataset="calib8", copy=True),
    Case("export-out-not-empty", ("export", "{ds}", "--format", "kalibr", "--out",
                                  "{tmp}/export"),
         ("--out", "not empty", "--overwrite"), files=(("export/mine.txt", "mine\n"),),
         dataset="calib8"),
    Case("validate-out-is-the-dataset", ("validate", "{ds}", "--out", "{ds}", "--calibrator",
                                         "omnisynth"), ("--out", "is DATASET"),
         dataset="calib8", copy=True),
    Case("validate-out-inside-the-dataset", ("validate", "{ds}", "--out", "{ds}/report",
                                             "--calibrator", "omnisynth"),
         ("--out", "inside DATASET"), dataset="calib8", copy=True),
    Case("validate-out-holds-a-result", ("validate", "{ds}", "--result", "{tmp}/rep/cal.json",
                                         "--out", "{tmp}/rep", "--overwrite"),
         ("--out", "holds --result", "cal.json"), files=(("rep/cal.json", "{}"),),
         dataset="calib8"),
    Case("validate-out-not-empty", ("validate", "{ds}", "--out", "{tmp}/report",
                                    "--calibrator", "omnisynth"),
         ("--out", "not empty", "--overwrite"), files=(("report/report.md", "earlier\n"),),
         dataset="calib8"),
    Case("motion-out-is-the-dataset", ("motion", "{ds}", "--out", "{ds}"),
         ("--out", "is DATASET"), dataset="table3", copy=True),
    Case("motion-out-not-empty", ("motion", "{ds}", "--out", "{tmp}/motion"),
         ("--out", "not empty", "--overwrite"), files=(("motion/motion.md", "earlier\n"),),
         dataset="table3"),
    Case("fit-out-inside-the-camera-dataset", ("fit", "--camera", "{ds}", "--out", "{ds}/fit"),
         ("--out", "inside --camera"), dataset="calib8", copy=True),
    Case("fit-out-not-empty", ("fit", "--out", "{tmp}/fit"), ("--out", "not empty",
                                                            "--overwrite"),
         files=(("fit/fit.md", "earlier\n"),)),
    Case("render-out-holds-the-spec", ("render", "{tmp}/out/spec.toml", "--out", "{tmp}/out",
                                       *RENDER_SAFE), ("--out", "holds SPEC", "spec.toml"),
         files=(("out/spec.toml", SAME),)),
    Case("render-out-holds-the-spec-overwrite", ("render", "{tmp}/spec.toml", "--out", "{tmp}",
                                                 "--overwrite", *RENDER_SAFE),
         ("--out", "holds SPEC"), files=(("spec.toml", SAME),)),
    Case("navigate-out-holds-the-spec", ("navigate", "{tmp}/out/nav.toml", "--out", "{tmp}/out",
                                         *NAV_SAFE), ("--out", "holds SPEC", "nav.toml"),
         files=(("out/nav.toml", NAV_SAME),)),
    Case("view-out-holds-the-dataset", ("view", "{ds}", "--out", "{tmp}", "--overwrite"),
         ("--out", "DATASET"), dataset="calib8", copy=True),
    Case("pack-out-is-the-dataset-json", ("pack", "{ds}", "--out", "{ds}/dataset.json.tar",
                                          "--overwrite"), ("--out", "inside DATASET"),
         dataset="calib8", copy=True),
)


# ---------------------------------------------------------------------------------------------
# export and camera: bad flags and files (refused before any output is written)
# ---------------------------------------------------------------------------------------------

EXPORT_OUT = ("--out", "{tmp}/export")
CAMERA_JSON = '{"camera": {"fu": 800.0}}'


def opencv_matrix(name: str, rows: int, cols: int, data: list[float]) -> str:
    """One FileStorage YAML matrix, as cv2.FileStorage writes it."""
    return (f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
            f"   data: [ {', '.join(map(repr, data))} ]\n")


STEREO_K = [286.2, 0.0, 421.6, 0.0, 285.9, 402.3, 0.0, 0.0, 1.0]
STEREO_D = [-0.0089, 0.0461, -0.0433, 0.0081]
STEREO = ("%YAML:1.0\n---\nimage_width: 848\nimage_height: 800\n"
          + opencv_matrix("K1", 3, 3, STEREO_K) + opencv_matrix("D1", 1, 4, STEREO_D)
          + opencv_matrix("K2", 3, 3, STEREO_K) + opencv_matrix("D2", 1, 4, STEREO_D))
SPLINED_MODEL = repr({"lensmodel": "LENSMODEL_SPLINED_STEREOGRAPHIC_order=4_Nx=8_Ny=6_"
                                    "fov_x_deg=200", "intrinsics": [200.0] * 100,
                      "extrinsics": [0.0] * 6, "imagersize": [640, 480]})
add(
    Case("export-missing-out", ("export", "{ds}", "--format", "euroc"), ("--out",),
         dataset="calib8", usage=True),
    Case("export-unknown-format", ("export", "{ds}", "--format", "nope", *EXPORT_OUT),
         ("--format", "nope"), dataset="calib8", usage=True),
    Case("export-missing-dataset", ("export", "{tmp}/nope", "--format", "euroc", *EXPORT_OUT),
         ("nope", "dataset.json")),
    Case("export-rate-negative", ("export", "{ds}", "--format", "euroc", *EXPORT_OUT, "--rate",
                                  "-5"), ("--rate",), dataset="calib8"),
    Case("export-start-ns-negative", ("export", "{ds}", "--format", "euroc", *EXPORT_OUT,
                                      "--start-ns", "-1"), ("--start-ns",), dataset="calib8"),
    Case("camera-no-action", ("camera",), ("show", "convert"), usage=True),
    Case("camera-show-missing-file", ("camera", "show", "{tmp}/nope.yaml"), ("nope.yaml",)),
    Case("camera-show-file-without-size", ("camera", "show", "{tmp}/cam.json"),
         ("cam.json", "--size"), files=(("cam.json", CAMERA_JSON),)),
    Case("camera-show-size-zero", ("camera", "show", "{tmp}/cam.json", "--size", "0x480"),
         ("--size",), files=(("cam.json", CAMERA_JSON),)),
    Case("camera-convert-unknown-format", ("camera", "convert", "{tmp}/cam.json", "--to", "nope",
                                           "--out", "{tmp}/out.yaml"), ("--to", "nope"),
         files=(("cam.json", CAMERA_JSON),), usage=True),
    Case("camera-convert-unknown-model", ("camera", "convert", "{tmp}/cam.json", "--to",
                                          "kalibr", "--out", "{tmp}/out.yaml", "--model",
                                          "nope"), ("--model", "nope"),
         files=(("cam.json", CAMERA_JSON),), usage=True),
    # an OpenCV stereo pair: its cameras by name or number; its keys named when wrong
    Case("camera-show-stereo-without-camera", ("camera", "show", "{tmp}/stereo.yaml"),
         ("holds 2 cameras (left (or 1), right (or 2))", "--camera NAME"),
         files=(("stereo.yaml", STEREO),)),
    Case("camera-show-stereo-unknown-camera", ("camera", "show", "{tmp}/stereo.yaml",
                                               "--camera", "3"),
         ("--camera 3: no such camera", "left (or 1), right (or 2)"),
         files=(("stereo.yaml", STEREO),)),
    Case("camera-show-stereo-missing-D2", ("camera", "show", "{tmp}/stereo.yaml", "--camera",
                                           "1"), ("D2: missing", "K1, D1, K2, D2"),
         files=(("stereo.yaml", STEREO.split("D2:")[0]),)),
    Case("camera-show-stereo-R-without-T", ("camera", "show", "{tmp}/stereo.yaml", "--camera",
                                            "1"), ("T: missing (R is given",),
         files=(("stereo.yaml", STEREO + opencv_matrix("R", 3, 3, [1.0, 0.0, 0.0, 0.0, 1.0,
                                                                   0.0, 0.0, 0.0, 1.0])),)),
    Case("camera-show-stereo-R-not-a-rotation", ("camera", "show", "{tmp}/stereo.yaml",
                                                 "--camera", "left"), ("R: not a rotation",),
         files=(("stereo.yaml", STEREO + opencv_matrix("R", 3, 3, [2.0] * 9)
                 + opencv_matrix("T", 3, 1, [-0.064, 0.0, 0.0])),)),
    Case("camera-convert-stereo-unknown-camera", ("camera", "convert", "{tmp}/stereo.yaml",
                                                  "--to", "opencv", "--out", "{tmp}/out.yaml",
                                                  "--camera", "4"),
         ("--camera 4: no such camera", "left (or 1)"), files=(("stereo.yaml", STEREO),)),
    # mrcal's splined model: a configuration mrcal would abort on is refused by name
    Case("camera-show-splined-order-4", ("camera", "show", "{tmp}/splined.cameramodel"),
         ("lensmodel: order=4", "order 2 or 3"),
         files=(("splined.cameramodel", SPLINED_MODEL),)),
    Case("camera-show-json-unknown-model", ("camera", "show", "{tmp}/cam.json"),
         ("model: expected one of", "pinhole_radtan8 or mrcal"),
         files=(("cam.json", '{"model": "fisheye", "width": 640, "height": 480}'),)),
)

# ---------------------------------------------------------------------------------------------
# view: the dataset, the site folder, the report folder (refused before any file is written)
# ---------------------------------------------------------------------------------------------

VIEW_OUT = ("--out", "{tmp}/site")
REP = ("--report", "{tmp}/rep")


def view_report(name: str = "orifl190_calib", views: int = 8) -> str:
    return json.dumps({"dataset": {"name": name, "views": views},
                       "observations": {"source": "classic"}, "detection": {},
                       "calibrations": {}})


add(
    Case("view-missing-out", ("view", "{ds}"), ("--out",), dataset="calib8", usage=True),
    Case("view-unknown-flag", ("view", "{ds}", *VIEW_OUT, "--format", "html"), ("--format",),
         dataset="calib8", usage=True),
    Case("view-missing-dataset", ("view", "{tmp}/nope", *VIEW_OUT), ("nope", "dataset.json")),
    Case("view-dataset-json-empty-object", ("view", "{tmp}/ds", *VIEW_OUT), ("dataset.json",),
         files=(("ds", DIR), ("ds/dataset.json", "{}\n"))),
    Case("view-out-not-empty", ("view", "{ds}", *VIEW_OUT), ("--out", "not empty",
                                                              "--overwrite"),
         files=(("site/mine.txt", "mine\n"),), dataset="calib8"),
    Case("view-out-is-a-file", ("view", "{ds}", *VIEW_OUT, "--overwrite"),
         ("--out", "not a folder"), files=(("site", "x\n"),), dataset="calib8"),
    Case("view-out-is-the-dataset", ("view", "{ds}", "--out", "{ds}", "--overwrite"),
         ("--out", "DATASET"), dataset="calib8"),
    Case("view-out-inside-the-dataset", ("view", "{ds}", "--out", "{ds}/site"),
         ("--out", "inside DATASET"), dataset="calib8"),
    Case("view-out-is-the-report", ("view", "{ds}", "--out", "{tmp}/rep", "--overwrite", *REP),
         ("--out", "--report"), files=(("rep/report.json", view_report()),), dataset="calib8"),
    Case("view-report-missing", ("view", "{ds}", *VIEW_OUT, *REP), ("--report", "rep"),
         dataset="calib8"),
    Case("view-report-without-report-json", ("view", "{ds}", *VIEW_OUT, *REP),
         ("--report", "report.json"), files=(("rep", DIR),), dataset="calib8"),
    Case("view-report-not-json", ("view", "{ds}", *VIEW_OUT, *REP), ("--report", "report.json"),
         files=(("rep/report.json", "{x"),), dataset="calib8"),
    Case("view-report-not-a-report", ("view", "{ds}", *VIEW_OUT, *REP),
         ("--report", "report.json"), files=(("rep/report.json", "[1]"),), dataset="calib8"),
    Case("view-report-of-another-dataset", ("view", "{ds}", *VIEW_OUT, *REP),
         ("--report", "another"), files=(("rep/report.json", view_report("another")),),
         dataset="calib8"),
)

# ---------------------------------------------------------------------------------------------
# pack: the dataset, the archive's name, its flags (refused before any file is written)
# ---------------------------------------------------------------------------------------------

PACK_OUT = ("--out", "{tmp}/ds.tar")
add(
    Case("pack-missing-dataset", ("pack", *PACK_OUT), ("DATASET",), usage=True),
    Case("pack-missing-out", ("pack", "{ds}"), ("--out",), dataset="calib8", usage=True),
    Case("pack-no-such-folder", ("pack", "{tmp}/nope", *PACK_OUT), ("DATASET", "nope",
                                                                     "no such folder")),
    Case("pack-dataset-is-a-file", ("pack", "{tmp}/afile", *PACK_OUT), ("afile", "not a folder"),
         files=(("afile", "x\n"),)),
    Case("pack-unfinished-render", ("pack", "{tmp}/ds", *PACK_OUT), ("ds", "dataset.json"),
         files=(("ds", DIR), ("ds/frames", DIR))),
    Case("pack-broken-dataset", ("pack", "{tmp}/ds", *PACK_OUT),
         ("DATASET", "failed verification", "dataset.json"),
         files=(("ds", DIR), ("ds/dataset.json", "{}\n"))),
    Case("pack-out-exists", ("pack", "{ds}", *PACK_OUT), ("--out", "ds.tar", "exists",
                                                          "--overwrite"),
         files=(("ds.tar", "an older pack\n"),), dataset="calib8"),
    Case("pack-out-is-a-folder", ("pack", "{ds}", "--out", "{tmp}/x.tar", "--overwrite"),
         ("--out", "x.tar", "is a folder"), files=(("x.tar", DIR),), dataset="calib8"),
    Case("pack-out-inside-the-dataset", ("pack", "{ds}", "--out", "{ds}/ds.tar"),
         ("--out", "inside DATASET"), dataset="calib8", copy=True),
    Case("pack-out-unknown-ending", ("pack", "{ds}", "--out", "{tmp}/ds.zip"),
         ("--out", "ds.zip", ".tar.xz"), dataset="calib8"),
    Case("pack-out-folder-missing", ("pack", "{ds}", "--out", "{tmp}/nowhere/ds.tar"),
         ("--out", "nowhere", "does not exist"), dataset="calib8"),
    Case("pack-compress-unknown", ("pack", "{ds}", *PACK_OUT, "--compress", "bz2"),
         ("--compress", "bz2"), dataset="calib8", usage=True),
    Case("pack-compress-not-the-endings", ("pack", "{ds}", *PACK_OUT, "--compress", "xz"),
         ("--compress xz", ".tar"), dataset="calib8"),
    Case("pack-without-unknown", ("pack", "{ds}", *PACK_OUT, "--without", "png"),
         ("--without", "png"), dataset="calib8", usage=True),
)

# ---------------------------------------------------------------------------------------------
# benchmark: broken suites and flags (refused before any folder is made or frame rendered)
# ---------------------------------------------------------------------------------------------

Q = "benchmark/quick"
BENCH_OUT = ("--out", "{tmp}/out")


def suite_case(id_: str, old: str, new: str, *expect: str) -> Case:
    return Case(f"benchmark-suite-{id_}", ("benchmark", "{tmp}/suite.toml", *BENCH_OUT), expect,
                files=(("suite.toml", Edit(Q, old, new)),))


add(
    suite_case("seeds-empty", "seeds = [7]", "seeds = []", "suite.seeds"),
    suite_case("seeds-negative", "seeds = [7]", "seeds = [-1]", "suite.seeds[0]"),
    suite_case("seeds-twice", "seeds = [7]", "seeds = [7, 7]", "suite.seeds", "differ"),
    suite_case("calibrator-unknown", "seeds = [7]", 'seeds = [7]\ncalibrators = ["nope"]',
               "suite.calibrators", "nope"),
    suite_case("detector-unknown", 'detector = "classic"', 'detector = "sift"',
               "suite.detector", "classic"),
    suite_case("base-views-2", "views = 8", "views = 2", "suite.base.views", "[3, 1000]"),
    suite_case("base-lens-unknown", 'lens = "orifl190"', 'lens = "nope"', "suite.base.lens",
               "nope"),
    suite_case("off-axis-zero", "off_axis_deg = 80.0", "off_axis_deg = 0.0",
               "suite.base.off_axis_deg"),
    suite_case("noise-string", "noise = true", 'noise = "yes"', "suite.base.noise"),
    suite_case("scenario-unknown-key", 'lens = "fisheye220"\n', 'lens = "fisheye220"\nfocal = 3\n',
               "suite.scenarios[1]", "focal"),
    suite_case("scenario-same-name", 'name = "lens-fisheye220"', 'name = "base"',
               "suite.scenarios", "base"),
    suite_case("scenario-name-slash", 'name = "base"', 'name = "a/b"', "suite.scenarios[0].name"),
    suite_case("lens-fu-negative", "fu = 435.30", "fu = -1.0", "suite.scenarios[0]",
               "camera.fu"),
    suite_case("lens-no-camera", "camera = { width = 320, height = 240, fu = 435.30",
               "kamera = { width = 320, height = 240, fu = 435.30", "suite.lenses.orifl190",
               "kamera"),
    suite_case("distance-reversed", "distance = [0.18, 0.35]", "distance = [0.35, 0.18]",
               "suite.targets.checkerboard.distance[1]"),
    suite_case("target-with-id", 'target = { type = "checkerboard"',
               'target = { id = "b", type = "checkerboard"', "suite.targets.checkerboard.target"),
    suite_case("dataset-spp-zero", "spp = 4", "spp = 0", "render.spp"),
    suite_case("dataset-views-count", "views = { tilt_deg", "views = { count = 3, tilt_deg",
               "suite.dataset.views", "count"),
    suite_case("noise-in-response", 'response = { exposure = 1.0, curve = "srgb" }',
               'response = { exposure = 1.0, curve = "srgb", noise = { full_well = 1.0 } }',
               "suite.dataset.response.noise"),
    suite_case("quick-scenario-unknown", "[base]", '[quick]\nscenarios = ["nope"]\n\n[base]',
               "suite.quick.scenarios", "nope"),
    suite_case("realism-scenario-unknown", "[base]",
               '[realism]\nscenario = "nope"\naxes = { jpeg = [{ strength = "q50", image = '
               '{ jpeg_quality = 50 } }] }\n\n[base]', "suite.realism.scenario", "nope"),
    suite_case("realism-jpeg-quality-zero", "[base]",
               '[realism]\naxes = { jpeg = [{ strength = "q0", image = { jpeg_quality = 0 } }] }'
               '\n\n[base]', "suite.realism.axes.jpeg[0].image.jpeg_quality", "[1, 100]"),
    suite_case("realism-strength-unknown-key", "[base]",
               '[realism]\naxes = { bayer = [{ strength = "x", sensor = { bayer = 1 } }] }\n\n'
               '[base]', "suite.realism.axes.bayer[0]", "sensor"),
    suite_case("realism-spp-without-reference", "[base]",
               '[realism]\naxes = { defocus = [{ strength = "R10", render = { spp = 64 }, '
               'camera = { lens = { aperture_radius = 0.01, focus_distance = 0.25 } } }] }'
               '\n\n[base]', "suite.realism.axes.defocus[0] (R10): renders at 64 spp",
               "render = { spp = 64 }"),
    Case("benchmark-suite-not-toml", ("benchmark", "{tmp}/suite.toml", *BENCH_OUT),
         ("suite", "not valid TOML"), files=(("suite.toml", "[[[ not toml\n"),)),
    Case("benchmark-suite-binary", ("benchmark", "{tmp}/suite.toml", *BENCH_OUT),
         ("suite", "not a text file"), files=(("suite.toml", bytes(range(256))),)),
    Case("benchmark-suite-missing", ("benchmark", "{tmp}/none.toml", *BENCH_OUT),
         ("suite", "none.toml")),
    Case("benchmark-result-no-equals", ("benchmark", "{scenes}/benchmark/quick.toml",
                                        *BENCH_OUT, "--result", "kalibr"),
         ("--result", "NAME=DIR")),
    Case("benchmark-result-not-a-folder", ("benchmark", "{scenes}/benchmark/quick.toml",
                                           *BENCH_OUT, "--result", "kalibr={tmp}/nowhere"),
         ("--result", "not a folder")),
    Case("benchmark-result-name-of-a-calibrator", (
        "benchmark", "{scenes}/benchmark/quick.toml", *BENCH_OUT, "--result",
        "mrcal-splined={tmp}/r"), ("--result", "already a row"), files=(("r", DIR),)),
    Case("benchmark-workers-zero", ("benchmark", "{scenes}/benchmark/quick.toml", *BENCH_OUT,
                                    "--executor", "ray", "--workers", "0"), ("--workers",)),
    Case("benchmark-missing-out", ("benchmark", "{scenes}/benchmark/quick.toml"), ("--out",),
         usage=True),
)

# ---------------------------------------------------------------------------------------------
# the test
# ---------------------------------------------------------------------------------------------


def snapshot(root: Path) -> dict[str, tuple[str, int, int]]:
    """Every entry under ``root`` (and ``root`` itself): kind, size, mtime_ns."""
    if not root.exists():
        return {}
    entries = {}
    for path in [root, *root.rglob("*")]:
        st = path.lstat()
        kind = "dir" if path.is_dir() and not path.is_symlink() else "file"
        entries[str(path.relative_to(root))] = (kind, st.st_size if kind == "file" else 0,
                                                st.st_mtime_ns)
    return entries


def _write(root: Path, files: tuple[tuple[str, object], ...]) -> None:
    for name, content in files:
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if content is DIR:
            path.mkdir(exist_ok=True)
        elif isinstance(content, Edit):
            path.write_text(content.text())
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(str(content))


@pytest.fixture(autouse=True)
def _keep_mitsuba_variant():
    """A case may make the renderer set a variant; the session's other tests need theirs."""
    mi = sys.modules.get("mitsuba")
    before = mi.variant() if mi is not None else None
    yield
    mi = sys.modules.get("mitsuba")
    if before is not None and mi is not None and mi.variant() != before:
        mi.set_variant(before)



CHILD_MEMORY = 4 * 2**30
CHILD_TIMEOUT_S = 60


def _run_forked(argv: list[str]) -> tuple[int | None, str, str]:
    """main(argv) in a forked child whose address space is what it uses plus CHILD_MEMORY:
    (exit status, stdout, stderr); status None, and the traceback's last line or the signal
    in stderr, when it raised or died."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(r)
        faulthandler.disable()  # its crash is reported as an outcome, not dumped on stderr
        try:
            out, err = io.StringIO(), io.StringIO()
            try:
                for line in Path("/proc/self/status").read_text().splitlines():
                    if line.startswith("VmSize:"):
                        limit = int(line.split()[1]) * 1024 + CHILD_MEMORY
                        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
                with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                        printed_warnings(err):
                    try:
                        code = main(argv)
                    except SystemExit as exc:
                        code = exc.code if isinstance(exc.code, int) else 1
                result = (code, out.getvalue(), err.getvalue())
            except BaseException as exc:
                last = traceback.format_exception_only(type(exc), exc)[-1].strip()
                result = (None, out.getvalue(), err.getvalue() + f"raised: {last}")
            payload = pickle.dumps(result)
        except BaseException as exc:
            payload = pickle.dumps((None, "", f"child failed: {exc!r}"))
        with os.fdopen(w, "wb") as pipe:
            pipe.write(payload)
        os._exit(0)
    os.close(w)
    chunks = []
    with os.fdopen(r, "rb") as pipe:
        while True:
            ready, _, _ = select.select([pipe], [], [], CHILD_TIMEOUT_S)
            if not ready:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return None, "", f"killed after {CHILD_TIMEOUT_S} s"
            chunk = pipe.read1(1 << 16)
            if not chunk:
                break
            chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        return None, "", f"crashed: {signal.Signals(os.WTERMSIG(status)).name}"
    return pickle.loads(b"".join(chunks))


def _run(argv: list[str], usage: bool) -> int:
    if usage:
        with pytest.raises(SystemExit) as exc, printed_warnings():
            main(argv)
        code = exc.value.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    try:
        with printed_warnings():
            return main(argv)
    except SystemExit as exc:  # not expected here: reported as the status it carries
        return exc.code if isinstance(exc.code, int) else 1
    except BaseException as exc:  # a traceback: report its last line
        last = traceback.format_exception_only(type(exc), exc)[-1].strip()
        pytest.fail(f"{' '.join(argv)}\nraised instead of exit 2: {last}")


@pytest.mark.parametrize("case", [c.param() for c in CASES])
def test_bad_input_is_one_line_exit_2_and_changes_nothing(case, request, tmp_path, capsys,
                                                          monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    _write(work, case.files)
    dataset = None
    if case.dataset is not None:
        source = Path(request.getfixturevalue(f"{case.dataset}_dataset"))
        if case.copy:
            dataset = work / "ds"
            shutil.copytree(source, dataset)
        else:
            dataset = source
            assert "--out" in case.argv or case.usage, "a case on a shared dataset needs --out"
    argv = [a.replace("{tmp}", str(work)).replace("{scenes}", str(SCENES))
            .replace("{ds}", str(dataset)) for a in case.argv]
    outs = [Path(argv[i + 1]) for i, a in enumerate(argv[:-1]) if a == "--out"]
    out_existed = {p: p.exists() for p in outs}
    watched = [work] + ([dataset] if dataset is not None and not case.copy else [])
    before = {str(p): snapshot(p) for p in watched}
    monkeypatch.chdir(work)  # relative defaults (fit's outputs/fit) land in the watched folder
    capsys.readouterr()

    if case.isolate:
        code, out, err = _run_forked(argv)
    else:
        code = _run(argv, case.usage)
        captured = capsys.readouterr()
        err, out = captured.err, captured.out

    after = {str(p): snapshot(p) for p in watched}

    problems = []  # every broken promise of the case, reported together
    if "Traceback" in err + out:
        problems.append("a traceback was printed")
    if code != 2:
        problems.append(f"exit status {code}, expected 2")
    lines = err.split("\n")
    if not (len(lines) == 2 and lines[1] == "" and "\r" not in err and lines[0].strip()):
        problems.append("stderr is not exactly one non-empty line")
    elif not ONE_LINE.match(lines[0]):
        problems.append("stderr does not start with 'omnisynth[ SUB]: error: '")
    for text in case.expect:
        expected = text.replace("{tmp}", str(work))
        if expected not in lines[0]:
            problems.append(f"the first stderr line does not name {expected!r}")
    problems += [f"--out {p} was created" for p, existed in out_existed.items()
                 if not existed and p.exists()]
    for key in before:
        if before[key] != after[key]:
            changed = sorted(set(before[key].items()) ^ set(after[key].items()))
            problems.append(f"{key} changed: {changed[:6]}")
    assert not problems, "; ".join(problems) + (
        f"\n  command: omnisynth {' '.join(argv)}\n  exit: {code}\n  stderr: {err!r}")


def test_the_table_is_large_and_covers_every_command():
    """Every subcommand the command line has (``SUBCOMMANDS``, read, not listed here) has
    cases in the table, and the table names no command that does not exist."""
    from omnisynth.commands import SUBCOMMANDS

    commands = {c.argv[0] for c in CASES}
    assert commands == set(SUBCOMMANDS), (f"without cases: {set(SUBCOMMANDS) - commands}; "
                                          f"unknown: {commands - set(SUBCOMMANDS)}")
    assert len(CASES) >= 100
    assert len({c.id for c in CASES}) == len(CASES), "case ids must be unique"



def test_an_opencv_matrix_without_cols_is_one_line_from_the_shell(tmp_path):
    """A calibration file whose ``K`` matrix lacks ``cols``: OpenCV corrupts the heap while
    reading it, and the command then often aborts after its error line (SIGABRT, exit 134,
    "corrupted size vs. prev_size" on stderr). Run from the shell (a fresh process each time,
    never in this test process), eight times (about 4 in 10 abort): each must be exit 2 with
    one line naming the flag and the matrix."""
    path = tmp_path / "cal.yaml"
    path.write_text("%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 3\n   dt: d\n"
                    "   data: [ 870.6, 0., 327.37, 0., 868.34, 231.87, 0., 0., 1. ]\n"
                    "D: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n"
                    "   data: [ 0., 0., 0., 0. ]\nxi: 2.916\n")
    runs = [subprocess.run([sys.executable, "-m", "omnisynth", "fit", "--camera", str(path),
                            "--out", str(tmp_path / "fit")], capture_output=True, text=True,
                           timeout=120) for _ in range(8)]
    shown = "".join(f"\n  exit {p.returncode}: {p.stderr!r}" for p in runs)
    for p in runs:
        assert p.returncode == 2 and p.stderr.count("\n") == 1, shown
        assert ONE_LINE.match(p.stderr) and "--camera" in p.stderr, shown
        assert re.search(r"\bK\b", p.stderr), "the message must name the matrix K" + shown
    assert not (tmp_path / "fit").exists(), shown


BROKEN_FOLDERS = [d for d in BAD_DATASETS if d[0] not in ("missing-folder", "a-file-not-a-folder")]


@pytest.mark.parametrize("broken", BROKEN_FOLDERS, ids=[d[0] for d in BROKEN_FOLDERS])
def test_verify_fails_a_broken_folder_with_problem_lines(tmp_path, capsys, broken):
    """verify's contract for a folder that is not a sound dataset: exit 1 (the check failed),
    one problem line per problem on stdout naming the file, a summary, no traceback."""
    id_, files, path, expect = broken
    work = tmp_path / "work"
    work.mkdir()
    for name, content in files:
        target = work / name
        if content is DIR:
            target.mkdir(parents=True, exist_ok=True)
        else:
            target.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, bytes):
                target.write_bytes(content)
            else:
                target.write_text(content)
    before = sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in work.rglob("*"))
    code = main(["verify", path.replace("{tmp}", str(work))])
    out, err = capsys.readouterr()
    assert code == 1
    lines = out.strip().splitlines()
    assert len(lines) >= 2 and lines[-1].endswith(")") and "problem" in lines[-1]
    assert all(text in " ".join(lines[:-1]) for text in expect), lines
    assert "Traceback" not in out + err
    after = sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in work.rglob("*"))
    assert before == after
