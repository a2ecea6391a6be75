"""``omnisynth fit``: placeholder until the model-equivalence module lands."""

from __future__ import annotations

import argparse


def add_fit_parser(sub) -> None:
    sub.add_parser("fit", help="fit the unified model to other fisheye mappings")


def run_fit(args: argparse.Namespace) -> int:
    raise NotImplementedError
