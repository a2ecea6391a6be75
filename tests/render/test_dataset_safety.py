"""A dataset is never mixed, overwritten without consent, left half-written or lost.

Faults are injected through the ``OMNISYNTH_FAULT`` hook (omnisynth/core/faults.py) in a child
process, so a "kill" is ``os._exit`` at an exact write or rename, not a timing guess; every
case ends with ``omnisynth verify`` passing and, where a reference exists, the same files as an
uninterrupted render (renders are deterministic: same spec and seed, same bytes).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from omnisynth.commands import main
from tests.conftest import SCENES

SMALL = ["--resolution", "80x60", "--spp", "1"]
"""Two frames of scenes/table3.toml at 80x60 and 1 spp: about a second a run, 14 writes."""


def render_args(out: Path, *extra: str) -> list[str]:
    return ["render", str(SCENES / "table3.toml"), "--out", str(out), *SMALL, "--frames", "2",
            *extra]


def run_cli(args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "omnisynth", *args], capture_output=True,
                          text=True, env={**os.environ, **(env or {})}, timeout=300)


def problems(root: Path) -> list[str]:
    from omnisynth.validate.dataset.verify import verify_dataset

    return verify_dataset(root)


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


def listed_files(root: Path) -> dict[str, str]:
    return json.loads((root / "dataset.json").read_text())["files"]


def error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted render of the small case, in a child process as the faults are."""
    out = tmp_path_factory.mktemp("reference") / "ds"
    done = run_cli(render_args(out))
    assert done.returncode == 0, done.stderr
    return out


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> list[str]:
    """The writes and renames of one small render, as the fault hook counts them."""
    root = tmp_path_factory.mktemp("count")
    log = root / "log.txt"
    done = run_cli(render_args(root / "ds"), env={"OMNISYNTH_FAULT_LOG": str(log)})
    assert done.returncode == 0, done.stderr
    return log.read_text().splitlines()


def test_the_small_render_has_a_write_and_a_rename_per_file(checkpoints):
    # 2 frames x (EXR, PNG, sidecar) + the card (README.md, contact_sheet.png) + dataset.json,
    # each a temporary write and a rename
    assert len(checkpoints) == 18
    assert sum(" rename " in c for c in checkpoints) == 9
    assert [c.split()[-1] for c in checkpoints[-6:] if " rename " in c] == [
        "README.md", "contact_sheet.png", "dataset.json"]


@pytest.mark.slow
def test_a_kill_at_any_write_or_rename_resumes_to_the_same_verified_dataset(
        tmp_path, reference, checkpoints):
    for n in range(1, len(checkpoints) + 1):
        out = tmp_path / f"kill{n}"
        killed = run_cli(render_args(out), env={"OMNISYNTH_FAULT": f"kill:{n}"})
        assert killed.returncode == 137, (n, killed.stderr)
        assert not (out / "dataset.json").exists(), n  # only a finished run has one
        resumed = run_cli(render_args(out))
        assert resumed.returncode == 0, (n, resumed.stderr)
        assert problems(out) == [], n
        assert listed_files(out) == listed_files(reference), n
        leftovers = [p.name for p in out.rglob(".*") if p.name != ".omnisynth-lock"]
        assert leftovers == [], (n, leftovers)


def test_temporary_files_a_kill_leaves_are_removed_on_the_next_start(tmp_path, checkpoints):
    out = tmp_path / "ds"
    rename = next(k for k, c in enumerate(checkpoints, start=1) if " rename " in c)
    killed = run_cli(render_args(out), env={"OMNISYNTH_FAULT": f"kill:{rename}"})
    assert killed.returncode == 137
    assert list((out / "exr").glob(".*.tmp.exr")), "the kill should leave the temporary EXR"
    assert run_cli(render_args(out)).returncode == 0
    assert not [p for p in out.rglob(".*") if p.name != ".omnisynth-lock"]
    assert problems(out) == []


def test_a_killed_no_op_rerun_keeps_the_finished_dataset(tmp_path, reference):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    before = (out / "dataset.json").read_bytes()
    # every frame is complete and the card unchanged: the rerun's first write is the new
    # dataset.json
    killed = run_cli(render_args(out), env={"OMNISYNTH_FAULT": "kill:1"})
    assert killed.returncode == 137
    assert (out / "dataset.json").read_bytes() == before
    assert problems(out) == []


def test_disk_full_is_one_line_with_the_space_needed_and_keeps_finished_frames(
        tmp_path, reference):
    out = tmp_path / "ds"
    full = run_cli(render_args(out), env={"OMNISYNTH_FAULT": "enospc:7"})  # frame 1's EXR
    err = full.stderr.strip().splitlines()
    assert full.returncode == 2
    assert err[-1].startswith("omnisynth: error: --out") and "disk full" in err[-1], err
    assert "MiB" in err[-1] and "Traceback" not in full.stderr
    assert (out / "frames" / "0000.json").is_file()  # frame 0 was finished and is kept
    assert run_cli(render_args(out)).returncode == 0
    assert listed_files(out) == listed_files(reference)


def test_a_second_writer_is_refused_at_once_naming_the_process(tmp_path, capsys):
    out = tmp_path / "ds"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from omnisynth.core import locking; "
         f"locking.acquire({str(out)!r}); locking.record_writer({str(out)!r}); "
         "print('held', flush=True); time.sleep(60)"], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = snapshot(out)
        started = time.perf_counter()
        assert main(render_args(out)) == 2
        assert time.perf_counter() - started < 30  # refused before rendering, not after
        line = error_line(capsys)
        assert f"{out} is being written by process {holder.pid}" in line
        assert snapshot(out) == before
    finally:
        holder.kill()
        holder.wait()


def test_two_writers_started_together_leave_one_verified_unmixed_dataset(tmp_path):
    out = tmp_path / "ds"
    writers = [subprocess.Popen([sys.executable, "-m", "omnisynth",
                                 *render_args(out)[:-4], "--spp", str(spp), "--frames", "2"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
               for spp in (1, 2)]
    results = [(w.wait(timeout=300), w.stderr.read()) for w in writers]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 2], results
    winner = next(k for k, (code, _) in enumerate(results) if code == 0)
    loser_line = results[1 - winner][1].strip().splitlines()[-1]
    # refused by the lock while the winner wrote (by "another process" in the moment between
    # its taking the lock and recording its pid, once it knows the folder is its to write),
    # or by the winner's finished dataset after
    assert (f"{out} is being written by " in loser_line
            or "holds a finished dataset of a different spec" in loser_line), loser_line
    assert problems(out) == []
    assert json.loads((out / "dataset.json").read_text())["render"]["spp"] == winner + 1


def test_other_settings_are_refused_and_overwrite_leaves_no_stale_frame(tmp_path, capsys):
    out = tmp_path / "ds"
    args = ["render", str(SCENES / "table3.toml"), "--out", str(out), *SMALL]
    assert main(args) == 0
    capsys.readouterr()
    assert len(list((out / "images").iterdir())) == 4
    before = snapshot(out)
    other = [*args[:-2], "--spp", "2", "--frames", "2"]
    assert main(other) == 2
    assert "different spec or settings" in error_line(capsys)
    assert snapshot(out) == before
    assert main([*other, "--overwrite"]) == 0
    names = sorted(p.name for sub in ("images", "exr", "frames") for p in (out / sub).iterdir())
    assert names == ["0000.exr", "0000.json", "0000.png", "0001.exr", "0001.json", "0001.png"]
    assert problems(out) == []


def test_a_finished_dataset_without_its_frames_folder_is_not_replaced(tmp_path, capsys,
                                                                       reference):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(reference, out)
    shutil.rmtree(out / "frames")
    before = snapshot(out)
    assert main(render_args(out, "--seed", "5")) == 2
    assert "finished dataset of a different spec" in error_line(capsys)
    assert snapshot(out) == before


@pytest.mark.parametrize("content", ["notes.txt", "dataset.json", "images/photo.jpg",
                                     "README.md", "contact_sheet.png"])
def test_a_folder_with_files_that_are_not_ours_is_refused(tmp_path, capsys, content):
    """Also the user's own README.md or contact_sheet.png: the writer replaces only a card
    it wrote itself (render/dataset_card.py: is_card_file)."""
    out = tmp_path / "ds"
    (out / content).parent.mkdir(parents=True, exist_ok=True)
    (out / content).write_text('{"intrinsics": [1, 2, 3]}' if content.endswith("json") else "x")
    before = snapshot(out)
    assert main(render_args(out)) == 2
    line = error_line(capsys)
    assert str(out) in line and "--overwrite" in line
    assert snapshot(out) == before
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == sorted(
        {content, *[str(q) for q in Path(content).parents if str(q) != "."]})


def test_ctrl_c_while_rendering_exits_130_in_one_line_and_the_rerun_completes(tmp_path):
    out = tmp_path / "ds"
    child = subprocess.Popen([sys.executable, "-m", "omnisynth", "render",
                              str(SCENES / "orifl190_calib.toml"), "--out", str(out),
                              "--resolution", "320x240", "--spp", "4", "--frames", "12"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    seen = b""
    while b" 2/12 " not in seen:  # interrupt once frames are being rendered
        chunk = child.stderr.read1(256)
        assert chunk, seen.decode(errors="replace")
        seen += chunk
    child.send_signal(signal.SIGINT)
    rest = child.stderr.read()
    code = child.wait(timeout=120)
    err = (seen + rest).decode(errors="replace")
    assert code == 130, err
    assert "Traceback" not in err and "GIL" not in err
    assert err.strip().splitlines()[-1].startswith("omnisynth: interrupted"), err
    assert not (out / "dataset.json").exists()
    kept = len(list((out / "frames").glob("*.json")))
    assert 2 <= kept < 12
    finish = run_cli(["render", str(SCENES / "orifl190_calib.toml"), "--out", str(out),
                      "--resolution", "320x240", "--spp", "4", "--frames", "12"])
    assert finish.returncode == 0, finish.stderr
    assert problems(out) == []


def test_the_run_key_covers_the_navigation_route_and_camera_height(tmp_path):
    from omnisynth.navigation import load_navigation_spec
    from omnisynth.render.dataset_format import run_key

    text = (SCENES / "navigation.toml").read_text()
    assert "camera_height" in text
    base = load_navigation_spec(SCENES / "navigation.toml")
    lines = text.splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("camera_height"))
    lines[k] = f"camera_height = {base.camera_height + 0.1}"
    (tmp_path / "higher.toml").write_text("\n".join(lines) + "\n")
    higher = load_navigation_spec(tmp_path / "higher.toml")
    versions = {"omnisynth": "test"}
    assert run_key(base.dataset, versions) != run_key(higher.dataset, versions)
    assert run_key(base.dataset, versions) == run_key(
        load_navigation_spec(SCENES / "navigation.toml").dataset, versions)


def test_a_memory_of_another_route_is_refused(tmp_path, capsys):
    """The writer's refusal of frames of another key, on a memory folder (frames/ sidecars)."""
    from omnisynth.navigation import load_navigation_spec
    from omnisynth.navigation.views import teach

    spec = load_navigation_spec(SCENES / "navigation.toml")
    memory = tmp_path / "memory"
    (memory / "frames").mkdir(parents=True)
    (memory / "frames" / "0000.json").write_text(json.dumps({"run_key": "another route"}))
    from omnisynth.render.dataset_format import DatasetError

    with pytest.raises(DatasetError, match="different spec or settings"):
        teach(spec, memory)


def test_strings_and_booleans_are_not_numbers(tmp_path, capsys):
    text = (SCENES / "table3.toml").read_text()
    for bad, field in (('"870.6"', "camera.fu"), ("true", "camera.fu")):
        spec = tmp_path / "bad.toml"
        spec.write_text(_with_camera_value(text, "fu", bad))
        assert main(["render", str(spec), "--out", str(tmp_path / "out")]) == 2
        line = error_line(capsys)
        assert field in line and "expected a number" in line
        assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("name", "value"), [("fu", "1e-9"), ("xi", "1e6")])
def test_a_camera_that_sees_almost_nothing_is_refused_at_spec_time(tmp_path, capsys, name,
                                                                   value):
    spec = tmp_path / "bad.toml"
    spec.write_text(_with_camera_value((SCENES / "table3.toml").read_text(), name, value))
    assert main(["render", str(spec), "--out", str(tmp_path / "out")]) == 2
    line = error_line(capsys)
    assert "camera:" in line and "valid region" in line
    assert not (tmp_path / "out").exists()


def test_a_resolution_beyond_memory_is_refused_before_allocating(tmp_path, capsys):
    started = time.perf_counter()
    assert main(["render", str(SCENES / "table3.toml"), "--out", str(tmp_path / "out"),
                 "--resolution", "60000x60000"]) == 2
    assert time.perf_counter() - started < 20
    line = error_line(capsys)
    assert "60000x60000" in line and "GiB of memory" in line
    assert not (tmp_path / "out").exists()


def test_mono_variants_are_refused_by_the_spec(tmp_path, capsys):
    assert main(["render", str(SCENES / "table3.toml"), "--out", str(tmp_path / "out"),
                 "--variant", "llvm_ad_mono"]) == 2
    assert "--variant" in error_line(capsys)


def test_corners_are_valid_only_where_their_pixel_lifts_to_them():
    """xi = 0.8 with k1 = -0.35 (a strong barrel term on a wide model): project() accepts
    corners whose pixel the lift, and so the sensor, gives to another ray or to none. The
    truth must drop those and keep only corners whose pixel's ray is their own."""
    import numpy as np

    from omnisynth.core.geometry import rigid, transform_points
    from omnisynth.render.cameras import UnifiedCamera
    from omnisynth.render.scene import target_truth
    from omnisynth.render.spec_types import PlacedTarget
    from omnisynth.render.targets import Checkerboard

    camera = UnifiedCamera(width=640, height=480, fu=300, fv=300, u0=320, v0=240, xi=0.8,
                           k1=-0.35)
    board = Checkerboard(id="big", inner_corners=(41, 41), square_size=0.05, border=0.0)
    # a wall at x = 0.25 m beside the camera, seen from 14 to 166 degrees off the axis
    side = rigid(np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]), [0.25, -1.0, 1.0])
    placed = PlacedTarget(board=board, T_world_target=side)
    truth = target_truth(camera, placed, np.eye(4))
    points = transform_points(side, truth.object_points)
    projected, ok = camera.project(points)
    accepted = ok & camera.in_image(projected)
    assert (accepted & ~truth.corners_valid).sum() > 10  # project() alone would keep these
    rays, lifted = camera.unproject(truth.corners_px[truth.corners_valid])
    assert lifted.all() and truth.corners_valid.sum() > 100
    own = points[truth.corners_valid] / np.linalg.norm(points[truth.corners_valid], axis=1,
                                                       keepdims=True)
    cosines = np.einsum("ij,ij->i", rays, own)
    assert np.degrees(np.arccos(np.clip(cosines, -1, 1))).max() < 1e-2


def _with_camera_value(text: str, name: str, value: str) -> str:
    out, in_camera = [], False
    for line in text.splitlines():
        if line.startswith("["):
            in_camera = line.strip() == "[camera]"
        if in_camera and line.split("=")[0].strip() == name:
            line = f"{name} = {value}"
        out.append(line)
    return "\n".join(out) + "\n"
