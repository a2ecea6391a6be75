"""``omnisynth fit``: the unified model fitted to other fisheye mappings (the paper's Section
IV-B, Tables I and II, Fig. 5 and 6), and conversions of a camera to ucm, Kannala-Brandt and
double sphere."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from omnisynth.commands.common import resolution

MAX_RP = 100.0
"""Largest accepted --max-rp (theta up to 89.4 degrees; beyond, the T1 mappings overflow)."""
INTERRUPTED_HINT = "nothing was written (the output folder appears only when complete)"
"""What the one line after a Ctrl-C adds (omnisynth.commands.main)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``fit`` subcommand's arguments."""
    f = sub.add_parser("fit", help="fit the unified model to other fisheye mappings; convert "
                                   "a camera to ucm / Kannala-Brandt / double sphere")
    f.add_argument("--out", type=Path, default=Path("outputs/fit"), metavar="DIR",
                   help="output folder (default: outputs/fit; written whole: staged, then "
                        "renamed)")
    f.add_argument("--overwrite", action="store_true",
                   help="replace an existing output folder that is not empty")
    f.add_argument("--camera", type=Path, metavar="FILE",
                   help="camera to convert (a calibration file as for validate --result, or a "
                        "dataset folder or its dataset.json); default: the paper's ORIFL190-3")
    f.add_argument("--resolution", type=resolution, metavar="WxH",
                   help="image size of --camera: needed when its file states none; a file "
                        "or dataset of another size is refused")
    f.add_argument("--max-rp", type=float, default=3.0, metavar="R",
                   help=f"largest perspective radius of the T1 fits (f_p = 1 units; in "
                        f"(0, {MAX_RP:g}]; default 3)")


def _camera(path: Path | None, size: tuple[int, int] | None) -> tuple[Any, str]:
    """The camera to convert; a file without an image size needs ``size`` (--resolution), and
    one whose size differs from it is refused."""
    from omnisynth.render.cameras import ORIFL190
    from omnisynth.validate.dataset.load import load_dataset
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.results import read_calibration

    if path is None:
        camera, source = ORIFL190, "ORIFL190-3 (the paper's calibration)"
    elif path.name == "dataset.json" or path.is_dir():
        try:
            camera = load_dataset(path.parent if path.is_file() else path).camera
        except ValidationError as err:
            raise ValidationError(f"--camera {path}: {err}") from None
        source = str(path)
    else:
        camera, stated = read_calibration(path, "--camera", size or ORIFL190.size)
        if stated is None and size is None:
            raise ValidationError(f"--camera {path}: has no image size; pass --resolution WxH")
        source = str(path)
    if size is not None and camera.size != size:
        raise ValidationError(f"--resolution {size[0]}x{size[1]}: {source} is calibrated for "
                              f"{camera.width}x{camera.height} images (leave --resolution out)")
    return camera, source


def run(args: argparse.Namespace) -> int:
    """Fit, convert, write fit.json, fit.md and the figures; print fit.md."""
    from omnisynth.core.reporting import check_apart
    from omnisynth.exports.staging import check_destination, staged_folder
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.results import MAX_IMAGE_SIZE
    from omnisynth.validate.report.fit import fit_report

    if not (math.isfinite(args.max_rp) and 0 < args.max_rp <= MAX_RP):
        raise ValidationError(f"--max-rp: must be a number in (0, {MAX_RP:g}], got "
                              f"{args.max_rp}")
    if args.resolution is not None and not all(1 <= v <= MAX_IMAGE_SIZE for v in args.resolution):
        raise ValidationError(f"--resolution: width and height must be in [1, {MAX_IMAGE_SIZE}], "
                              f"got {args.resolution[0]}x{args.resolution[1]}")
    camera, source = _camera(args.camera, args.resolution)  # every input checked: then fit
    check_apart(args.out, [("--camera", args.camera)])
    check_destination(args.out, args.overwrite)
    with staged_folder(args.out, args.overwrite) as stage:
        fit_report(stage, camera, source, args.max_rp)
        text = (stage / "fit.md").read_text()
    print(text)
    return 0
