"""Writing what a command reports: the output folder, JSON, markdown tables, numbers, figures.

Every report of omnisynth (validate, motion, fit, navigate) goes through these helpers, so
that numbers look the same everywhere and a folder that cannot be written is one clear error.
"""

from __future__ import annotations

import json
import math
import os
import reprlib
import stat
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omnisynth.core import locking

if TYPE_CHECKING:
    from matplotlib.figure import Figure


class OutputFolderError(OSError):
    """An output folder cannot be created or written; the message names the flag and path."""


def prepare_output_folder(path: Path, flag: str = "--out", subfolders: tuple[str, ...] = (),
                          lock: bool = True) -> Path:
    """Create ``path`` (and parents, and ``subfolders`` in it), check that it is writable
    (else OutputFolderError naming ``flag``) and, unless ``lock`` is False, take its writer
    lock for the rest of the command (:mod:`omnisynth.core.locking`; FolderLockedError when another
    process is writing it). A subfolder is omnisynth's own or refused: an existing one must be
    a real folder, never a symbolic link (writing through it would change the folder it points
    to), see :func:`own_subfolder`."""

    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        if lock:
            locking.acquire(path)
        for sub in subfolders:
            own_subfolder(path, sub, flag)
        probe = path / f".write-test-{os.getpid()}"
        probe.unlink(missing_ok=True)
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644))
        probe.unlink()
        if lock:
            locking.record_writer(path)
    except (locking.FolderLockedError, OutputFolderError):
        raise
    except OSError as err:
        raise OutputFolderError(f"{flag} {path}: cannot write there ({err.strerror})") from None
    return path


def own_subfolder(folder: Path, name: str, flag: str = "--out", create: bool = True) -> Path:
    """``folder/name`` as a folder of omnisynth's own: created when missing (unless not
    ``create``), accepted when it is a real folder, refused (OutputFolderError naming
    ``flag``) when it is a symbolic link or anything else (checked with ``lstat``: a link is
    never followed)."""
    path = Path(folder) / name
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        if create:
            os.mkdir(path)
        return path
    except NotADirectoryError:
        raise OutputFolderError(f"{flag} {folder}: exists and is not a folder") from None
    if stat.S_ISLNK(mode):
        raise OutputFolderError(f"{flag} {folder}: {name} is a symbolic link (to "
                                f"{shown(os.readlink(path))}); omnisynth writes only into "
                                "folders of its own: remove the link or choose another folder")
    if not stat.S_ISDIR(mode):
        raise OutputFolderError(f"{flag} {folder}: {name} exists and is not a folder; remove "
                                "it or choose another folder")
    return path


def _resolved(path: Path) -> Path:
    """``path`` with every symbolic link followed (as far as it exists)."""
    try:
        return Path(path).resolve()
    except (OSError, RuntimeError, ValueError):  # a link loop, a NUL: compare it as written
        return Path(path).absolute()


def _identities(path: Path) -> set[tuple[int, int]]:
    """(device, inode) of ``path`` and of every existing folder above it: a bind mount or a
    second name of one folder is the same folder."""
    found = set()
    for where in (path, *path.parents):
        try:
            info = os.stat(where)
        except (OSError, ValueError):
            continue
        found.add((info.st_dev, info.st_ino))
    return found


def _identity(path: Path) -> tuple[int, int] | None:
    try:
        info = os.stat(path)
    except (OSError, ValueError):
        return None
    return info.st_dev, info.st_ino


def check_apart(out: Path, inputs: Iterable[tuple[str, Path | str | None]],
                flag: str = "--out") -> None:
    """Refuse an output that touches what the command reads: ``out`` must not be an input,
    lie inside a folder the command reads, or hold an input (its writes, an ``--overwrite``
    or a staged rename would change or delete it). ``inputs`` are (the flag or argument that
    names it, path) pairs; None paths are skipped. Paths are compared resolved (symbolic
    links followed) and by (device, inode), in both directions, before anything is written;
    OutputFolderError names ``flag``, the input's name and its path."""
    out = Path(out)
    where = _resolved(out)
    out_id, out_chain = _identity(where), _identities(where)
    for name, path in inputs:
        if path is None:
            continue
        there = _resolved(Path(path))
        there_id = _identity(there)
        if where == there or (out_id is not None and out_id == there_id):
            raise OutputFolderError(f"{flag} {out}: is {name} {path}, which this command "
                                    "reads; choose a folder of its own")
        if where.is_relative_to(there) or (there_id is not None and there_id in out_chain):
            raise OutputFolderError(f"{flag} {out}: inside {name} {path}, which this command "
                                    "reads; choose a folder outside it")
        if there.is_relative_to(where) or (out_id is not None
                                           and out_id in _identities(there)):
            raise OutputFolderError(f"{flag} {out}: holds {name} {path}, which this command "
                                    "reads; choose a folder that does not contain it")


def beside(dataset: Path, kind: str) -> Path:
    """The default output folder of a command reading ``dataset``: ``<dataset>-<kind>`` next
    to it, never inside it (a dataset folder holds only what ``render`` wrote, so it can be
    verified, packed and shared as it is)."""
    dataset = Path(dataset)
    if dataset.name in ("", ".."):  # "." or "..": name the folder itself
        dataset = dataset.resolve()
    return dataset.parent / f"{dataset.name}-{kind}"


def one_line(err: BaseException) -> str:
    """An exception's message on one line (line breaks become '; ')."""
    return "; ".join(part.strip() for part in str(err).splitlines() if part.strip())


class _BoundedRepr(reprlib.Repr):
    """reprlib's bounded repr (a few items per container, a few levels deep: an aliased YAML
    list of lists stays cheap), with integers shown as ``d.dde+N`` past 40 digits (Python
    refuses ``str`` of an integer beyond 4300 digits, and building one of 10**400000 digits is
    slow)."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.maxlevel = 3
        self.maxtuple = self.maxlist = self.maxarray = self.maxdict = 4
        self.maxset = self.maxfrozenset = self.maxdeque = 4
        self.maxstring = self.maxlong = self.maxother = limit

    def repr_int(self, x: int, level: int) -> str:
        if abs(x) < 10**40:  # exact where a user's number can be meant (a ns time stamp)
            return repr(x)
        shift = max(abs(x).bit_length() - 60, 0)  # the top 60 bits carry the leading digits
        log10 = math.log10(abs(x) >> shift) + shift * math.log10(2)
        exponent = math.floor(log10)
        mantissa = 10 ** (log10 - exponent)
        return f"{'-' if x < 0 else ''}{mantissa:.2f}e+{exponent}"


def shown(value: Any, limit: int = 60) -> str:
    """A value as an error message shows it: its repr, bounded in the work done as well as in
    the text (at most ``limit`` characters, ``...`` where cut), whatever the value: a
    container of a million items, an aliased structure, an integer of 10**6 digits."""
    try:
        text = _BoundedRepr(limit).repr(value)
    except Exception:
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def write_json(path: Path, data: Any) -> None:
    """Write ``data`` as indented JSON (NumPy scalars as floats) with a final newline."""
    Path(path).write_text(json.dumps(data, indent=1, default=float) + "\n")


def fmt(value: Any, digits: int = 4) -> str:
    """A value for a table: ``-`` for None or a non-finite float, a float with ``digits``
    decimals (``digits`` significant digits when 0 < |value| < 1e-3), a list as (a, b, c),
    anything else (int, bool, str) as str."""
    if value is None:
        return "-"
    if isinstance(value, list | tuple):
        return "(" + ", ".join(fmt(v, digits) for v in value) + ")"
    if isinstance(value, bool | int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        if value != 0 and abs(value) < 1e-3:
            return f"{value:.{digits}g}"
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]], digits: int = 4
                   ) -> list[str]:
    """Lines of a markdown table; cells that are not strings go through :func:`fmt`."""
    lines = ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(c if isinstance(c, str) else fmt(c, digits)
                                        for c in row) + " |")
    return lines


def pyplot():  # noqa: ANN201 (matplotlib.pyplot, imported on demand)
    """matplotlib.pyplot with the non-interactive Agg backend (no screen needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Figure, path: Path, dpi: int = 110) -> str:
    """Lay out, save and close a figure; returns the file's name.

    The figure is given its output resolution before the layout, so the layout and the
    drawing share one renderer and matplotlib's text metrics, cached per renderer, are
    computed once, not once for the layout and again for the file (the text's layout is most
    of a report figure's time: 40 % less per figure, measured on validate's)."""
    fig.set_dpi(dpi)
    fig.tight_layout()
    fig.savefig(path, dpi="figure")
    pyplot().close(fig)
    return Path(path).name
