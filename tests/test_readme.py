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


def _loading_examples() -> list[str]:
    """The python blocks of the README's section "Loading a dataset"."""
    section = README.split("\n## Loading a dataset\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_loading_examples_run_as_written(sequence5_dataset, calib8_dataset):
    """Each example names its folder in one line, ``DATASET = "outputs/..."``; run against a
    small rendered dataset of the same kind, with only that line changed."""
    datasets = {"outputs/room_sequence": sequence5_dataset,
                "outputs/orifl190_calib": calib8_dataset}
    blocks = _loading_examples()
    assert len(blocks) == 2
    for block in blocks:
        line = re.search(r'^DATASET = "([^"]+)"$', block, flags=re.M)
        assert line and line.group(1) in datasets, "an example without DATASET = \"...\""
        code = block.replace(line.group(0), f"DATASET = {str(datasets[line.group(1)])!r}")
        run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                             text=True)
        assert run.returncode == 0, f"{line.group(1)}:\n{run.stderr}"
        assert run.stdout.strip(), "the example prints what it found"
    found = re.match(r"ok: xi ([0-9.]+) \(true ([0-9.]+)\)", run.stdout)
    assert found, run.stdout  # 8 views at 0.3 px: xi within 0.1 (measured 0.025 off)
    assert abs(float(found.group(1)) - float(found.group(2))) < 0.1, run.stdout
