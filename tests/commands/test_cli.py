"""Bad input fails with one clear message and a non-zero exit, never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from omnisynth.commands import main
from tests.conftest import ROOT, SCENES

CALIB = (SCENES / "orifl190_calib.toml").read_text()


def _run(tmp_path, capsys, text, out=None):
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    code = main(["render", str(spec), "--out", str(out or tmp_path / "out"), "--frames", "1"])
    return code, capsys.readouterr().err


@pytest.mark.parametrize(("change", "message"), [
    (("fu = 870.60", "fu = -870.60"), "camera.fu: focal length must be > 0 pixels, got -870.6"),
    (("xi = 2.916", "xi = -0.5"), "camera.xi: must be >= 0, got -0.5"),
    (("[camera]", "[camera]\nfocal = 3"), "camera: unknown key(s) 'focal'; allowed:"),
    (("spp = 16", "spp = 16\nsamples = 4"), "render: unknown key(s) 'samples'"),
    (("count = 25", "count = 0"), "views.count: must be an integer in [1,"),
    (("distance = [0.3, 0.75]", "distance = [0.75, 0.3]"), "views.distance: must be [min, max]"),
    (('target = "board"', 'target = "nope"'), "views.target: 'nope' is not a target id"),
    (("square_size = 0.05", "square_size = -0.05"),
     "square_size: must be a number in (0.0, 100.0], got -0.05"),
    (("border = 0.05", "border = 0.0123456789"), "border: 0.0123456789 m is not a multiple"),
])
def test_bad_spec_values(tmp_path, capsys, change, message):
    code, err = _run(tmp_path, capsys, CALIB.replace(*change))
    assert code == 2
    assert err.startswith("omnisynth: error: ") and message in err
    assert "Traceback" not in err


def test_a_board_no_view_sees(tmp_path, capsys):
    text = (SCENES / "room_views.toml").read_text().replace(
        "position = [-0.3, -0.4, 2.99]", "position = [-0.3, -0.4, -2.99]")
    code, err = _run(tmp_path, capsys, text)
    assert code == 2 and "'wall_board': no view sees any of its corners" in err


@pytest.mark.slow
def test_views_that_cannot_be_placed(tmp_path, capsys):
    code, err = _run(tmp_path, capsys, CALIB.replace("distance = [0.3, 0.75]",
                                                     "distance = [0.01, 0.02]"))
    assert code == 2 and "poses see the whole board" in err and "views.distance" in err


def test_unwritable_output_folder(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code, err = _run(tmp_path, capsys, CALIB, out=blocker / "out")
    assert code == 2 and "cannot write there" in err


def test_missing_and_malformed_spec(tmp_path, capsys):
    assert main(["render", str(tmp_path / "none.toml"), "--out", str(tmp_path)]) == 2
    assert "cannot read" in capsys.readouterr().err
    code, err = _run(tmp_path, capsys, "name = [")
    assert code == 2 and "not valid TOML" in err
    image = tmp_path / "image.png"  # a foreign, binary file given as the spec
    image.write_bytes(bytes([0x89, 0x50, 0x4E, 0x47, 0x0D, 0x0A, 0x1A, 0x0A, 0xFF]))
    for command in ("render", "navigate"):
        assert main([command, str(image), "--out", str(tmp_path / "o")]) == 2
        assert "not a text file" in capsys.readouterr().err


def test_errors_reach_the_shell_without_traceback(tmp_path):
    spec = tmp_path / "bad.toml"
    spec.write_text(CALIB.replace("xi = 2.916", "xi = -1.0"))
    proc = subprocess.run([sys.executable, "-m", "omnisynth", "render", str(spec), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "omnisynth: error: camera.xi: must be >= 0, got -1.0"


_IDLE_CPU_AFTER_IMPORTS = """
import os, sys, time
if sys.argv[1] == "cli":
    from omnisynth.cli import quiet_idle_threads
    quiet_idle_threads()
import numpy, cv2  # each left an OpenBLAS thread spinning 60-90 ms of a core
start = time.process_time()
time.sleep(0.3)
print(os.environ.get("OPENBLAS_THREAD_TIMEOUT"), (time.process_time() - start) * 1e3)
"""


def test_the_console_script_keeps_openblas_idle_threads_from_spinning():
    # entry() sets the spin before numpy loads; the process then burns (almost) no CPU while
    # it sleeps. 20 ms is a fifth of one default spin (2^28 cycles, 60-90 ms measured here),
    # far above the ~0.1 ms of a quiet process (without it: 141 ms here).
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    out = subprocess.run([sys.executable, "-c", _IDLE_CPU_AFTER_IMPORTS, "cli"], check=True,
                         capture_output=True, text=True, env=env).stdout.split()
    assert out[0] == "16"
    assert float(out[1]) < 20.0
