"""The README says what the command line does: its usage blocks are ``--help``'s usage, its
example commands parse, and its import lines work; the folders are only importable as
omnisynth's sub-packages."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys

import pytest

from omnisynth.commands import SUBCOMMANDS, parser
from tests.conftest import ROOT

README = (ROOT / "README.md").read_text()


def _squash(text: str) -> str:
    return " ".join(text.split())


def _usage(command: str) -> str:
    sub = parser()._subparsers._group_actions[0].choices[command]
    return _squash(sub.format_usage())


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_usage_is_in_the_readme(command):
    assert _usage(command) in _squash(README), f"README lacks `{_usage(command)}`"


def _readme_commands() -> list[list[str]]:
    """Every ``.venv/bin/omnisynth ...`` line of the README's shell blocks, split at && too."""
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", README, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                words = shlex.split(part, comments=True)
                if words and words[0] == ".venv/bin/omnisynth":
                    commands.append(words[1:])
    return commands


def test_the_readme_has_example_commands_for_every_subcommand():
    assert {c[0] for c in _readme_commands()} == set(SUBCOMMANDS)


@pytest.mark.parametrize("words", _readme_commands(), ids=lambda w: " ".join(w[:3]))
def test_every_readme_command_parses(words):
    args = parser().parse_args(words)  # argparse exits (SystemExit) on an unknown flag
    assert args.command == words[0]


def test_the_folders_import_only_as_omnisynth_subpackages():
    for name in ("render", "validate"):
        run = subprocess.run([sys.executable, "-c", f"import {name}"], cwd=ROOT,
                             capture_output=True, text=True)
        assert run.returncode != 0 and f"import omnisynth.{name}" in run.stderr, run.stderr
    ok = subprocess.run([sys.executable, "-c", "from omnisynth import render, validate"],
                        cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
