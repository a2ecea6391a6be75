"""Where a dataset's frames are rendered: in this process (``local``) or on a Ray cluster.

An executor turns frames into their files' bytes (render.encode) and hands each to the
dataset writer's ``store(frame, files)``, always in the driver process and one call at a time,
so the folder's guarantees (temporary names, checksums, the run key, the lock: see
render/dataset.py) hold whoever rendered the pixels. Frames are independent, so their order of
completion does not matter; the bytes of a frame depend only on the spec, the seed and the
software versions (the run key), never on where or with how many threads it was rendered.

``local`` (the default) renders in the calling thread and encodes and writes each frame in one
background thread while the next frame renders: the RGB pass is Mitsuba's (every core), the
rest (response and noise, PNG, EXR compression, checksums) is mostly single-threaded, so the
two overlap; the EXR is written by a second helper thread while the writer makes the PNG, so
the last frame, which nothing overlaps, takes the longer of the two. At most one frame waits
for the writer, so memory holds at most three frames' layers (one rendering, one queued, one
being written); where that would not fit the free memory (render/preflight.py:
PIPELINE_BYTES_PER_PIXEL) the frames are written in the rendering thread, with the same
bytes.

``ray`` runs ``workers`` Ray actors, each holding the loaded scene (compiled once) and
rendering a frame per call, two calls in flight per actor so that the per-task overhead
(scheduling, transfer of the frame's bytes to the driver) overlaps with rendering. Each actor
reserves ``cpus`` of its node and gives Dr.Jit that many threads. A failed call (an exception,
a worker or node that died) is retried up to ``retries`` times on a live actor (a dead actor is
replaced); a frame that still fails is reported by id after the other frames are written.

Before any file is touched, ``--ray-address`` must answer as Ray within
:data:`CONNECT_TIMEOUT_S` (:func:`check_ray_address`: Ray's own GCS client, in a child process
that is killed at the timeout, since Ray itself waits 40 s or more; it also resolves ``auto``
and compares the cluster's Ray version with ours): a port that only accepts TCP connections
is refused in one line, as is ``auto`` with no cluster to find.

A local cluster (no ``--ray-address``) is a Ray head of our own (:class:`LocalRayHead`):
``ray start --head --block`` in a new session (its own process group, which Ray's helper
processes inherit; the raylet's DashboardAgent and RuntimeEnvAgent do not end when the raylet
is killed) under its own temporary folder, and a watchdog process that waits on a pipe only
this process holds open. However this process ends, SIGKILL included, the pipe closes and the
watchdog ends the head's process group (SIGTERM, then SIGKILL after
:data:`HEAD_GRACE_S`), every process still holding a file of the head's folder (Ray's
workers, which take process groups of their own), and removes the folder.
``RayExecutor.session()`` joins or starts the cluster once for many runs (the benchmark's
datasets); ``run`` alone does so for one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import queue
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from omnisynth.render.dataset_format import software_versions
from omnisynth.render.encode import encode_frame
from omnisynth.render.frame_renderer import FrameRenderer
from omnisynth.render.preflight import fits_pipelined
from omnisynth.render.scene import Frame
from omnisynth.render.spec_types import DatasetSpec

EXECUTORS = ("local", "ray")
MAX_WORKERS = 4096
"""Most Ray workers one render may ask for (more is a typo: a frame is the unit of work)."""
DEFAULT_RETRIES = 2
"""Further attempts of a frame whose task failed before it is reported (3 attempts in all)."""

Store = Callable[[Frame, dict[str, bytes]], None]
"""The dataset writer's callback: write one frame's files (``{"exr": ..., "png": ...}``)."""


class ExecutorError(RuntimeError):
    """An executor cannot run (bad flag, Ray missing or unreachable) or frames failed; the
    message names the flag or the frames."""


class Executor:
    """Renders frames and passes their files to ``store`` (see the module docstring)."""

    name = "executor"

    def describe(self) -> dict[str, Any]:
        """What dataset.json records of the executor (not part of the run key)."""
        return {"name": self.name}

    def check(self) -> None:
        """Cheap checks before any file is touched (write_dataset's step 1): ExecutorError."""

    @contextlib.contextmanager
    def session(self) -> Iterator[Any]:
        """What many runs share (nothing here; a Ray cluster for RayExecutor)."""
        yield None

    def run(self, spec: DatasetSpec, frames: Sequence[Frame], store: Store) -> None:
        """Render every frame of ``frames`` and store it; raise after the others are stored
        if some cannot be rendered."""
        raise NotImplementedError


@dataclasses.dataclass
class LocalExecutor(Executor):
    """This process: render here, encode and write in a background thread (``background``
    False does everything in the calling thread, the behaviour before the writer thread)."""

    background: bool = True
    name = "local"

    def describe(self) -> dict[str, Any]:
        """``{"name": "local"}``."""
        return {"name": self.name}

    def run(self, spec: DatasetSpec, frames: Sequence[Frame], store: Store) -> None:
        """Render each frame in turn; encode and store it in the writer thread."""
        if not frames:
            return
        renderer = FrameRenderer(spec)
        largest = max(m.camera.width * m.camera.height for m in spec.frame_cameras)
        if not (self.background and fits_pipelined(largest, 1)):
            for frame in frames:
                store(frame, encode_frame(spec, frame.stream, renderer.render(frame)))
            return
        writer = _Writer(spec, store)
        try:
            for frame in frames:
                layers = renderer.render(frame)
                writer.put(frame, layers)  # raises the writer's error, if it had one
        finally:
            writer.close()  # the frame being written is finished, even after a Ctrl-C


class _Writer:
    """One background thread that encodes and stores frames in the order they are put (with
    one helper thread for the EXR: render.encode.encode_frame)."""

    def __init__(self, spec: DatasetSpec, store: Store) -> None:
        self.spec, self.store = spec, store
        self.jobs: queue.Queue[tuple[Frame, dict[str, Any]] | None] = queue.Queue(maxsize=1)
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._loop, name="omnisynth-writer", daemon=True)
        self.thread.start()

    def _loop(self) -> None:
        with ThreadPoolExecutor(1, thread_name_prefix="omnisynth-exr") as helper:
            while (job := self.jobs.get()) is not None:
                if self.error is not None:
                    continue  # drain: the first error stops the writing
                frame, layers = job
                try:
                    self.store(frame, encode_frame(self.spec, frame.stream, layers, helper))
                except BaseException as err:  # handed to the caller's thread
                    self.error = err

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error

    def put(self, frame: Frame, layers: dict[str, Any]) -> None:
        """Queue a frame (waits while the previous queued frame is not taken)."""
        self._raise()
        while True:
            try:
                self.jobs.put((frame, layers), timeout=0.2)
                return
            except queue.Full:
                self._raise()

    def close(self) -> None:
        """Finish the frames queued, stop the thread, raise its error if it had one."""
        self.jobs.put(None)
        self.thread.join()
        self._raise()


# ---------------------------------------------------------------------------------------------
# Ray
# ---------------------------------------------------------------------------------------------


def import_ray() -> Any:
    """The ``ray`` module, or ExecutorError saying how to install it."""
    try:
        import ray  # optional and heavy: only when --executor ray asks for it
    except ImportError:
        raise ExecutorError("--executor ray: Ray is not installed here; install the extra "
                            "with: pip install 'omnisynth[ray]'") from None
    return ray


class _FrameWorker:
    """A Ray actor's body: the scene loaded once, one frame rendered and encoded per call."""

    def __init__(self, spec: DatasetSpec, threads: int) -> None:
        import drjit as dr  # heavy: only in a Ray worker, which renders

        dr.set_thread_count(threads)
        self.spec = spec
        self.renderer = FrameRenderer(spec)
        self.versions = software_versions()
        self.helper = ThreadPoolExecutor(1, thread_name_prefix="omnisynth-exr")

    def software(self) -> dict[str, str]:
        """The versions this worker renders with (they must be the driver's)."""
        return self.versions

    def render(self, frame: Frame) -> dict[str, bytes]:
        """The files of one frame (render.encode.encode_frame, the EXR in a helper thread)."""
        return encode_frame(self.spec, frame.stream, self.renderer.render(frame), self.helper)


@dataclasses.dataclass
class RayExecutor(Executor):
    """Ray actors on a cluster (``address``: an existing one; None starts a local one)."""

    address: str | None = None
    workers: int = 1
    cpus: int | None = None
    retries: int = DEFAULT_RETRIES
    in_flight: int = 2
    worker_class: type = _FrameWorker
    name = "ray"
    _head: LocalRayHead | None = dataclasses.field(default=None, init=False, repr=False)
    _checked: bool = dataclasses.field(default=False, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 1 <= self.workers <= MAX_WORKERS:
            raise ExecutorError(f"--workers: must be an integer in [1, {MAX_WORKERS}], "
                                f"got {self.workers}")
        if self.cpus is not None and self.cpus < 1:
            raise ExecutorError(f"cpus: must be an integer >= 1 per worker, got {self.cpus}")
        if self.retries < 0:
            raise ExecutorError(f"retries: must be >= 0, got {self.retries}")

    def describe(self) -> dict[str, Any]:
        """Name, address (or "local cluster") and workers."""
        return {"name": self.name, "address": self.address or "local cluster",
                "workers": self.workers}

    def check(self) -> None:
        """Ray is installed and ``address`` answers as a Ray cluster within
        CONNECT_TIMEOUT_S (check_ray_address); checked once per executor."""
        import_ray()
        if self.address and not self._checked:
            check_ray_address(self.address)
            self._checked = True

    def _connect(self, ray: Any) -> bool:
        """Join the cluster at ``address`` or start a local one; True if we started it."""
        if ray.is_initialized():
            return False
        try:
            if self.address:
                ray.init(address=self.address, log_to_driver=False, logging_level="ERROR")
            else:
                cpus = self.workers * (self.cpus or max(1, (os.cpu_count() or 1)
                                                        // self.workers))
                self._head = LocalRayHead(cpus)
                ray.init(address=self._head.address, log_to_driver=False,
                         logging_level="ERROR")
        except Exception as err:  # ConnectionError and Ray's own exceptions
            self._stop_head()
            where = f"--ray-address {self.address}" if self.address else "--executor ray"
            raise ExecutorError(f"{where}: cannot start or reach a Ray cluster "
                                f"({_first_line(err)})") from None
        return True

    def _stop_head(self) -> None:
        head, self._head = self._head, None
        if head is not None:
            head.stop()

    def _disconnect(self, ray: Any) -> None:
        try:
            ray.shutdown()
        finally:
            self._stop_head()

    @contextlib.contextmanager
    def session(self) -> Iterator[Any]:
        """The ``ray`` module, joined to the cluster (started if none) for the duration;
        runs inside it reuse it (ray.is_initialized())."""
        ray = import_ray()
        self.check()
        started = self._connect(ray)
        try:
            yield ray
        finally:
            if started:
                self._disconnect(ray)

    def _threads(self, ray: Any) -> int:
        if self.cpus is not None:
            return self.cpus
        total = int(ray.cluster_resources().get("CPU", 1))
        return max(1, total // self.workers)

    def run(self, spec: DatasetSpec, frames: Sequence[Frame], store: Store) -> None:
        """Render the frames on the actors, storing each as it arrives (see the module)."""
        if not frames:
            return
        ray = import_ray()
        started = self._connect(ray)
        try:
            self._run(ray, spec, frames, store)
        finally:
            if started:
                self._disconnect(ray)

    def _run(self, ray: Any, spec: DatasetSpec, frames: Sequence[Frame], store: Store) -> None:
        threads = self._threads(ray)
        actor_class = ray.remote(num_cpus=threads)(self.worker_class)
        spec_ref = ray.put(spec)

        def new_actor() -> Any:
            return actor_class.remote(spec_ref, threads)

        actors = [new_actor() for _ in range(self.workers)]
        pending = list(frames)[::-1]  # popped from the end: frame order
        attempts: dict[str, int] = {}
        failed: dict[str, str] = {}
        running: dict[Any, tuple[Frame, int, Any]] = {}  # ref -> (frame, slot, actor)
        load = [0] * len(actors)

        def submit(slot: int) -> None:
            frame = pending.pop()
            attempts[frame.key] = attempts.get(frame.key, 0) + 1
            running[actors[slot].render.remote(frame)] = (frame, slot, actors[slot])
            load[slot] += 1

        try:
            _check_versions(ray, actors, software_versions())
            while pending or running:
                for slot in range(len(actors)):
                    while pending and load[slot] < self.in_flight:
                        submit(slot)
                ready, _ = ray.wait(list(running), num_returns=1)
                frame, slot, actor = running.pop(ready[0])
                load[slot] -= 1
                try:
                    files = ray.get(ready[0])
                except (ray.exceptions.RayActorError, ray.exceptions.RayTaskError,
                        ray.exceptions.WorkerCrashedError,
                        ray.exceptions.ObjectLostError) as err:
                    if isinstance(err, ray.exceptions.RayActorError) and actors[slot] is actor:
                        actors[slot] = new_actor()  # its other calls fail and come back here
                    if attempts[frame.key] <= self.retries:
                        pending.append(frame)
                    else:
                        failed[frame.key] = _first_line(err)
                    continue
                store(frame, files)
        finally:
            for ref in running:
                ray.cancel(ref, force=True)
            for actor in actors:
                ray.kill(actor)
        if failed:
            shown = ", ".join(sorted(failed))
            first = failed[min(failed)]
            raise ExecutorError(
                f"--executor ray: frame(s) {shown} failed {self.retries + 1} time(s) "
                f"(frame {min(failed)}: {first}); the other frames are kept, run the same "
                "command again to retry them")


def _check_versions(ray: Any, actors: list[Any], driver: dict[str, str]) -> None:
    """ExecutorError unless every worker renders with the driver's software versions (the
    run key holds the driver's: a worker with others would write frames of another run)."""
    for versions in ray.get([a.software.remote() for a in actors]):
        if versions != driver:
            differ = sorted(k for k in driver if versions.get(k) != driver[k])
            raise ExecutorError(
                "--executor ray: a worker's software differs from the driver's ("
                + ", ".join(f"{k} {versions.get(k)} vs {driver[k]}" for k in differ)
                + "); its frames would not be this run's: install the same versions there")


CONNECT_TIMEOUT_S = 5.0
"""How long --ray-address may take to answer as Ray (Ray's own client waits 40 s or more; a
Ray head answers in well under a second, Ray's import in the checking process included)."""
HEAD_START_TIMEOUT_S = 120.0
"""How long a local Ray head may take to start (about 5 s on an idle 2-core machine)."""
HEAD_GRACE_S = 1.0
"""How long the watchdog lets a local head end on SIGTERM before SIGKILL."""

_CHECK_SCRIPT = r"""
import json, sys
import ray, ray._raylet
from ray._private import services
address = services.canonicalize_bootstrap_address_or_die(sys.argv[1])
client = ray._raylet.GcsClient(address=address)
version = None
try:
    from ray._common.usage import usage_lib
    version = (usage_lib.get_cluster_metadata(client) or {}).get("ray_version")
except Exception:
    pass
print(json.dumps({"address": address, "ray_version": version}))
"""


def check_ray_address(address: str, timeout: float = CONNECT_TIMEOUT_S) -> str:
    """The GCS address ``address`` (HOST:PORT, ray://HOST:PORT or auto) resolves to, once it
    answers as Ray within ``timeout`` s with our Ray version; ExecutorError otherwise.

    HOST:PORT and auto are asked by Ray's own GCS client in a child process killed at the
    timeout; ray:// (a Ray Client server, another protocol) only has to accept a TCP
    connection."""
    ray = import_ray()
    hint = ("start one with 'ray start --head' (its address is HOST:6379 by default) or leave "
            "the flag out for a local one")
    if address != "auto":
        host, port = parse_address(address)
        try:  # a refused or unreachable port: said at once
            socket.create_connection((host, port), timeout=timeout).close()
        except OSError as err:
            raise ExecutorError(f"--ray-address {address}: no Ray cluster answers there "
                                f"({err.strerror or type(err).__name__}); {hint}") from None
        if address.startswith("ray://"):
            return address
    try:
        done = subprocess.run([sys.executable, "-c", _CHECK_SCRIPT, address], timeout=timeout,
                              capture_output=True, text=True, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        raise ExecutorError(f"--ray-address {address}: nothing answered as a Ray cluster "
                            f"within {timeout:g} s; {hint}") from None
    lines = [ln for ln in done.stdout.splitlines() if ln.startswith("{")]
    if done.returncode != 0 or not lines:
        why = _first_line(RuntimeError(done.stderr)) if done.stderr.strip() else "no answer"
        raise ExecutorError(f"--ray-address {address}: not a Ray cluster that answers "
                            f"({why[:200]}); {hint}")
    found = json.loads(lines[-1])
    theirs = found.get("ray_version")
    if theirs is not None and theirs != ray.__version__:
        raise ExecutorError(f"--ray-address {address}: the cluster runs Ray {theirs}, this "
                            f"process Ray {ray.__version__}; install the same version")
    return str(found["address"])


_WATCHDOG_SCRIPT = r"""
import os, shutil, signal, sys, time
pgid, folder, grace, driver = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
while sys.stdin.buffer.read(65536):
    pass  # EOF: the driver ended, however it ended

def live(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return None if fields[0] in "ZX" else int(fields[2])  # state, then ppid, pgrp

def members():
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) in (os.getpid(), driver):
            continue
        if live(pid) == pgid:
            found.append(int(pid))
            continue
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
        except OSError:
            continue
        for fd in fds:
            try:
                if os.readlink(f"/proc/{pid}/fd/{fd}").startswith(folder + "/"):
                    found.append(int(pid))
                    break
            except OSError:
                pass
    return found

def kill(sig):
    for pid in members():
        try:
            os.kill(pid, sig)
        except OSError:
            pass

kill(signal.SIGTERM)
end = time.monotonic() + grace
while time.monotonic() < end and members():
    time.sleep(0.1)
kill(signal.SIGKILL)
time.sleep(0.2)
shutil.rmtree(folder, ignore_errors=True)
"""


def _die_with_parent() -> None:
    """preexec_fn: PR_SET_PDEATHSIG(SIGKILL) on Linux (the child ends when we do)."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(Exception):
            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)


class LocalRayHead:
    """A Ray head of this process's own that ends with it however it ends (module docstring).

    ``address``: the head's GCS address (HOST:PORT); ``folder``: its temporary folder;
    ``pgid``: its process group; :meth:`stop` ends it now."""

    def __init__(self, cpus: int, timeout: float = HEAD_START_TIMEOUT_S) -> None:
        # short: Ray's unix socket paths under it must stay within 107 bytes
        self.folder = Path(tempfile.mkdtemp(prefix="osray-", dir="/tmp"))
        log = open(self.folder / "head.log", "wb")
        read_end, self._pipe = os.pipe()  # the write end: only this process holds it
        try:
            self.head = subprocess.Popen(
                [sys.executable, "-m", "ray.scripts.scripts", "start", "--head", "--port=0",
                 f"--num-cpus={cpus}", "--num-gpus=0", "--include-dashboard=false",
                 "--disable-usage-stats", f"--temp-dir={self.folder}", "--block"],
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True, preexec_fn=_die_with_parent)
            self.pgid = self.head.pid
            self.watchdog = subprocess.Popen(
                [sys.executable, "-c", _WATCHDOG_SCRIPT, str(self.pgid), str(self.folder),
                 str(HEAD_GRACE_S), str(os.getpid())], stdin=read_end, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL, start_new_session=True)
        except BaseException:
            os.close(self._pipe)
            raise
        finally:
            os.close(read_end)
            log.close()
        try:
            self.address = self._wait_for_address(timeout)
        except BaseException:
            self.stop()
            raise

    def _wait_for_address(self, timeout: float) -> str:
        """The GCS address the head writes into its folder once it runs."""
        marker = self.folder / "ray_current_cluster"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if marker.is_file() and (text := marker.read_text().strip()):
                return text.splitlines()[0]
            if self.head.poll() is not None:
                log = (self.folder / "head.log").read_text(errors="replace")
                raise ExecutorError("--executor ray: the local Ray head did not start ("
                                    f"{_first_line(RuntimeError(log or 'no output'))})")
            time.sleep(0.1)
        raise ExecutorError(f"--executor ray: the local Ray head did not start within "
                            f"{timeout:g} s")

    def stop(self, timeout: float = 30.0) -> None:
        """End the head now (the watchdog does it) and wait for the watchdog."""
        if self._pipe is not None:
            os.close(self._pipe)
            self._pipe = None
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.watchdog.wait(timeout)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.head.wait(1.0)
        shutil.rmtree(self.folder, ignore_errors=True)


def parse_address(address: str) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT`` or ``ray://HOST:PORT``; ExecutorError otherwise."""
    body = address.removeprefix("ray://")
    host, _, port = body.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ExecutorError(f"--ray-address: must be HOST:PORT (a Ray head node, port 1 to "
                            f"65535) or 'auto', got {address!r}")
    return host.strip("[]"), int(port)


def _first_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).strip().splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


def make_executor(name: str = "local", address: str | None = None, workers: int | None = None,
                  cpus: int | None = None) -> Executor:
    """The executor the command line asks for; ExecutorError naming the flag otherwise."""
    if name not in EXECUTORS:
        raise ExecutorError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {name!r}")
    if name == "local":
        for flag, value in (("--ray-address", address), ("--workers", workers)):
            if value is not None:
                raise ExecutorError(f"{flag}: only with --executor ray")
        return LocalExecutor()
    import_ray()
    return RayExecutor(address=address, workers=1 if workers is None else workers, cpus=cpus)
