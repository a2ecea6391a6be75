"""``omnisynth validate``: placeholder wiring, filled in by the validate modules."""

from __future__ import annotations

import argparse


def add_validate_parser(sub) -> None:
    v = sub.add_parser("validate", help="detect, calibrate and compare a dataset with its truth")
    v.add_argument("dataset")


def run_validate(args: argparse.Namespace) -> int:
    raise NotImplementedError
