"""Executors (render/executors.py): a frame's bytes do not depend on where it was rendered.

The Ray tests share one local cluster of 2 CPUs (module scope) with 2 workers of 1 CPU each:
``write_dataset`` and the command line join it (``ray.is_initialized()``) instead of starting
their own. Renders are deterministic (same spec, seed and software: same bytes), so local and
Ray frames are compared by sha256, exactly.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from omnisynth.commands import main
from omnisynth.render.dataset import write_dataset
from omnisynth.render.dataset_format import EXR_CHANNELS, DatasetError
from omnisynth.render.encode import exr_bytes
from omnisynth.render.executors import ExecutorError, LocalExecutor, RayExecutor, make_executor
from omnisynth.render.overrides import Overrides, apply_overrides
from omnisynth.render.spec import load_spec
from tests.conftest import SCENES

SMALL = ["--resolution", "80x60", "--spp", "1", "--frames", "4"]
"""Four views of the calibration spec at 80x60 and 1 spp: a fraction of a second a frame."""


def small_spec():
    return apply_overrides(load_spec(SCENES / "orifl190_calib.toml"),
                           Overrides(resolution=(80, 60), spp=1))


def frames_and_files(out: Path) -> tuple[list, dict]:
    data = json.loads((out / "dataset.json").read_text())
    return data["frames"], data["files"]


@pytest.fixture(scope="module")
def local_reference(tmp_path_factory, mitsuba_llvm) -> Path:
    out = tmp_path_factory.mktemp("local") / "ds"
    write_dataset(small_spec(), out, frame_limit=4, executor=LocalExecutor())
    return out


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    ray.shutdown()


def test_the_writer_thread_gives_the_bytes_of_the_single_threaded_loop(tmp_path,
                                                                        local_reference):
    write_dataset(small_spec(), tmp_path, frame_limit=4, executor=LocalExecutor(False))
    assert frames_and_files(tmp_path) == frames_and_files(local_reference)


def test_exr_bytes_do_not_depend_on_the_core_count(monkeypatch):
    rng = np.random.default_rng(3)
    layers = {c: rng.normal(size=(64, 48)).astype(np.float32) for c in EXR_CHANNELS}
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    one = exr_bytes(layers)
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    assert exr_bytes(layers) == one


def test_the_exr_helper_thread_gives_the_bytes_of_one_thread():
    from concurrent.futures import ThreadPoolExecutor

    from omnisynth.render.encode import encode_frame

    rng = np.random.default_rng(4)
    layers = {c: rng.random((60, 80)).astype(np.float32) for c in EXR_CHANNELS}
    spec = small_spec()
    alone = encode_frame(spec, 2, layers)
    with ThreadPoolExecutor(1) as helper:
        assert encode_frame(spec, 2, layers, helper) == alone


def test_a_png_error_waits_for_the_exr_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    import tempfile
    from concurrent.futures import ThreadPoolExecutor

    from omnisynth.render import encode

    def broken_png(spec, frame_index, *rest):  # (layers, and what encode adds)
        raise encode.EncodeError(f"frame {frame_index:04d}: PNG encoding failed")

    monkeypatch.setattr(encode, "png_bytes", broken_png)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    layers = {c: np.zeros((60, 80), np.float32) for c in EXR_CHANNELS}
    with ThreadPoolExecutor(1) as helper, pytest.raises(encode.EncodeError, match="0007"):
        encode.encode_frame(small_spec(), 7, layers, helper)
    assert list(tmp_path.iterdir()) == []


def test_a_writer_error_stops_the_render_and_is_raised(tmp_path, mitsuba_llvm, monkeypatch):
    from omnisynth.render import dataset

    calls = []

    def failing(out, frame, files, key, motion=None):
        calls.append(frame.id)
        raise DatasetError(f"frame {frame.id}: cannot be written")

    monkeypatch.setattr(dataset, "store_frame", failing)
    with pytest.raises(DatasetError, match="frame 0000: cannot be written"):
        write_dataset(small_spec(), tmp_path, frame_limit=4)
    assert calls == ["0000"]  # frames after the failure are not written
    assert not (tmp_path / "dataset.json").exists()


@pytest.mark.parametrize(("args", "message"), [
    (("local", "10.0.0.1:6379", None), "--ray-address: only with --executor ray"),
    (("local", None, 2), "--workers: only with --executor ray"),
    (("ray", None, 0), "--workers: must be an integer in [1, 4096], got 0"),
    (("dask", None, None), "--executor: must be one of local, ray, got 'dask'"),
])
def test_executor_flags_are_checked(args, message):
    with pytest.raises(ExecutorError) as err:
        make_executor(*args)
    assert str(err.value) == message


@pytest.mark.slow
def test_ray_with_two_workers_writes_the_local_frames_and_checksums(tmp_path, ray_cluster,
                                                                   local_reference, capsys):
    out = tmp_path / "ds"
    assert main(["render", str(SCENES / "orifl190_calib.toml"), "--out", str(out), *SMALL,
                 "--executor", "ray", "--workers", "2"]) == 0
    assert frames_and_files(out) == frames_and_files(local_reference)
    assert json.loads((out / "dataset.json").read_text())["executor"] == {
        "name": "ray", "address": "local cluster", "workers": 2}
    assert ray_cluster.is_initialized()  # joined, not started and shut down
    from omnisynth.validate.dataset.verify import verify_dataset

    assert verify_dataset(out) == []


def _flaky_worker(marker_dir: Path) -> type:
    """A worker class that fails frame 0001 once (an exception) and dies once at frame 0002
    (os._exit, as a crashed node), remembered by marker files, so retries succeed."""
    from omnisynth.render.executors import _FrameWorker

    class Flaky(_FrameWorker):
        def render(self, frame):
            marker = marker_dir / f"failed-{frame.id}"
            if frame.id in ("0001", "0002") and not marker.exists():
                marker.touch()
                if frame.id == "0002":
                    os._exit(1)
                raise RuntimeError(f"injected failure of frame {frame.id}")
            return super().render(frame)

    return Flaky


@pytest.mark.slow
def test_failed_tasks_and_a_dead_worker_are_retried(tmp_path, ray_cluster, local_reference):
    out = tmp_path / "ds"
    executor = RayExecutor(workers=2, worker_class=_flaky_worker(tmp_path))
    write_dataset(small_spec(), out, frame_limit=4, executor=executor)
    assert sorted(p.name for p in tmp_path.glob("failed-*")) == ["failed-0001", "failed-0002"]
    assert frames_and_files(out) == frames_and_files(local_reference)


@pytest.mark.slow
def test_a_frame_that_keeps_failing_is_reported_by_id_and_the_others_kept(tmp_path,
                                                                         ray_cluster):
    from omnisynth.render.executors import _FrameWorker

    class Broken(_FrameWorker):
        def render(self, frame):
            if frame.id == "0002":
                raise RuntimeError("this frame cannot render")
            return super().render(frame)

    out = tmp_path / "ds"
    with pytest.raises(ExecutorError) as err:
        write_dataset(small_spec(), out, frame_limit=4,
                      executor=RayExecutor(workers=2, retries=1, worker_class=Broken))
    assert "frame(s) 0002 failed 2 time(s)" in str(err.value)
    assert "this frame cannot render" in str(err.value)
    assert sorted(p.name for p in (out / "frames").iterdir()) == [
        "0000.json", "0001.json", "0003.json"]
    assert not (out / "dataset.json").exists()


@pytest.mark.slow
def test_a_killed_ray_driver_resumes(tmp_path, ray_cluster, local_reference):
    """The driver (with its own local cluster, in a child) killed at frame 0001's sidecar
    rename; the rerun keeps frame 0000 and renders the rest."""
    out = tmp_path / "ds"
    args = [sys.executable, "-m", "omnisynth", "render", str(SCENES / "orifl190_calib.toml"),
            "--out", str(out), *SMALL, "--executor", "ray", "--workers", "1"]
    # per frame: EXR write + rename, PNG write + rename, sidecar write + rename: 12 = frame 1's
    # sidecar rename (whichever frame arrives second)
    killed = subprocess.run(args, capture_output=True, text=True, timeout=300,
                            env={**os.environ, "OMNISYNTH_FAULT": "kill:12"})
    assert killed.returncode == 137, killed.stderr
    kept = sorted(p.name for p in (out / "frames").glob("*.json"))
    assert len(kept) == 1
    statuses = []
    write_dataset(small_spec(), out, frame_limit=4, executor=RayExecutor(workers=2),
                  progress=lambda done, total, status: statuses.append(status))
    assert statuses == ["started", "skipped", "rendered", "rendered", "rendered"]
    assert frames_and_files(out) == frames_and_files(local_reference)


def test_the_banded_validity_mask_is_the_whole_grids(monkeypatch):
    from omnisynth.render import dataset_format
    from omnisynth.render.cameras import ORIFL190

    camera = ORIFL190.scaled(203, 151).with_params({"k1": -0.1, "p2": 1e-3, "s": 0.5})
    whole = camera.unproject(camera.pixel_grid())[1]
    monkeypatch.setattr(dataset_format, "VALID_MASK_BLOCK_PX", 203 * 7)  # 7 rows a band, 21 + rest
    banded = dataset_format.valid_mask(camera)
    assert banded.shape == whole.shape and np.array_equal(banded, whole)
    assert 0.3 < whole.mean() < 1.0  # the test sees both sides of the boundary


def test_without_memory_for_three_frames_the_frames_are_written_in_the_rendering_thread(
        tmp_path, mitsuba_llvm, monkeypatch, local_reference):
    from omnisynth.render import executors, preflight

    pixels = 80 * 60  # enough memory for one frame in flight, not for three
    free = preflight.BASE_MEMORY + (preflight.BYTES_PER_PIXEL + 1) * pixels
    assert free < preflight.BASE_MEMORY + preflight.PIPELINE_BYTES_PER_PIXEL * pixels
    monkeypatch.setattr(preflight, "available_memory", lambda: free)

    def no_thread(*args):
        raise AssertionError("the writer thread was started")

    monkeypatch.setattr(executors, "_Writer", no_thread)
    write_dataset(small_spec(), tmp_path, frame_limit=4)
    assert frames_and_files(tmp_path) == frames_and_files(local_reference)


@pytest.fixture
def silent_listener():
    """A port that accepts TCP connections and never says a word (not Ray)."""
    import socket
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    accepted = []

    def accept():
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    yield f"127.0.0.1:{server.getsockname()[1]}"
    server.close()
    for conn in accepted:
        conn.close()


@pytest.mark.slow
def test_a_port_that_is_not_ray_is_refused_in_one_line_within_the_timeout(
        tmp_path, silent_listener, capsys):
    """Before: the TCP check passed and Ray then waited over 200 s."""
    import time

    from omnisynth.render.executors import CONNECT_TIMEOUT_S

    pytest.importorskip("ray")
    out = tmp_path / "ds"
    start = time.monotonic()
    code = main(["render", str(SCENES / "orifl190_calib.toml"), "--out", str(out), *SMALL,
                 "--executor", "ray", "--ray-address", silent_listener])
    took = time.monotonic() - start
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0] == (f"omnisynth: error: --ray-address {silent_listener}: nothing answered "
                      f"as a Ray cluster within {CONNECT_TIMEOUT_S:g} s; start one with 'ray "
                      "start --head' (its address is HOST:6379 by default) or leave the flag "
                      "out for a local one")
    assert took < CONNECT_TIMEOUT_S + 10  # the timeout, plus the spec's own checks
    assert not out.exists()  # nothing created before the check failed


def test_a_refused_port_is_said_at_once():
    import socket

    pytest.importorskip("ray")
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
    with pytest.raises(ExecutorError, match=f"--ray-address 127.0.0.1:{port}: no Ray cluster "
                                            r"answers there \(Connection refused\)"):
        RayExecutor(address=f"127.0.0.1:{port}").check()


def _ray_clusters_running() -> bool:
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if b"gcs_server" in Path(f"/proc/{pid}/cmdline").read_bytes():
                return True
        except OSError:
            pass
    return False


@pytest.mark.slow
def test_auto_with_no_cluster_is_refused_before_anything_is_created(tmp_path, capsys,
                                                                    monkeypatch):
    pytest.importorskip("ray")
    if _ray_clusters_running():
        pytest.skip("a Ray cluster runs on this machine: 'auto' would find it")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # no ray_current_cluster of an earlier head
    out = tmp_path / "ds"
    code = main(["render", str(SCENES / "orifl190_calib.toml"), "--out", str(out), *SMALL,
                 "--executor", "ray", "--ray-address", "auto"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--ray-address auto: not a Ray cluster" in err[0]
    assert not out.exists()


def _session_processes(head_pgid: int, folder: str) -> list[str]:
    """Live (not zombie) processes of a local head: in its process group or holding a file
    of its folder."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            # the program's own name, then its command line cut for the message: cutting
            # the whole line cut the name off where the checkout's path is long (raylet's is
            # .../site-packages/ray/core/src/ray/raylet/raylet: 86 characters under mktemp)
            name = os.path.basename(argv[0]) + b" " + b" ".join(argv[1:])[:80]
            if stat[0] in "ZX":
                continue
            if int(stat[2]) == head_pgid:
                found.append(f"{pid} {name.decode(errors='replace')}")
                continue
            for fd in os.listdir(f"/proc/{pid}/fd"):
                if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(folder + "/"):
                    found.append(f"{pid} {name.decode(errors='replace')}")
                    break
        except (OSError, IndexError):
            pass
    return found


DRIVER = """
import os, sys, time
import ray
from omnisynth.render.executors import RayExecutor
executor = RayExecutor(workers=1)
with executor.session():
    @ray.remote
    def pid():
        return os.getpid()
    worker = ray.get(pid.remote())
    print(executor._head.pgid, executor._head.folder, worker, flush=True)
    time.sleep(600)
"""


@pytest.mark.slow
def test_a_driver_killed_with_sigkill_leaves_no_ray_process(tmp_path):
    """Before: ray::DashboardAgent and ray::RuntimeEnvAgent of ray.init's local cluster ran
    on after the driver's kill -9 (reparented to init)."""
    import signal
    import time

    pytest.importorskip("ray")
    driver = subprocess.Popen([sys.executable, "-c", DRIVER], stdout=subprocess.PIPE,
                              text=True)
    try:
        pgid, folder, worker = driver.stdout.readline().split()
        before = _session_processes(int(pgid), folder)
        names = " ".join(before)
        assert "raylet" in names and "gcs_server" in names, before
        assert any(p.startswith(worker + " ") for p in before)  # a worker counts too
    finally:
        driver.send_signal(signal.SIGKILL)
        driver.wait()
    left = before
    for _ in range(100):  # the watchdog: SIGTERM, then SIGKILL after HEAD_GRACE_S
        left = _session_processes(int(pgid), folder)
        if not left and not Path(folder).exists():  # then the folder is removed
            break
        time.sleep(0.1)
    assert left == []
    assert not Path(folder).exists()


SESSION = """
import ray
from omnisynth.render.executors import RayExecutor
executor = RayExecutor(workers=1)
with executor.session():
    head = executor._head
    assert ray.is_initialized()
    print(head.pgid, head.folder, flush=True)
assert not ray.is_initialized() and executor._head is None
"""


@pytest.mark.slow
def test_a_session_starts_one_local_head_and_ends_it_on_leaving():
    """In a child process: this module's cluster is joined here, not started."""
    pytest.importorskip("ray")
    done = subprocess.run([sys.executable, "-c", SESSION], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    pgid, folder = done.stdout.split()
    assert _session_processes(int(pgid), folder) == []  # stop() waited for the watchdog
    assert not Path(folder).exists()


def _flaky_rig_worker(marker_dir: Path) -> type:
    """A worker that fails the right camera's frame of pose 0001 once: a retry is keyed by
    the frame's key (camera and pose), not by the pose alone."""
    from omnisynth.render.executors import _FrameWorker

    class Flaky(_FrameWorker):
        def render(self, frame):
            marker = marker_dir / "failed-right-0001"
            if frame.key == "right/0001" and not marker.exists():
                marker.touch()
                raise RuntimeError("injected failure of right/0001")
            return super().render(frame)

    return Flaky


@pytest.mark.slow
def test_ray_renders_a_rig_as_the_local_executor_does(tmp_path, ray_cluster, mitsuba_llvm):
    """Every camera of every pose through Ray is byte for byte the local render (frames and
    checksums), a failed camera frame is retried by its key, and the result verifies."""
    from omnisynth.render.spec import parse_spec
    from omnisynth.validate.dataset.verify import verify_dataset
    from tests.render.test_spec_cameras import rig_data

    spec = parse_spec(rig_data(count=3))
    write_dataset(spec, tmp_path / "local", executor=LocalExecutor())
    executor = RayExecutor(workers=2, worker_class=_flaky_rig_worker(tmp_path))
    write_dataset(spec, tmp_path / "ray", executor=executor)
    assert (tmp_path / "failed-right-0001").exists()
    frames, files = frames_and_files(tmp_path / "ray")
    assert (frames, files) == frames_and_files(tmp_path / "local")
    assert [f.get("camera") for f in frames] == ["left", "right"] * 3
    assert verify_dataset(tmp_path / "ray") == []
