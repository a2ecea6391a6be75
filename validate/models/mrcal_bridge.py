"""The bridge to mrcal, which runs in Debian's own Python, not in omnisynth's environment.

mrcal (Debian packages ``mrcal`` and ``python3-mrcal``) is a compiled extension built for the
system's ``/usr/bin/python3`` and numpy; omnisynth never imports it. Instead
:func:`call` runs our helper script ``mrcal_tool.py`` (a data file of this package) in that
interpreter with a request of JSON scalars and ``.npz`` arrays in a temporary folder, and reads
its reply the same way. :class:`MrcalCamera` is a recovered mrcal model (its ``.cameramodel``
text) whose ``unproject`` / ``project`` go through the helper, so that the projection
difference, the residuals and the true-error map use mrcal's own exact lens model (a splined
model has no closed form here).

``OMNISYNTH_MRCAL_PYTHON`` names another interpreter (the tests use the venv's, which lacks
mrcal, to check the "unavailable" path).
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

INSTALL_COMMAND = "apt-get install -y mrcal python3-mrcal"
TOOL = Path(__file__).with_name("mrcal_tool.py")
DEFAULT_PYTHON = "/usr/bin/python3"
HELPER_TIMEOUT_S = 600.0
"""Longest a helper call may take (a splined solve of 50 views takes about 10 s here)."""


class MrcalUnavailableError(RuntimeError):
    """mrcal cannot be run here; the message says how to install it."""


class MrcalError(RuntimeError):
    """The helper ran but mrcal failed (the message is mrcal's)."""


def python() -> str:
    """The interpreter that has mrcal: ``$OMNISYNTH_MRCAL_PYTHON`` or /usr/bin/python3."""
    return os.environ.get("OMNISYNTH_MRCAL_PYTHON", DEFAULT_PYTHON)


@functools.cache
def _probe(interpreter: str) -> str | None:
    if shutil.which(interpreter) is None and not Path(interpreter).exists():
        return f"{interpreter} not found"
    try:
        proc = subprocess.run([interpreter, "-I", "-c", "import mrcal, numpy"],
                              capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"{interpreter} cannot run ({type(err).__name__})"
    if proc.returncode != 0:
        lines = proc.stderr.strip().splitlines() or ["import failed"]
        return f"{interpreter} cannot import mrcal ({lines[-1]})"
    if shutil.which("mrcal-calibrate-cameras") is None and not Path(
            "/usr/bin/mrcal-calibrate-cameras").exists():
        return "mrcal-calibrate-cameras is not installed"
    return None


def unavailable_reason() -> str | None:
    """None where mrcal can run, else why not and the command that installs it."""
    reason = _probe(python())
    if reason is None:
        return None
    return f"mrcal is unavailable: {reason}; install it as root with: {INSTALL_COMMAND}"


def call(command: str, request: dict[str, Any], arrays: dict[str, np.ndarray],
         timeout_s: float = HELPER_TIMEOUT_S) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Run ``mrcal_tool.py COMMAND`` in mrcal's Python; returns (reply, reply arrays).

    Raises :class:`MrcalUnavailableError` where mrcal is missing and :class:`MrcalError` where the
    helper reports a failure (mrcal's own message) or does not answer.
    """
    reason = unavailable_reason()
    if reason is not None:
        raise MrcalUnavailableError(reason)
    with tempfile.TemporaryDirectory(prefix="omnisynth-mrcal-") as tmp:
        work = Path(tmp)
        (work / "request.json").write_text(json.dumps({**request, "timeout_s": timeout_s}))
        np.savez(work / "request.npz", **arrays)
        env = {k: v for k, v in os.environ.items()
               if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
        try:
            proc = subprocess.run([python(), "-I", str(TOOL), command, tmp], capture_output=True,
                                  text=True, timeout=timeout_s + 30, env=env)
        except subprocess.TimeoutExpired:
            raise MrcalError(f"mrcal helper '{command}' took longer than {timeout_s:.0f} s"
                             ) from None
        if not (work / "reply.json").exists():
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            raise MrcalError(f"mrcal helper '{command}' exited {proc.returncode}: {tail}")
        reply = json.loads((work / "reply.json").read_text())
        if "error" in reply:
            raise MrcalError(reply["error"])
        with np.load(work / "reply.npz", allow_pickle=False) as data:
            out = {k: data[k] for k in data.files}
    return reply, out


@dataclass(frozen=True, eq=False)
class MrcalCamera:
    """A camera recovered by mrcal: its lens model name, intrinsics and ``.cameramodel`` text.

    ``unproject(pixels (..., 2)) -> (unit rays (..., 3), valid (...))`` and ``project(points
    (..., 3)) -> (pixels, valid)`` are mrcal's own (``mrcal.unproject`` / ``mrcal.project``
    through the helper), invalid entries NaN; a lifted pixel is valid where its ray projects
    back within ``mrcal_tool.ROUND_TRIP_PX`` (0.01 px). Each call runs the helper once
    (about 0.3 s), so callers pass every pixel in one array.
    """

    width: int
    height: int
    lensmodel: str
    intrinsics: tuple[float, ...]
    cameramodel: str
    _lifted: dict = field(default_factory=dict, repr=False)

    MODEL = "mrcal"

    @property
    def core(self) -> dict[str, float]:
        """fx, fy, cx, cy (pixels): the first four intrinsics of every mrcal lens model."""
        return dict(zip(("fx", "fy", "cx", "cy"), self.intrinsics[:4], strict=True))

    def unproject(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        px = np.asarray(pixels, dtype=np.float64)
        key = (px.shape, px.tobytes())
        if key not in self._lifted:
            flat = px.reshape(-1, 2)
            _, out = call("lift", {"cameramodel": self.cameramodel}, {"pixels": flat})
            rays = np.where(out["valid"][:, None], out["rays"], np.nan)
            self._lifted.clear()  # keep the last grid only
            self._lifted[key] = (rays.reshape(*px.shape[:-1], 3),
                                 out["valid"].reshape(px.shape[:-1]))
        rays, valid = self._lifted[key]
        return rays.copy(), valid.copy()

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pts = np.asarray(points, dtype=np.float64)
        _, out = call("project", {"cameramodel": self.cameramodel}, {"points": pts.reshape(-1, 3)})
        pixels = np.where(out["valid"][:, None], out["pixels"], np.nan)
        return pixels.reshape(*pts.shape[:-1], 2), out["valid"].reshape(pts.shape[:-1])
