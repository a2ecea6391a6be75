"""``omnisynth fit``: the unified model fitted to other fisheye mappings (the paper's Section
IV-B, Tables I and II, Fig. 5 and 6), and conversions of a camera to ucm, Kannala-Brandt and
double sphere."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``fit`` subcommand's arguments."""
    f = sub.add_parser("fit", help="fit the unified model to other fisheye mappings; convert "
                                   "a camera to ucm / Kannala-Brandt / double sphere")
    f.add_argument("--out", type=Path, default=Path("outputs/fit"), metavar="DIR",
                   help="output folder (default: outputs/fit)")
    f.add_argument("--camera", type=Path, metavar="FILE",
                   help="camera to convert (a calibration file as for validate --result, or a "
                        "dataset folder or its dataset.json); default: the paper's ORIFL190-3")
    f.add_argument("--max-rp", type=float, default=3.0, metavar="R",
                   help="largest perspective radius of the T1 fits (f_p = 1 units; default 3)")


def _camera(path: Path | None) -> tuple[Any, str]:
    from omnisynth.render.cameras import ORIFL190
    from omnisynth.validate.data import load_dataset
    from omnisynth.validate.results import read_result

    if path is None:
        return ORIFL190, "ORIFL190-3 (the paper's calibration)"
    if path.name == "dataset.json" or path.is_dir():
        return load_dataset(path.parent if path.is_file() else path).camera, str(path)
    return read_result(path, 640, 480, flag="--camera"), str(path)


def run(args: argparse.Namespace) -> int:
    """Fit, convert, write fit.json, fit.md and the figures; print fit.md."""
    from omnisynth.reporting import prepare_output_folder
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.fit_report import fit_report

    if not args.max_rp > 0:
        raise ValidationError(f"--max-rp: must be > 0, got {args.max_rp}")
    out = prepare_output_folder(args.out)
    camera, source = _camera(args.camera)
    fit_report(out, camera, source, args.max_rp)
    print((out / "fit.md").read_text())
    return 0
