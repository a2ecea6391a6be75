"""One writer per folder: an advisory lock on an output folder, held while a command writes.

The lock is ``flock(2)`` on the folder itself (an open descriptor of the directory), so the
kernel releases it when the writer exits for any reason, ``kill -9`` included, and taking it
writes nothing into a folder that is not ours. Once held, the writer's process id is written
to ``DIR/.omnisynth-lock`` so that a second writer can say who holds the folder::

    DIR is being written by process 4711

A process holds a folder at most once: taking a lock it already holds is a no-op (so a
command and the library function it calls may both take it). Locks are per host: ``flock`` on
a network filesystem may not exclude writers on other machines.
"""

from __future__ import annotations

import errno
import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".omnisynth-lock"
"""The file in a locked folder that names the writer's process id."""

_HELD: dict[Path, int] = {}
"""Folder (resolved) -> the open descriptor that holds its lock, for this process."""


class FolderLockedError(OSError):
    """Another process is writing the folder; the message names the folder and the process."""


def _key(folder: Path) -> Path:
    return Path(folder).resolve()


def writer_of(folder: Path) -> int | None:
    """The process id recorded in ``folder``'s lock file (None when there is none)."""
    try:
        return int((Path(folder) / LOCK_NAME).read_text().strip())
    except (OSError, ValueError):
        return None


def is_locked(folder: Path) -> bool:
    """True when another process holds ``folder``'s lock now (this process's own locks and
    missing folders count as unlocked)."""
    if _key(folder) in _HELD:
        return False
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as err:
        return err.errno in (errno.EWOULDBLOCK, errno.EAGAIN)
    finally:
        os.close(fd)
    return False


def locked_message(folder: Path) -> str:
    """``DIR is being written by process N`` (or ``by another process`` when unknown)."""
    pid = writer_of(folder)
    return f"{folder} is being written by {f'process {pid}' if pid else 'another process'}"


def acquire(folder: Path) -> bool:
    """Take ``folder``'s lock (the folder must exist); True if this call took it, False if this
    process already held it; FolderLockedError when another process holds it."""
    key = _key(folder)
    if key in _HELD:
        return False
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise FolderLockedError(locked_message(folder)) from None
        raise
    _HELD[key] = fd
    return True


def record_writer(folder: Path) -> None:
    """Write this process's id into the held folder's lock file (call once the folder is known
    to be ours to write)."""
    if _key(folder) in _HELD:
        (Path(folder) / LOCK_NAME).write_text(f"{os.getpid()}\n")


def release(folder: Path) -> None:
    """Give the lock back and remove the lock file (no-op if this process does not hold it)."""
    fd = _HELD.pop(_key(folder), None)
    if fd is None:
        return
    if writer_of(folder) == os.getpid():
        (Path(folder) / LOCK_NAME).unlink(missing_ok=True)
    os.close(fd)  # closing the descriptor releases the flock


def release_all() -> None:
    """Release every lock this process holds (the command line does so when it ends)."""
    for folder in list(_HELD):
        release(folder)


def hold(folder: Path) -> int:
    """Lock ``folder`` through a descriptor of its own, not registered as :func:`acquire`'s
    are (a staging folder that is renamed while held: the lock follows the folder); the
    descriptor is returned, closing it releases the lock; FolderLockedError when another
    process holds it."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as err:
        os.close(fd)
        if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise FolderLockedError(f"{folder} is being written by another process") from None
        raise
    return fd


def held_by_this_process(folder: Path) -> bool:
    """True when this process holds ``folder``'s lock through :func:`acquire`."""
    return _key(folder) in _HELD


@contextmanager
def writing(folder: Path) -> Iterator[Path]:
    """Hold ``folder``'s lock for the ``with`` block (re-entrant within a process)."""
    took = acquire(folder)
    try:
        record_writer(folder)
        yield Path(folder)
    finally:
        if took:
            release(folder)
