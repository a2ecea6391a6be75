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
"""

from __future__ import annotations

import dataclasses
import os
import queue
import socket
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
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
        if not (self.background and fits_pipelined(spec.camera.width, spec.camera.height)):
            for frame in frames:
                store(frame, encode_frame(spec, frame.index, renderer.render(frame)))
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
                    self.store(frame, encode_frame(self.spec, frame.index, layers, helper))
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
        return encode_frame(self.spec, frame.index, self.renderer.render(frame), self.helper)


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
        """Ray is installed and ``address`` (host:port) answers within CONNECT_TIMEOUT_S."""
        import_ray()
        if self.address and self.address != "auto":
            host, port = parse_address(self.address)
            try:
                socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S).close()
            except OSError as err:
                reason = err.strerror or type(err).__name__
                raise ExecutorError(f"--ray-address {self.address}: no Ray cluster answers "
                                    f"there ({reason}); start one with 'ray start --head' or "
                                    "leave the flag out for a local one") from None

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
                ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False,
                         logging_level="ERROR")
        except Exception as err:  # ConnectionError and Ray's own exceptions
            where = f"--ray-address {self.address}" if self.address else "--executor ray"
            raise ExecutorError(f"{where}: cannot start or reach a Ray cluster "
                                f"({_first_line(err)})") from None
        return True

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
                ray.shutdown()

    def _run(self, ray: Any, spec: DatasetSpec, frames: Sequence[Frame], store: Store) -> None:
        threads = self._threads(ray)
        actor_class = ray.remote(num_cpus=threads)(self.worker_class)
        spec_ref = ray.put(spec)

        def new_actor() -> Any:
            return actor_class.remote(spec_ref, threads)

        actors = [new_actor() for _ in range(self.workers)]
        pending = list(frames)[::-1]  # popped from the end: frame order
        attempts: dict[int, int] = {}
        failed: dict[str, str] = {}
        running: dict[Any, tuple[Frame, int, Any]] = {}  # ref -> (frame, slot, actor)
        load = [0] * len(actors)

        def submit(slot: int) -> None:
            frame = pending.pop()
            attempts[frame.index] = attempts.get(frame.index, 0) + 1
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
                    if attempts[frame.index] <= self.retries:
                        pending.append(frame)
                    else:
                        failed[frame.id] = _first_line(err)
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
"""How long --ray-address's host may take to accept a connection (Ray itself waits minutes)."""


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
