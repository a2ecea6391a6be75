"""The shared worker processes: results in order, the same as inline, and OpenCV usable in a
worker after the caller has used OpenCV's thread pool (where a plain fork hangs)."""

import os

import cv2
import numpy as np
import pytest

from omnisynth.core import workers


def _square_plus(x: float, y: float) -> float:
    return x * x + y


def _pid(_: int) -> int:
    return os.getpid()


def _remap_sum(seed: int) -> float:
    """A parallel OpenCV call (remap of a large image): the call that never returns in a
    child forked from a process that ran OpenCV's pool."""
    rng = np.random.default_rng(seed)
    image = rng.random((1200, 1200), dtype=np.float32)
    grid = np.arange(1200, dtype=np.float32) * 0.9
    map_x, map_y = np.meshgrid(grid, grid)
    return float(cv2.remap(image, map_x, map_y, cv2.INTER_CUBIC).sum())


def test_tasks_come_back_in_order_and_equal_to_inline(monkeypatch):
    tasks = [(_square_plus, (float(i), 0.5)) for i in range(12)]
    pooled = workers.run_all(tasks)
    monkeypatch.setenv("OMNISYNTH_WORKERS", "0")
    assert isinstance(workers.executor(), workers.InlineExecutor)
    assert workers.run_all(tasks) == pooled == [i * i + 0.5 for i in range(12)]


def test_the_pool_runs_in_other_processes_and_is_kept():
    if workers.worker_count() < 1:
        pytest.skip("OMNISYNTH_WORKERS=0")
    pids = set(workers.run_all([(_pid, (i,)) for i in range(8)]))
    assert os.getpid() not in pids
    assert workers.executor() is workers.executor()  # started once, reused


def test_opencv_runs_in_a_worker_after_the_caller_used_its_thread_pool():
    """The caller runs OpenCV's parallel remap first; a forked child would then hang in the
    same call. The forkserver's workers answer (a regression times out here: 60 s, a remap
    takes about 0.1 s)."""
    expected = _remap_sum(1)  # the caller's own parallel OpenCV call
    future = workers.executor().submit(_remap_sum, 1)
    assert future.result(timeout=60) == pytest.approx(expected, rel=1e-6)


def test_a_bad_worker_count_is_one_clear_error(monkeypatch):
    monkeypatch.setenv("OMNISYNTH_WORKERS", "two")
    with pytest.raises(workers.WorkerSettingError,
                       match="OMNISYNTH_WORKERS: must be an integer >= 0"):
        workers.worker_count()


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    """multiprocessing re-imports the main script in each worker; a script calling omnisynth
    at its top level (no ``if __name__ == "__main__"``) used to run again in every worker,
    where starting the pool a second time fails. The workers are told no main to import."""
    import subprocess
    import sys

    script = tmp_path / "unguarded.py"
    script.write_text("from omnisynth.core import workers\n"
                      "import operator\n"
                      "print('ran', workers.run_all([(operator.add, (1, 2))] * 4),\n"
                      "      'pool given up' if workers._failed else 'in the pool')\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, env={**os.environ, "OMNISYNTH_WORKERS": "2"})
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == ["ran [3, 3, 3, 3] in the pool"]
    assert "Traceback" not in done.stderr
