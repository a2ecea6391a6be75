"""Write a folder whole or not at all: into ``OUT.partial-PID``, renamed to ``OUT`` at the end.

Exports, the viewer's site and every report (validate, motion, fit, calibrate) are written so:
a reader sees ``OUT`` complete (this run's files only, none of an earlier run) or not at all.

- A stage is live while its writer holds its lock (``flock`` on the stage folder, taken before
  the stage gets its ``.partial-PID`` name, so it is never seen unlocked); a second writer to
  the same ``OUT`` is refused at once, in one line naming the first. The check and the
  stage's creation happen under a short lock of ``OUT``'s parent folder, so two writers
  started together cannot both pass it.
- A killed writer's stage is unlocked: the next writer to ``OUT`` removes it. A live one is
  never removed.
- ``OUT`` is replaced only when the stage is complete: the old ``OUT`` is renamed aside, the
  stage renamed to ``OUT``, the old one removed.
- A full disk while staging is said as such (ENOSPC/EDQUOT, or a write that failed with the
  file system out of space); the stage is removed first, so nothing is left behind.
"""

from __future__ import annotations

import errno
import fcntl
import fnmatch
import os
import shutil
import stat
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from omnisynth.core import locking
from omnisynth.core.reporting import OutputFolderError

PARENT_WAIT_S = 2.0
"""How long a writer waits for another one's check of the same parent folder (milliseconds
of work) before it says the parent is busy."""
FULL_BYTES = 1 << 20
"""Free space below which a failed write is taken for a full disk (a writer that gives no
errno, OpenCV's ``imwrite`` returning False, say)."""


def stage_name(out: Path, pid: int | None = None) -> Path:
    """The staging folder of ``out`` for process ``pid`` (this one by default)."""
    return out.parent / f"{out.name}.partial-{os.getpid() if pid is None else pid}"


def check_destination(out: Path, overwrite: bool, flag: str = "--out") -> bool:
    """Refuse (OutputFolderError naming ``flag``) an ``out`` that cannot be replaced: a
    symbolic link, a file, a non-empty folder without ``overwrite``, a folder another process
    is writing. Returns whether ``out`` exists (an empty folder, or one to replace)."""
    out = Path(out)
    if out.is_symlink():
        raise OutputFolderError(f"{flag} {out}: is a symbolic link; name the folder itself")
    if not out.exists():
        return False
    if not out.is_dir():
        raise OutputFolderError(f"{flag} {out}: exists and is not a folder")
    if locking.is_locked(out):
        raise OutputFolderError(f"{flag} {locking.locked_message(out)}; choose another folder")
    try:
        empty = not any(out.iterdir())
    except OSError as err:
        raise OutputFolderError(f"{flag} {out}: cannot be read ({err.strerror})") from None
    if not empty and not overwrite:
        raise OutputFolderError(f"{flag} {out}: exists and is not empty; choose a new folder "
                                "or pass --overwrite")
    return True


def holds_only(out: Path, patterns: tuple[str, ...], required: str,
               subfolders: tuple[str, ...] = ()) -> bool:
    """Whether folder ``out`` holds an earlier run's output of one command and nothing else:
    ``required`` among its entries, and every entry a regular file (no link) whose name
    matches one of ``patterns`` (``fnmatch``), or one of ``subfolders`` (a rig's per-camera
    reports) holding the same and nothing else. Such a folder is replaced whole without
    ``--overwrite``: rerunning a command into its own default folder is the usual case, and
    nothing of the user's can be lost by it."""
    out = Path(out)
    if out.is_symlink() or not out.is_dir():
        return False
    try:
        entries = list(out.iterdir())
    except OSError:
        return False
    names = {e.name for e in entries}
    return required in names and all(
        (e.name in subfolders and holds_only(e, patterns, required))
        or (e.is_file() and not e.is_symlink() and any(fnmatch.fnmatchcase(e.name, p)
                                                       for p in patterns)) for e in entries)


@contextmanager
def _parent_locked(parent: Path, flag: str, out: Path) -> Iterator[None]:
    """Hold ``parent``'s lock for a few milliseconds of checks (waiting at most
    PARENT_WAIT_S for another writer's); a folder this process already holds is not locked
    again (a second ``flock`` of it would be refused)."""
    if locking.held_by_this_process(parent):
        yield
        return
    try:
        fd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:  # a folder we may write but not read: no lock to take
        yield
        return
    try:
        deadline = time.monotonic() + PARENT_WAIT_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as err:
                if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise
                if time.monotonic() > deadline:
                    raise OutputFolderError(f"{flag} {out}: its folder "
                                            f"{locking.locked_message(parent)}; choose a "
                                            "folder outside it") from None
                time.sleep(0.01)
        yield
    finally:
        os.close(fd)


def _others(out: Path) -> list[Path]:
    """The staging folders (and renamed-aside folders) other writers to ``out`` made."""
    found = []
    for pattern in (f"{out.name}.partial-*", f".{out.name}.creating-*",
                    f".{out.name}.replaced-*"):
        for path in out.parent.glob(pattern):
            try:
                if stat.S_ISDIR(os.lstat(path).st_mode):  # a link is no stage of ours
                    found.append(path)
            except OSError:
                continue
    return found


def _open_stage(out: Path, flag: str) -> tuple[Path, int]:
    """Remove dead writers' stages, refuse when a live one exists, create and lock ours;
    returns (stage, the descriptor holding its lock)."""
    with _parent_locked(out.parent, flag, out):
        for other in _others(out):
            if locking.is_locked(other):
                pid = other.name.rpartition("-")[2]
                who = f"process {pid}" if pid.isdigit() else "another process"
                raise OutputFolderError(
                    f"{flag} {out}: is being written by {who} now ({other.name}); wait for "
                    "it to finish or choose another folder")
            shutil.rmtree(other, ignore_errors=True)  # a killed writer's: nobody holds it
        creating = out.parent / f".{out.name}.creating-{os.getpid()}"
        os.mkdir(creating)
        fd = locking.hold(creating)
        stage = stage_name(out)
        os.rename(creating, stage)  # the lock is the folder's: it follows the rename
    return stage, fd


def _disk_full(err: BaseException, where: Path) -> bool:
    """Whether ``err`` is (or most likely comes from) a full disk: ENOSPC/EDQUOT, or any
    write error while the file system of ``where`` has under FULL_BYTES or no inodes free."""
    if isinstance(err, OSError) and err.errno in (errno.ENOSPC, errno.EDQUOT):
        return True
    try:
        info = os.statvfs(where)
    except OSError:
        return False
    return info.f_bavail * info.f_frsize < FULL_BYTES or (info.f_files > 0
                                                           and info.f_favail == 0)


@contextmanager
def staged_folder(out: Path, overwrite: bool, flag: str = "--out") -> Iterator[Path]:
    """Yield an empty staging folder; on success it becomes ``out`` (replacing an existing
    ``out`` that is empty, or any when ``overwrite``: :func:`check_destination`); on failure
    it is removed. A live stage of another process refuses the call (see the module)."""
    out = Path(out)
    check_destination(out, overwrite, flag)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        stage, fd = _open_stage(out, flag)
    except OutputFolderError:
        raise
    except OSError as err:
        raise OutputFolderError(f"{flag} {out}: cannot write there ({err.strerror})") from None
    try:
        try:
            yield stage
        except Exception as err:
            if not _disk_full(err, stage):
                raise
            shutil.rmtree(stage, ignore_errors=True)
            reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
            raise OutputFolderError(
                f"{flag} {out}: the disk is full ({reason}); nothing was left behind (the "
                "staging folder was removed): free some space and run it again") from None
        _replace(stage, out, flag)
    finally:
        os.close(fd)
        shutil.rmtree(stage, ignore_errors=True)


def _replace(stage: Path, out: Path, flag: str) -> None:
    """Rename the complete ``stage`` to ``out``, an existing ``out`` renamed aside first and
    removed after."""
    aside = None
    if out.exists() or out.is_symlink():
        check_destination(out, True, flag)  # still a folder of ours to replace
        aside = out.parent / f".{out.name}.replaced-{os.getpid()}"
        os.rename(out, aside)
    os.rename(stage, out)
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)


@contextmanager
def staged_files(folder: Path, previous: Iterable[str], last: str) -> Iterator[Path]:
    """A report written into a folder that holds more than the report (navigate's ``DIR``,
    whose ``memory/`` resumes): yield an empty stage inside ``folder`` (which this process
    holds locked); on success the earlier report's files (``last`` first, then ``previous``)
    are removed, the stage's files renamed in and ``last`` (the report's index) renamed in
    last, so it is there only beside this run's files; on failure the stage is removed and
    the earlier report stays as it was."""
    folder = Path(folder)
    for stale in folder.glob(f".{last}.partial-*"):  # a killed run's (the folder is ours)
        if stat.S_ISDIR(os.lstat(stale).st_mode):
            shutil.rmtree(stale, ignore_errors=True)
    stage = folder / f".{last}.partial-{os.getpid()}"
    os.mkdir(stage)
    try:
        yield stage
        for name in (last, *previous):
            path = folder / name
            if path.is_symlink() or path.is_file():
                path.unlink()
        written = sorted(p.name for p in stage.iterdir())
        for name in [n for n in written if n != last] + [last]:
            os.replace(stage / name, folder / name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
