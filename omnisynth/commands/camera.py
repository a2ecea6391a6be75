"""``omnisynth camera show FILE`` and ``omnisynth camera convert FILE --to FORMAT --out OUT``:
a camera file of any format (:mod:`omnisynth.validate.models.camera_files`), shown with its model,
parameters, image size, field of view and its conversion error to every other model, or
written in another format, converting its model (:mod:`omnisynth.validate.models.conversion`) when
the format cannot hold it or ``--model`` asks."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from omnisynth.commands.common import resolution
from omnisynth.render.cameras import MODELS
from omnisynth.validate.models.camera_files import FORMATS

MAX_CONVERSION_PX = 0.5
"""Largest pixel difference over the image a conversion may leave (as for --result files)."""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``camera`` subcommand and its actions ``show`` and ``convert``."""
    c = sub.add_parser("camera", help="show a camera file of any format, or convert it to "
                                      "another format or camera model")
    actions = c.add_subparsers(dest="action", required=True, metavar="{show,convert}")
    s = actions.add_parser("show", help="print the camera's model, parameters, image size, "
                                        "field of view and its conversion error to every "
                                        "other model")
    s.add_argument("file", type=Path, metavar="FILE", help="camera file: " + _formats())
    _camera_flag(s)
    _size_flag(s)
    v = actions.add_parser("convert", help="write the camera(s) in another format, converting "
                                           "the model where the format cannot hold it")
    v.add_argument("file", type=Path, metavar="FILE", help="camera file: " + _formats())
    v.add_argument("--to", required=True, choices=list(FORMATS), metavar="FORMAT",
                   help="output format: " + ", ".join(FORMATS))
    v.add_argument("--out", required=True, type=Path, metavar="OUT", help="output file")
    _camera_flag(v)
    v.add_argument("--model", choices=list(MODELS), metavar="MODEL",
                   help="convert to this camera model: " + ", ".join(MODELS) + " (default: "
                        "keep the model, or the one FORMAT holds with the smallest error)")
    _size_flag(v)


def _formats() -> str:
    return "; ".join(f"{f.name} ({f.description})" for f in FORMATS.values())


def _camera_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", metavar="NAME",
                   help="the camera of a file holding several (Kalibr cam1, basalt cam1, ...)")


def _size_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--size", type=resolution, metavar="WxH",
                   help="image size of a file that states none (a file that states another "
                        "is refused)")


def _read(args: argparse.Namespace) -> Any:
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.camera_files import MAX_IMAGE_SIZE, read_camera_file

    if args.size is not None and not all(1 <= v <= MAX_IMAGE_SIZE for v in args.size):
        raise ValidationError(f"--size: width and height must be in [1, {MAX_IMAGE_SIZE}], "
                              f"got {args.size[0]}x{args.size[1]}")
    cf = read_camera_file(args.file, camera=args.camera, size=args.size, flag="FILE")
    if args.size is not None:
        for named in cf.cameras.values():
            if named.stated_size is not None and named.stated_size != tuple(args.size):
                raise ValidationError(
                    f"--size {args.size[0]}x{args.size[1]}: {args.file} states "
                    f"{named.stated_size[0]}x{named.stated_size[1]} for {named.name} (leave "
                    "--size out)")
    return cf


def _number(value: float) -> str:
    return repr(float(value))


def show(args: argparse.Namespace) -> int:
    """Print the camera, its field of view and its conversions to every other model."""
    from omnisynth.validate.models.conversion import conversions

    cf = _read(args)
    named = cf.camera(args.camera, where=f"FILE {args.file}")
    camera = named.camera
    others = [n for n in cf.names if n != named.name]
    fmt = FORMATS[cf.format]
    print(f"file: {cf.path} ({fmt.description})")
    print(f"camera: {named.name}" + (f" (the file also holds {', '.join(others)})"
                                     if others else ""))
    print(f"model: {camera.MODEL} ({type(camera).__name__})")
    how = "stated in the file" if named.stated_size is not None else "from --size"
    print(f"image size: {camera.width}x{camera.height} ({how})")
    print("parameters:")
    width = max(len(n) for n in camera.PARAMETER_NAMES)
    for name in camera.PARAMETER_NAMES:
        print(f"  {name:<{width}}  {_number(getattr(camera, name))}")
    fov, share = camera.seen_field_of_view()
    print(f"field of view: {fov:.2f} degrees (twice the widest valid pixel's ray angle; "
          f"{100 * share:.1f} % of the pixels lift validly; the model projects up to "
          f"{math.degrees(camera.max_theta):.2f} degrees off axis)")
    if named.pose is not None:
        t = named.pose[:3, 3]
        print(f"pose in the {cf.reference} frame: translation [{t[0]:.6g}, {t[1]:.6g}, "
              f"{t[2]:.6g}] m")
    results = conversions(camera)
    print("conversions to the other models (pixel difference over the image):")
    width = max(len(n) for n in results)
    for name, conv in results.items():
        if isinstance(conv, str):
            print(f"  {name:<{width}}  cannot: {conv}")
            continue
        how = "exact (closed form)" if conv.exact else f"fitted from {len(conv.starts)} starts"
        extra = (f", {100 * conv.uncovered:.3g} % of the rays not covered"
                 if conv.uncovered else "")
        print(f"  {name:<{width}}  {how}: mean {conv.mean_px:.3g} px, max {conv.max_px:.3g} px"
              f"{extra}")
    return 0


def _target(camera: Any, fmt: Any, model: str | None) -> Any:
    """The conversion ``convert`` applies to ``camera`` for ``fmt`` (None: keep it)."""
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.conversion import closed_form, convert

    targets = dict(fmt.targets)
    if model is not None:
        if model not in targets:
            raise ValidationError(f"--model {model}: {fmt.description} cannot hold {model} "
                                  f"(it holds {', '.join(targets)})")
        if model == camera.MODEL and fmt.holds(camera) is None:
            return None
        return convert(camera, model, fixed=targets[model])
    if fmt.holds(camera) is None:
        return None
    for name, fixed in fmt.targets:  # a closed form first: exact
        exact = closed_form(camera, name)
        if exact is not None and all(getattr(exact, k) == v for k, v in fixed.items()) \
                and fmt.holds(exact) is None:
            return convert(camera, name, fixed=fixed)
    best = None
    for name, fixed in fmt.targets:
        try:
            conv = convert(camera, name, fixed=fixed)
        except ValueError:
            continue
        if best is None or (conv.worst_px, conv.mean_px) < (best.worst_px, best.mean_px):
            best = conv
    if best is None:
        raise ValidationError(f"--to {fmt.name}: the {camera.MODEL} camera converts to none of "
                              f"the models {fmt.description} holds ({', '.join(targets)})")
    return best


def convert(args: argparse.Namespace) -> int:
    """Write OUT in FORMAT; print each camera's conversion."""
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.camera_files import NamedCamera, write_camera_file

    fmt = FORMATS[args.to]
    if args.out.is_dir():
        raise ValidationError(f"--out {args.out}: is a folder (give a file name)")
    if args.out.exists() and args.file.exists() and args.out.resolve() == args.file.resolve():
        raise ValidationError(f"--out {args.out}: is FILE itself (write to another file)")
    if not args.out.parent.is_dir():
        raise ValidationError(f"--out {args.out}: no such folder {args.out.parent}")
    cf = _read(args)
    if len(cf.cameras) > 1 and not fmt.several:
        raise ValidationError(f"FILE {args.file}: holds {len(cf.cameras)} cameras "
                              f"({', '.join(cf.cameras)}) and {fmt.description} one: choose "
                              "it with --camera NAME")
    out = []
    for named in cf.cameras.values():
        conv = _target(named.camera, fmt, args.model)
        if conv is None:
            print(f"{named.name}: {named.camera.MODEL}, kept ({fmt.description} holds it)")
            out.append(named)
            continue
        flag = f"--model {args.model}" if args.model else f"--to {fmt.name}"
        if conv.worst_px > MAX_CONVERSION_PX:
            raise ValidationError(f"{flag}: {named.name}'s {conv.source} camera converts to "
                                  f"{conv.camera.MODEL} {conv.shortfall(MAX_CONVERSION_PX)}")
        print(f"{named.name}: {conv.summary()}")
        out.append(NamedCamera(named.name, conv.camera, named.stated_size, named.pose))
    write_camera_file(args.out, fmt.name, out, cf.reference, cf.extras)
    print(f"wrote {args.out} ({fmt.description})")
    return 0


def run(args: argparse.Namespace) -> int:
    """``show`` or ``convert``."""
    return show(args) if args.action == "show" else convert(args)
