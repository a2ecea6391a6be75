"""mrcal .cameramodel: a Python dict literal (read by :func:`parse_literal`, a bounded reader of
Python literals: never eval, and never ``ast.literal_eval`` on the whole text, whose syntax
tree of a 4 MiB list took 2.1 GB) with
'lensmodel', 'intrinsics' ([fx, fy, cx, cy, distortion...]), 'extrinsics' (rt_cam_ref:
Rodrigues r, then t, reference -> camera) and 'imagersize' ([w, h]).

Checked against: dkogan/mrcal doc/cameramodels.org @01f2e06 and cameramodel.py (_write,
_read_into_self: the four required keys, the legacy spellings 'distortion_model' /
'lens_model' and the prefix DISTORTION_), doc/lensmodels.org @d1a57eb (the OPENCV models'
coefficient order, OpenCV's), doc/conventions.org @01f2e06 (rt), and the example
doc/data/figueroa-overpass-looking-S/opencv8-0.cameramodel @0a9943b (notes:
/tmp/research/issue10.md section 6).

Mapping (mrcal lensmodel -> omnisynth registry):

* LENSMODEL_PINHOLE [fx, fy, cx, cy] -> omnidir with xi = 0 (fu = fx, fv = fy, u0 = cx,
  v0 = cy);
* LENSMODEL_OPENCV4 [.., k1, k2, p1, p2] -> omnidir with xi = 0 and the same k1 k2 p1 p2 (the
  unified model's distortion is OpenCV's radtan);
* LENSMODEL_OPENCV5 [.., k1, k2, p1, p2, k3] and LENSMODEL_OPENCV8 [.., k1 k2 p1 p2 k3 k4 k5
  k6] -> pinhole_radtan8 (k4 = k5 = k6 = 0 for OPENCV5): the Mei model has no k3, and the
  rational pinhole is simple enough to be a registry model of its own (a closed-form
  projection, a Newton lift like the unified model's, cv2.projectPoints as its reference);
* LENSMODEL_SPLINED_STEREOGRAPHIC_order=O_Nx=X_Ny=Y_fov_x_deg=F [fx, fy, cx, cy, then 2 X Y
  spline values] -> :class:`MrcalFileCamera`, mrcal's own model: no registry model has it, so
  its ``project`` / ``unproject`` run mrcal (:mod:`omnisynth.validate.models.mrcal_bridge`;
  reading one where mrcal cannot run is refused, naming the install command). The
  configuration is checked first, since Debian's mrcal 2.2 aborts on an assertion otherwise
  (mrcal.c, _mrcal_precompute_lensmodel_data; measured): order 2 or 3, Nx and Ny at least 3
  for order 2 and 4 for order 3, and fov_x_deg > 0 (0 projects NaN);
* every other lens model (OPENCV12, CAHVOR, CAHVORE, STEREOGRAPHIC, LONLAT, LATLON) is refused
  by name.
"""

from __future__ import annotations

import ast
import math
import re
from pathlib import Path
from typing import Any

from omnisynth.core.geometry import invert
from omnisynth.render.cameras import CameraModelBase, PinholeRadtan8Camera, UnifiedCamera
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.camera_files.common import (
    NamedCamera,
    Parsed,
    ParsedCamera,
    brief,
    from_rt,
    numbers,
    shown,
    size,
    to_rt,
)
from omnisynth.validate.models.mrcal_bridge import MrcalCamera, unavailable_reason

NAME = "mrcal"
DESCRIPTION = "mrcal .cameramodel"
SEVERAL = False
TARGETS = (("pinhole_radtan8", {}), ("omnidir", {"xi": 0.0, "s": 0.0}))

LENSMODELS = {"LENSMODEL_PINHOLE": 0, "LENSMODEL_OPENCV4": 4, "LENSMODEL_OPENCV5": 5,
              "LENSMODEL_OPENCV8": 8}
REQUIRED = ("lensmodel", "intrinsics", "extrinsics", "imagersize")
SPLINED = re.compile(r"LENSMODEL_SPLINED_STEREOGRAPHIC_order=(\d+)_Nx=(\d+)_Ny=(\d+)"
                     r"_fov_x_deg=(\d+)")
SPLINED_MIN_KNOTS = {2: 3, 3: 4}
"""Spline order -> the fewest knots mrcal takes along x and along y."""
SPLINED_MAX_VALUES = 1_000_000
"""Most spline values a splined model may have (2 Nx Ny; mrcal's own are a few hundred)."""
MAX_LITERAL_VALUES = SPLINED_MAX_VALUES + 100_000
"""Most values (numbers, strings, lists, dicts) a .cameramodel may hold: the largest splined
model's intrinsics and room for the rest (a valid_intrinsics_region contour, the extrinsics;
``optimization_inputs`` is one bytes value)."""
MAX_LITERAL_DEPTH = 8
"""Deepest nesting of a .cameramodel's dicts and lists (mrcal writes 3: the dict, a list of
contour points, a point)."""


class MrcalFileCamera(MrcalCamera):
    """A camera of one of mrcal's own lens models read from a file (a .cameramodel or
    omnisynth JSON): :class:`~omnisynth.validate.models.mrcal_bridge.MrcalCamera`, whose
    ``project`` / ``unproject`` run mrcal, with the image helpers of the registry's cameras
    (``size``, ``pixel_grid``, ``in_image``: :class:`~omnisynth.render.cameras.CameraModelBase`'s
    own), so that the conversions, the projection difference and the field of view take it
    like any other camera."""

    size = CameraModelBase.size
    pixel_grid = CameraModelBase.pixel_grid
    in_image = CameraModelBase.in_image


def splined_values(lens: str) -> int:
    """How many intrinsics a splined lens model has: fx, fy, cx, cy and 2 Nx Ny spline values;
    a configuration mrcal refuses (or aborts on) is a ValidationError naming ``lensmodel``."""
    match = SPLINED.fullmatch(lens)
    if match is None:
        raise ValidationError(f"lensmodel: {shown(lens)} is not a splined model (expected "
                              "LENSMODEL_SPLINED_STEREOGRAPHIC_order=O_Nx=X_Ny=Y_fov_x_deg=F)")
    order, nx, ny, fov = map(int, match.groups())
    if order not in SPLINED_MIN_KNOTS:
        raise ValidationError(f"lensmodel: order={order}; mrcal's splines have order 2 or 3")
    least = SPLINED_MIN_KNOTS[order]
    if nx < least or ny < least:
        raise ValidationError(f"lensmodel: Nx={nx}, Ny={ny}; an order-{order} spline needs at "
                              f"least {least} knots along x and along y")
    if fov <= 0:
        raise ValidationError(f"lensmodel: fov_x_deg={fov}; must be > 0 degrees")
    if 2 * nx * ny > SPLINED_MAX_VALUES:
        raise ValidationError(f"lensmodel: Nx={nx}, Ny={ny}; at most {SPLINED_MAX_VALUES} "
                              "spline values (2 Nx Ny)")
    return 4 + 2 * nx * ny


def mrcal_camera(lens: str, intrinsics: list[float], width: int, height: int,
                 rt: list[float] | None = None) -> MrcalFileCamera:
    """The :class:`MrcalFileCamera` of a splined lens model, its .cameramodel text written
    here (:func:`cameramodel_text`); refused where mrcal cannot run (one line with the install
    command)."""
    reason = unavailable_reason()
    if reason is not None:
        raise ValidationError(f"lensmodel {lens}: its projection needs mrcal ({reason})")
    text = cameramodel_text(lens, intrinsics, rt or [0.0] * 6, (width, height))
    return MrcalFileCamera(width, height, lens, tuple(float(v) for v in intrinsics), text)


def detect(text: str, path: Path) -> bool:
    return path.suffix.lower() == ".cameramodel" or (
        "'lensmodel'" in text or '"lensmodel"' in text or "'distortion_model'" in text
        or "'lens_model'" in text)


class LiteralError(ValueError):
    """Text that :func:`parse_literal` does not read; the message says where and why."""


_TOKEN = re.compile(r"""
    (?P<skip>(?:[ \t\r\n\f]+|\#[^\n]*|\\\n)+)
  | (?P<string>(?:[rRbBuU]|[bB][rR]|[rR][bB])?
        (?:'{3}[^\\]*?(?:\\.[^\\]*?)*?'{3}|"{3}[^\\]*?(?:\\.[^\\]*?)*?"{3}
          |'[^\\'\n]*(?:\\.[^\\'\n]*)*'|"[^\\"\n]*(?:\\.[^\\"\n]*)*"))
  | (?P<number>0[xXoObB][0-9a-fA-F_]+
        |(?:[0-9][0-9_]*\.?[0-9_]*|\.[0-9][0-9_]*)(?:[eE][+-]?[0-9][0-9_]*)?[jJ]?)
  | (?P<name>[A-Za-z_][A-Za-z_0-9]*)
  | (?P<op>[\[\](){}:,+-])
""", re.VERBOSE | re.DOTALL)
"""One token of a Python literal: blanks and comments (skipped), a string or bytes literal
(prefix, quotes, escapes), a number, a name, an operator."""
_CLOSE = {"[": "]", "(": ")", "{": "}"}
_NAMES = {"True": True, "False": False, "None": None}
_END = ("end", "", 0)
Token = tuple[str, str, int]
"""(kind: a group of :data:`_TOKEN` or "end", its text, its offset in the text)."""


def parse_literal(text: str, max_values: int = MAX_LITERAL_VALUES,
                  max_depth: int = MAX_LITERAL_DEPTH) -> Any:
    """The Python literal of ``text`` (dicts, lists, tuples, strings and bytes, numbers with a
    sign, True, False, None: what ``ast.literal_eval`` reads, less sets and complex numbers),
    read token by token (:data:`_TOKEN`), so the work and memory are those of the value
    itself: at most ``max_values`` values, ``max_depth`` levels, else LiteralError."""
    return _LiteralReader(text, max_values, max_depth).document()


class _LiteralReader:
    """The recursive descent of :func:`parse_literal` over one text's tokens."""

    def __init__(self, text: str, max_values: int, max_depth: int) -> None:
        self._text = text
        self._pos = 0
        self._ahead: Token | None = None
        self._count = 0
        self._max_values = max_values
        self._max_depth = max_depth

    def document(self) -> Any:
        """The text's one value, nothing after it."""
        result = self._value(self._next(), 0)
        rest = self._next()
        if rest[0] != "end":
            raise LiteralError(f"more after the value ({self._line(rest)})")
        return result

    def _next(self) -> Token:
        if self._ahead is not None:
            tok, self._ahead = self._ahead, None
            return tok
        while True:
            if self._pos >= len(self._text):
                return _END
            match = _TOKEN.match(self._text, self._pos)
            if match is None:
                raise LiteralError(f"unexpected {shown(self._text[self._pos:self._pos + 10])} "
                                   f"({self._line(('', '', self._pos))})")
            self._pos = match.end()
            if match.lastgroup != "skip":
                return match.lastgroup, match.group(), match.start()

    def _peek(self) -> Token:
        if self._ahead is None:
            self._ahead = self._next()
        return self._ahead

    def _line(self, tok: Token) -> str:
        return f"line {self._text.count(chr(10), 0, tok[2]) + 1}"

    def _value(self, tok: Token, depth: int) -> Any:
        kind, word, _ = tok
        self._count += 1
        if self._count > self._max_values:
            raise LiteralError(f"more than {self._max_values} values ({self._line(tok)})")
        if kind == "op" and word in _CLOSE:
            if depth >= self._max_depth:
                raise LiteralError(f"nested more than {self._max_depth} deep "
                                   f"({self._line(tok)})")
            return self._collection(word, depth + 1)
        if kind == "op" and word in ("+", "-"):
            tok = self._next()
            if tok[0] != "number":
                raise LiteralError(f"a sign {word!r} before no number ({self._line(tok)})")
            number = self._number(tok)
            return -number if word == "-" else number
        if kind == "number":
            return self._number(tok)
        if kind == "string":
            out = self._string(tok)
            while self._peek()[0] == "string":  # 'a' 'b': implicit concatenation
                more = self._string(self._next())
                if type(more) is not type(out):
                    raise LiteralError(f"bytes beside a string ({self._line(tok)})")
                out += more
            return out
        if kind == "name" and word in _NAMES:
            return _NAMES[word]
        if kind == "end":
            raise LiteralError("the text ends inside the value")
        raise LiteralError(f"unexpected {shown(word, 20)} ({self._line(tok)})")

    def _collection(self, opening: str, depth: int) -> Any:
        closing = _CLOSE[opening]
        items: list[Any] = []
        pairs: dict[Any, Any] = {}
        comma = False
        while True:
            tok = self._next()
            if tok[:2] == ("op", closing):
                break
            item = self._value(tok, depth)
            if opening == "{":
                colon = self._next()
                if colon[0] == "end":
                    raise LiteralError("the text ends inside the value")
                if colon[:2] != ("op", ":"):
                    raise LiteralError(f"expected ':' after a dict key ({self._line(colon)})")
                if isinstance(item, list | dict):
                    raise LiteralError(f"a dict key that is a list or dict ({self._line(tok)})")
                pairs[item] = self._value(self._next(), depth)
            else:
                items.append(item)
            sep = self._next()
            if sep[:2] == ("op", closing):
                break
            if sep[0] == "end":
                raise LiteralError("the text ends inside the value")
            if sep[:2] != ("op", ","):
                raise LiteralError(f"expected ',' or {closing!r}, got {shown(sep[1], 20)} "
                                   f"({self._line(sep)})")
            comma = True
        if opening == "{":
            return pairs
        if opening == "(":
            return items[0] if len(items) == 1 and not comma else tuple(items)
        return items

    def _number(self, tok: Token) -> int | float:
        """A number token's value (int() refuses more than 4300 digits: Python's own
        limit)."""
        digits = tok[1].replace("_", "").lower()
        try:
            if digits.endswith("j"):
                raise ValueError("a complex number")
            if digits[:2] in ("0x", "0o", "0b"):
                return int(digits, 0)
            return float(digits) if "." in digits or "e" in digits else int(digits)
        except ValueError as err:
            raise LiteralError(f"not a number ({brief(str(err), 50)}, {self._line(tok)})"
                               ) from None

    def _string(self, tok: Token) -> str | bytes:
        """A string token's value: ``ast.literal_eval`` of that one token (its size, no
        more)."""
        try:
            out = ast.literal_eval(tok[1])
        except (ValueError, SyntaxError):  # a bad escape
            raise LiteralError(f"not a plain string ({self._line(tok)})") from None
        if not isinstance(out, str | bytes):
            raise LiteralError(f"not a plain string ({self._line(tok)})")
        return out


def read(text: str, path: Path) -> Parsed:
    try:
        data = parse_literal(text)
    except LiteralError as err:
        raise ValidationError(f"not a mrcal .cameramodel (a Python dict literal; {err})"
                              ) from None
    if not isinstance(data, dict):
        raise ValidationError(f"not a mrcal .cameramodel (expected a dict, got "
                              f"{type(data).__name__})")
    for old in ("distortion_model", "lens_model"):  # mrcal's legacy spellings
        if old in data and "lensmodel" not in data:
            data["lensmodel"] = data.pop(old)
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise ValidationError(f"missing {', '.join(map(repr, missing))} (mrcal needs "
                              f"{', '.join(map(repr, REQUIRED))})")
    lens = data["lensmodel"]
    if isinstance(lens, str) and lens.startswith("DISTORTION_"):
        lens = "LENSMODEL_" + lens.removeprefix("DISTORTION_")
    splined = isinstance(lens, str) and lens.startswith("LENSMODEL_SPLINED_STEREOGRAPHIC")
    if lens not in LENSMODELS and not splined:
        named = repr(lens) if isinstance(lens, str) and len(lens) < 200 else shown(lens)
        raise ValidationError(
            f"lensmodel: {named} is not supported (omnisynth reads "
            f"{', '.join(LENSMODELS)} and LENSMODEL_SPLINED_STEREOGRAPHIC_...; OPENCV12's "
            "thin-prism terms, CAHVOR(E), the stereographic and lon/lat models have no "
            "registry model)")
    n = splined_values(lens) if splined else 4 + LENSMODELS[lens]
    extra = (f" and {n - 4} spline values" if splined else
             f" and {n - 4} distortion values" if n > 4 else "")
    values = numbers(data["intrinsics"], "intrinsics", n, f" (fx, fy, cx, cy{extra} for {lens})")
    rt = numbers(data["extrinsics"], "extrinsics", 6, " (rt_cam_ref: r, then t)")
    res = data["imagersize"]
    if not isinstance(res, list) or len(res) != 2:
        raise ValidationError(f"imagersize: expected [width, height], got {shown(res)}")
    stated = size(*res, ("imagersize[0]", "imagersize[1]"))
    fx, fy, cx, cy, *k = values
    held = f"lensmodel {lens}: intrinsics fx, fy, cx, cy" + (
        f" and {n - 4} spline values" if splined else
        f", {', '.join(OPENCV_NAMES[:len(k)])}" if k else "")

    def factory(w: int, h: int) -> CameraModelBase:
        if splined:
            return mrcal_camera(lens, values, w, h, rt)
        if len(k) in (0, 4):
            d = k or [0.0, 0.0, 0.0, 0.0]
            return UnifiedCamera(width=w, height=h, fu=fx, fv=fy, u0=cx, v0=cy, xi=0.0,
                                 k1=d[0], k2=d[1], p1=d[2], p2=d[3])
        return PinholeRadtan8Camera(w, h, fx, fy, cx, cy, *k)

    return Parsed([ParsedCamera("camera", factory, stated, invert(from_rt(rt)), held)], "ref")


OPENCV_NAMES = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
"""mrcal's OPENCV distortion values in their order (OpenCV's)."""


def holds(camera: CameraModelBase | MrcalCamera) -> str | None:
    if isinstance(camera, PinholeRadtan8Camera | MrcalCamera):
        return None
    if isinstance(camera, UnifiedCamera) and camera.xi == 0.0 and camera.s == 0.0:
        return None
    if isinstance(camera, UnifiedCamera):
        return "mrcal's OPENCV models are pinholes: xi and s must be 0"
    return f"mrcal holds pinholes with OpenCV's distortion here, not {camera.MODEL}"


def _literal(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_literal(v) for v in value) + ",]"
    return repr(value)


def cameramodel_text(lens: str, intrinsics: list[float], rt: list[float],
                     imagersize: tuple[int, int]) -> str:
    """A .cameramodel (a Python dict literal, as mrcal writes it) of a lens model, its
    intrinsics, rt_cam_ref and image size; floats with all their digits (read back
    exactly)."""
    rt = [0.0 if v == 0.0 else float(v) for v in rt]
    if not all(math.isfinite(v) for v in rt):
        raise ValidationError("extrinsics: not finite")
    return "\n".join([
        "# written by omnisynth camera convert",
        "{",
        f"    'lensmodel':  {lens!r},",
        "",
        "    # intrinsics are fx,fy,cx,cy,distortion0,distortion1,....",
        f"    'intrinsics': {_literal([float(v) for v in intrinsics])},",
        "",
        "    # extrinsics are rt_fromref",
        f"    'extrinsics': {_literal(rt)},",
        "",
        f"    'imagersize': {_literal([int(imagersize[0]), int(imagersize[1])])},",
        "}",
        ""])


def write(cameras: list[NamedCamera], reference: str | None, extras: dict) -> str:
    named = cameras[0]
    camera = named.camera
    reason = holds(camera)
    if reason is not None:
        raise ValidationError(reason)
    rt = [0.0] * 6 if named.pose is None else to_rt(invert(named.pose))
    if isinstance(camera, MrcalCamera):  # mrcal's own model: its lens model and intrinsics
        return cameramodel_text(camera.lensmodel, list(camera.intrinsics), rt,
                                (camera.width, camera.height))
    p = [float(v) for v in camera.params()]
    if isinstance(camera, UnifiedCamera):
        core = [camera.fu, camera.fv, camera.u0, camera.v0]
        lens, intrinsics = (("LENSMODEL_OPENCV4", core + camera.D.tolist())
                            if camera.has_distortion else ("LENSMODEL_PINHOLE", core))
    elif not any(p[9:]):
        lens, intrinsics = "LENSMODEL_OPENCV5", p[:9]
    else:
        lens, intrinsics = "LENSMODEL_OPENCV8", p
    return cameramodel_text(lens, intrinsics, rt, (camera.width, camera.height))

