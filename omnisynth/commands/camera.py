"""``omnisynth camera show FILE`` and ``omnisynth camera convert FILE --to FORMAT --out OUT``:
a camera file of any format (:mod:`omnisynth.validate.models.camera_files`), shown with what
the file holds, its model, parameters, image size, field of view over the image circle
(:func:`circle_field_of_view`) and its conversion error to every other model, or written in
another format, converting its model (:mod:`omnisynth.validate.models.conversion`) when the
format cannot hold it or ``--model`` asks."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.commands.common import resolution
from omnisynth.render.cameras import MODELS
from omnisynth.validate.models.camera_files import FORMATS

MAX_CONVERSION_PX = 0.5
"""Largest pixel difference over the image a conversion may leave (as for --result files)."""
FOV_PIXELS = 200_000
"""About how many pixels the field of view is measured on (every ``round(sqrt(W H /
FOV_PIXELS))``-th pixel, as ``CameraModelBase.seen_field_of_view``), plus every border pixel."""


@dataclass(frozen=True)
class FieldOfView:
    """A camera's field of view over its image circle and over the whole image (degrees)."""

    circle_deg: float  # 2 max theta over the valid pixels inside the image circle
    over: str  # what the image circle was taken to be, in words
    whole_deg: float  # 2 max theta over every valid pixel of the image
    share: float  # share of the image's pixels that lift validly


def circle_field_of_view(camera: Any, max_pixels: int = FOV_PIXELS) -> FieldOfView:
    """The field of view over the image circle: twice the largest off-axis angle theta =
    acos(z) of the unit ray of a valid pixel inside the circle, where the circle is

    * the model's own valid region, where it ends inside the image (some border pixel does not
      lift: a unified camera with xi > 1, ucm / eucm / ds with their circle; the image's edges
      may cut it), so that pixels beyond it, black in the image, never count;
    * else, since every pixel lifts and the model does not say where the lens's circle ends
      (kb4, the pinhole models), the largest circle about the principal point c = project((0,
      0, 1)) inside the image, |p - c| <= min(c_u + 0.5, W - 0.5 - c_u, c_v + 0.5, H - 0.5 -
      c_v) pixels: the circle of a fisheye whose circle fits inside the image, without the
      corners it leaves black;
    * the whole image where the optical axis does not project into it.

    Also the whole image's figure (every valid pixel, corners included: what
    ``CameraModelBase.seen_field_of_view`` gives). Any camera with ``width``, ``height``,
    ``project`` and ``unproject`` (an mrcal model's run mrcal once each)."""
    from omnisynth.validate.metrics.compare import pixel_grid

    w, h = camera.width, camera.height
    step = max(1, round(math.sqrt(w * h / max_pixels)))
    grid = pixel_grid(camera, step)
    us, vs = np.arange(w, dtype=float), np.arange(h, dtype=float)
    border = np.concatenate([np.stack([us, np.zeros_like(us)], -1),
                             np.stack([us, np.full_like(us, h - 1)], -1),
                             np.stack([np.zeros_like(vs), vs], -1),
                             np.stack([np.full_like(vs, w - 1), vs], -1)])
    rays, valid = camera.unproject(np.concatenate([grid, border]))
    theta = np.degrees(np.arccos(np.clip(np.nan_to_num(rays[:, 2], nan=1.0), -1.0, 1.0)))
    grid_valid, border_valid = valid[:len(grid)], valid[len(grid):]
    theta = theta[:len(grid)]
    if not grid_valid.any():
        return FieldOfView(0.0, "no pixel lifts to a ray", 0.0, 0.0)
    whole = 2.0 * float(theta[grid_valid].max())
    share = float(grid_valid.mean())
    if not border_valid.all():
        where = "cut by the image's edges" if border_valid.any() else "wholly inside the image"
        return FieldOfView(whole, f"the pixels the model lifts, {where}", whole, share)
    centre, ok = camera.project(np.array([[0.0, 0.0, 1.0]]))
    cu, cv = (float(v) for v in centre[0])
    radius = min(cu + 0.5, w - 0.5 - cu, cv + 0.5, h - 0.5 - cv) if ok[0] else -1.0
    inside = grid_valid & (np.hypot(grid[:, 0] - cu, grid[:, 1] - cv) <= radius)
    if not inside.any():
        return FieldOfView(whole, "the whole image: every pixel lifts and the optical axis "
                                  "projects outside it", whole, share)
    return FieldOfView(2.0 * float(theta[inside].max()),
                       f"the largest circle about the principal point ({cu:.1f}, {cv:.1f}) "
                       f"inside the image, radius {radius:.1f} px: every pixel lifts, so the "
                       "model does not bound the lens's circle; corners outside it excluded",
                       whole, share)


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
                   help="the camera of a file holding several (Kalibr cam1, basalt cam1, an "
                        "OpenCV stereo pair's left or right, also called 1 or 2, ...)")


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


def _held(named: Any) -> str:
    """What the file holds for the camera: the reader's words, else the model's parameter
    names (an mrcal model: its lens model)."""
    if named.held:
        return named.held
    camera = named.camera
    names = getattr(camera, "PARAMETER_NAMES", None)
    if names is None:
        return f"model {camera.MODEL}, lensmodel {camera.lensmodel}"
    return f"model {camera.MODEL}: {', '.join(names)}"


def _parameters(camera: Any) -> list[tuple[str, str]]:
    """(name, value) of the camera's parameters; an mrcal model's lens model, core fx, fy,
    cx, cy and the number of the values that follow (a spline's hundreds are not listed)."""
    names = getattr(camera, "PARAMETER_NAMES", None)
    if names is not None:
        return [(name, _number(getattr(camera, name))) for name in names]
    rest = len(camera.intrinsics) - 4
    return [("lensmodel", camera.lensmodel),
            *((k, _number(v)) for k, v in camera.core.items()),
            ("others", f"{rest} values (not listed)")]


def show(args: argparse.Namespace) -> int:
    """Print what the file holds, the camera, its field of view and its conversions to every
    other model."""
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.mrcal_bridge import MrcalError, MrcalUnavailableError

    cf = _read(args)
    named = cf.camera(args.camera, where=f"FILE {args.file}")
    try:
        _show(cf, named)
    except (MrcalError, MrcalUnavailableError) as err:
        raise ValidationError(f"FILE {args.file}: mrcal failed to project {named.name} "
                              f"({err})") from None
    return 0


def _show(cf: Any, named: Any) -> None:
    from omnisynth.validate.models.conversion import conversions

    camera = named.camera
    others = [n for n in cf.names if n != named.name]
    fmt = FORMATS[cf.format]
    print(f"file: {cf.path} ({fmt.description})")
    print(f"camera: {named.name}" + (f" (the file also holds {cf.choices(others)})"
                                     if others else ""))
    print(f"holds: {_held(named)}")
    print(f"model: {camera.MODEL} ({type(camera).__name__})")
    how = "stated in the file" if named.stated_size is not None else "from --size"
    print(f"image size: {camera.width}x{camera.height} ({how})")
    print("parameters:")
    rows = _parameters(camera)
    width = max(len(n) for n, _ in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    fov = circle_field_of_view(camera)
    limit = (f"; the model projects up to {math.degrees(camera.max_theta):.2f} degrees off "
             "axis" if hasattr(camera, "max_theta") else "")
    print(f"field of view: {fov.circle_deg:.2f} degrees over the image circle (twice the "
          f"widest ray angle of a valid pixel inside it; the circle: {fov.over})")
    print(f"field of view over the whole image: {fov.whole_deg:.2f} degrees (every valid "
          f"pixel, corners included; {100 * fov.share:.1f} % of the pixels lift validly"
          f"{limit})")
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


def _target(camera: Any, fmt: Any, model: str | None) -> Any:
    """The conversion ``convert`` applies to ``camera`` for ``fmt`` (None: keep it)."""
    from omnisynth.validate.models.format_conversion import conversion_for

    return conversion_for(camera, fmt, model)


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
