"""Running a reader in a child process with a memory and a time limit, so a regression to
unbounded reading fails a test instead of hanging or swapping the machine."""

from __future__ import annotations

import json
import os
import subprocess
import sys

HEADROOM_BYTES = 700 << 20
"""Address space the child may take beyond what importing omnisynth's readers takes (about
0.5 GB of mapped libraries here, measured): the old readers took 2 GB and more."""


def run_bounded(code: str, timeout: float = 60.0) -> dict:
    """Run ``code`` in a child Python under RLIMIT_AS = its address space after the imports +
    :data:`HEADROOM_BYTES`; it sets ``result`` (JSON), which is returned with
    ``peak_rss_mb``: the child's own high-water mark (VmHWM, reset at exec), not
    ``ru_maxrss``, which Linux carries over from the parent across fork and exec (in the full
    suite pytest's own 2 GB made every child read as 2 GB)."""
    script = f"""
import json, resource
from omnisynth.validate.models.camera_files import read_camera_file
from omnisynth.validate.models.results import read_result
from omnisynth.validate.errors import ValidationError
with open('/proc/self/status') as fh:
    vm = int(next(l for l in fh if l.startswith('VmSize')).split()[1]) * 1024
resource.setrlimit(resource.RLIMIT_AS, (vm + {HEADROOM_BYTES}, vm + {HEADROOM_BYTES}))
result = None
{code}
with open('/proc/self/status') as fh:
    hwm_kb = int(next(l for l in fh if l.startswith('VmHWM')).split()[1])
print(json.dumps({{"result": result, "peak_rss_mb": hwm_kb / 1024}}))
"""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=timeout, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])
