"""Work beside the calling process: one pool of worker processes, started once and reused.

``validate`` draws its figures and runs its calibrators side by side in these workers (one per
core). They come from a ``forkserver``: a clean process, started on first use, that imports
the modules named by the first caller and then forks each worker. Neither of the two
obvious alternatives works here:

* ``fork`` of the calling process: once the caller has used OpenCV's thread pool (detection
  does), a forked child hangs in its first parallel OpenCV call (measured: OpenCV 5.1,
  pthreads back end, ``cv2.remap`` in the child never returns);
* ``spawn`` of each worker: every worker pays Python's, NumPy's, OpenCV's and matplotlib's
  imports again (about a second), more than a figure costs.

The forkserver's own start runs while the caller goes on (:func:`warm`), and its workers are
kept for the process's lifetime, so a benchmark or a test session pays the start once. The
workers ignore Ctrl-C (the caller handles it and shuts the pool down) and use one BLAS and
one OpenCV thread each (the parallelism is the pool's), and matplotlib's Agg backend.

``OMNISYNTH_WORKERS=0`` runs every task inline in the caller (same results; the fallback when
the pool cannot start, and the reference the tests compare the pool with).
"""

from __future__ import annotations

import atexit
import os
import signal
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import context as mp_context
from multiprocessing import popen_forkserver, spawn
from typing import Any

WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "MPLBACKEND": "Agg"}
"""Set in the forkserver's environment before it imports its modules: one BLAS thread a
worker, and matplotlib's non-interactive backend (no screen needed)."""

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
_starter: threading.Thread | None = None
_failed = False


class WorkerSettingError(ValueError):
    """``OMNISYNTH_WORKERS`` is not a worker count; the message names it and the range."""


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the system tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def worker_count() -> int:
    """Workers the pool holds: ``OMNISYNTH_WORKERS`` if set (0: none, run inline), else
    :func:`usable_cores`."""
    text = os.environ.get("OMNISYNTH_WORKERS")
    if text is not None:
        try:
            return max(0, int(text))
        except ValueError:
            raise WorkerSettingError(f"OMNISYNTH_WORKERS: must be an integer >= 0, got "
                                     f"{text!r}") from None
    return usable_cores()


class InlineExecutor(Executor):
    """An Executor that runs each task at once in the caller (``OMNISYNTH_WORKERS=0``)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as err:  # handed to the caller, as a pool does
            future.set_exception(err)
        return future


_preparation_lock = threading.Lock()



class _WorkerPopen(popen_forkserver.Popen):
    """The forkserver's Popen, with the caller's ``__main__`` left out of what a new worker is
    told to import. multiprocessing re-imports the main script in every worker (as
    ``__mp_main__``), which reruns a script without an ``if __name__ == "__main__"`` guard:
    one that calls ``validate_dataset`` at its top level would start the validation again in
    each worker. The workers run only omnisynth's module-level functions; they need no main."""

    def _launch(self, process_obj: Any) -> None:
        with _preparation_lock:
            original = spawn.get_preparation_data

            def without_main(name: str) -> dict[str, Any]:
                data = original(name)
                data.pop("init_main_from_path", None)
                data.pop("init_main_from_name", None)
                return data

            spawn.get_preparation_data = without_main
            try:
                super()._launch(process_obj)
            finally:
                spawn.get_preparation_data = original


class _WorkerProcess(mp_context.ForkServerProcess):
    @staticmethod
    def _Popen(process_obj: Any) -> _WorkerPopen:  # noqa: N802 (multiprocessing's name)
        return _WorkerPopen(process_obj)


class _WorkerContext(mp_context.ForkServerContext):
    """The forkserver context, its processes started by :class:`_WorkerPopen`."""

    Process = _WorkerProcess


def _initialise_worker() -> None:
    """In each worker: Ctrl-C is the caller's to handle; OpenCV runs single-threaded."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover (cv2 is a dependency)
        pass


def _nothing() -> int:
    return os.getpid()


def executor(preload: Iterable[str] = ()) -> Executor:
    """The shared pool (started on the first call, its server importing ``preload``), or an
    :class:`InlineExecutor` where ``OMNISYNTH_WORKERS=0`` or the pool cannot start."""
    global _pool, _failed
    count = worker_count()
    if count == 0 or _failed:
        return InlineExecutor()
    with _lock:
        if _pool is None:
            try:
                context = _WorkerContext()
                context.set_forkserver_preload(list(preload))
                saved = {k: os.environ.get(k) for k in WORKER_ENV}
                os.environ.update(WORKER_ENV)  # read by the server as it starts
                try:
                    _pool = ProcessPoolExecutor(count, mp_context=context,
                                                initializer=_initialise_worker)
                    for _ in range(count):  # start the server and every worker now
                        _pool.submit(_nothing)
                finally:
                    for k, v in saved.items():
                        if v is None:
                            os.environ.pop(k, None)
                        else:
                            os.environ[k] = v
            except (OSError, ValueError, RuntimeError, BrokenProcessPool):
                # RuntimeError: the interpreter began to shut down during the start (a
                # Ctrl-C while the workers were starting)
                _failed, _pool = True, None
                return InlineExecutor()
        return _pool


def warm(preload: Iterable[str] = ()) -> None:
    """Start the pool in a background thread and return at once: the server's imports and
    the workers' start then overlap with the caller's work (starting a worker waits for the
    server, so a start in the caller's thread would hold it up). A later :func:`executor`
    call waits for that start to finish."""
    global _starter
    if worker_count() > 0 and _pool is None and not _failed:  # the setting checked first
        _starter = threading.Thread(target=executor, args=(tuple(preload),), daemon=True,
                                    name="omnisynth-workers-start")
        _starter.start()


def run_all(tasks: list[tuple[Callable[..., Any], tuple]], preload: Iterable[str] = ()
            ) -> list[Any]:
    """``fn(*args)`` of every task, side by side in the pool, results in the tasks' order
    (an exception of a task is raised here). A pool that breaks (a worker killed) is given
    up for this process and the tasks rerun inline."""
    global _failed, _pool
    pool = executor(preload)
    try:
        futures = [pool.submit(fn, *args) for fn, args in tasks]
        return [f.result() for f in futures]
    except BrokenProcessPool:
        with _lock:
            _failed, _pool = True, None
        return [fn(*args) for fn, args in tasks]


def shutdown(start_timeout: float = 10.0) -> None:
    """End the pool: wait (at most ``start_timeout`` seconds) for a start in progress, then
    let the workers go (queued tasks cancelled, none waited for). A command calls it as it
    ends, however it ends: a Ctrl-C while the workers were starting otherwise left the
    interpreter's shutdown racing the start (a traceback from the starting thread and from
    a worker whose parent had gone)."""
    global _pool, _starter
    if _starter is not None:
        _starter.join(start_timeout)
        _starter = None
    with _lock:
        if _pool is not None:
            _pool.shutdown(wait=False, cancel_futures=True)
            _pool = None


atexit.register(shutdown)
