"""Write an export whole or not at all: into ``OUT.partial-PID``, renamed to ``OUT`` at the end.

A killed export leaves only a ``.partial-PID`` folder beside ``OUT`` (removed by the next
export to the same ``OUT``), never an ``OUT`` that looks complete.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from omnisynth.core.reporting import OutputFolderError


@contextmanager
def staged_folder(out: Path, overwrite: bool) -> Iterator[Path]:
    """Yield an empty staging folder; on success it becomes ``out`` (replacing an existing
    ``out`` only when ``overwrite``); on failure it is removed."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise OutputFolderError(f"--out {out}: exists; choose a new folder or pass --overwrite")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        for stale in out.parent.glob(f"{out.name}.partial-*"):
            shutil.rmtree(stale, ignore_errors=True)
        stage = out.parent / f"{out.name}.partial-{os.getpid()}"
        stage.mkdir()
    except OSError as err:
        raise OutputFolderError(f"--out {out}: cannot write there ({err.strerror})") from None
    try:
        yield stage
        if out.exists():
            shutil.rmtree(out)
        os.replace(stage, out)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
