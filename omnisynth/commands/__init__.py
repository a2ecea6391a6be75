"""The ``omnisynth`` command line: one module per subcommand, each ``add_parser`` + ``run``.

A subcommand parses its flags, shows progress and returns an exit status; the work is done by
library functions. Errors in the user's input are reported as one line
``omnisynth: error: ...`` with exit status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import threading
from collections.abc import Sequence
from types import ModuleType
from typing import NoReturn

from omnisynth.commands.common import EXIT_INTERRUPTED, EXIT_USAGE
from omnisynth.core import interrupts
from omnisynth.core.reporting import one_line
from omnisynth.core.version import __version__

SUBCOMMANDS: dict[str, str | ModuleType] = {
    "render": "render", "validate": "validate", "motion": "motion", "fit": "fit",
    "navigate": "navigate", "verify": "verify", "export": "export", "camera": "camera",
    "benchmark": "benchmark", "view": "view", "pack": "pack", "calibrate": "calibrate",
    "twin": "twin"}
"""Subcommand -> its module in omnisynth.commands (a name, imported when needed: ``render``
does not pay for the validators' imports, 0.3-0.7 s)."""


def subcommand(name: str) -> ModuleType:
    """The module of subcommand ``name`` (imported on first use)."""
    module = SUBCOMMANDS[name]
    if isinstance(module, ModuleType):
        return module
    return importlib.import_module(f"omnisynth.commands.{module}")


class OneLineParser(argparse.ArgumentParser):
    """argparse whose usage errors are one line (``PROG: error: ...``, exit 2), no usage dump."""

    def error(self, message: str) -> NoReturn:
        """Print one line naming the problem and where to read the usage; exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parser(only: str | None = None) -> argparse.ArgumentParser:
    """The whole command line (every subcommand registered, or ``only`` that one)."""
    p = OneLineParser(
        prog="omnisynth", description="Synthetic fisheye datasets with exact ground truth for "
        "the unified sphere camera model, and validators of their calibration.")
    p.add_argument("--version", action="version", version=f"omnisynth {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for name in [only] if only else SUBCOMMANDS:
        subcommand(name).add_parser(sub)
    return p


def _user_errors() -> tuple[type[Exception], ...]:
    from omnisynth.core.locking import FolderLockedError
    from omnisynth.core.reporting import OutputFolderError
    from omnisynth.core.workers import WorkerSettingError
    from omnisynth.render.cameras import CameraParameterError
    from omnisynth.render.dataset_format import DatasetError
    from omnisynth.render.executors import ExecutorError
    from omnisynth.render.spec_fields import SpecError
    from omnisynth.render.targets import TargetError
    from omnisynth.validate.errors import ValidationError

    return (SpecError, CameraParameterError, TargetError, DatasetError, ValidationError,
            OutputFolderError, FolderLockedError, ExecutorError, WorkerSettingError)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one subcommand; returns its exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    named = next((a for a in argv if not a.startswith("-")), None)  # the subcommand, if first
    args = parser(named if named in SUBCOMMANDS else None).parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        interrupts.install()
    try:
        return subcommand(args.command).run(args)
    except _user_errors() as err:
        print(f"omnisynth: error: {one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError:
        print("omnisynth: error: out of memory (choose a smaller resolution or fewer frames)",
              file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:  # a disk or file error the command did not foresee: still one line
        where = f"{err.filename}: " if err.filename else ""
        print(f"omnisynth: error: {where}{err.strerror or one_line(err)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return _interrupted(args.command)
    except Exception:
        if interrupts.received():  # the interrupt, wrapped by the import it landed in
            return _interrupted(args.command)
        raise
    finally:
        from omnisynth.core import locking

        locking.release_all()
        workers = sys.modules.get("omnisynth.core.workers")  # only where a command used them
        if workers is not None:
            workers.shutdown()
        interrupts.uninstall()



def _interrupted(command: str) -> int:
    """The one line after a Ctrl-C (with the subcommand's INTERRUPTED_HINT); exit 130."""
    hint = getattr(subcommand(command), "INTERRUPTED_HINT", "")
    print(f"omnisynth: interrupted{'; ' + hint if hint else ''}", file=sys.stderr)
    return EXIT_INTERRUPTED


if __name__ == "__main__":
    raise SystemExit(main())
