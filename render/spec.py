"""Dataset specifications (TOML) -> validated, typed settings.

A spec has these tables (see ``scenes/*.toml`` for complete examples)::

    name, description, seed          top-level keys
    [camera]                         one camera: model (a registry name, default
                                     "omnidir") and its fields (render.cameras), or
    [[cameras]]                      a rig: each a camera with name and T_rig_cam
                                     (render/spec_cameras.py); views are rig poses
    [render]                         spp, variant, max_depth
    [response]                       exposure, curve ("srgb" | "gamma" | "linear" |
                                     "measured" with curve_points), gamma, [response.noise]
                                     full_well, read_noise; the sensor's (each off unless
                                     given): exposure_s and sensitivity, gain,
                                     [response.bayer], [response.fixed_pattern],
                                     [response.auto_exposure] (render/response.py)
    [scene]                          environment (radiance), [scene.room], [[scene.lights]],
                                     mitsuba (a Mitsuba 3 scene file: its shapes, materials,
                                     emitters and textures, its sensors replaced by ours)
    [[targets]]                      id, type, border, position, rotation_deg (T_world_target,
                                     XYZ Euler) and the type's fields: "checkerboard"
                                     (default) inner_corners, square_size; "aprilgrid"
                                     (Kalibr) tag_cols, tag_rows, tag_size, tag_spacing,
                                     family; "charuco" (OpenCV) squares, square_size,
                                     marker_size, dictionary, legacy
    [views]                          mode = "around_target" (random, seeded), "list"
                                     ([[views.frames]] with origin/target/up look-at poses) or
                                     "motions" ([views.base] look-at, [[views.motions]]
                                     displacements in the base camera's frame) or
                                     "trajectory" (a sequence with timestamps: ``file``, a
                                     TUM trajectory, or [[views.waypoints]] interpolated at
                                     ``rate_hz``; render/trajectory.py)
    [dataset]                        license (SPDX), authors, description: what the dataset
                                     card (README.md) says; no pixel depends on it, so the
                                     run key leaves it out

Files a spec names (``scene.mitsuba``, ``views.file``) are relative to the spec's folder;
their sha256 (and text) go into :attr:`DatasetSpec.inputs`, so the run key changes with them
and a dataset carries what it was made from (``verify`` parses the spec with them). So do the
files a Mitsuba scene includes (text) or loads (meshes, textures: sha256 and size), under the
rules of render/mitsuba_file.py. Every one is read bounded (omnisynth.core.files: a regular
file, opened non-blocking, under a cap: MAX_SPEC_BYTES for the spec, MAX_INPUT_BYTES for text,
MAX_ASSET_BYTES and MAX_ASSETS_BYTES for what a scene loads), so a FIFO or a device is one
line naming the field, never a hang.

The loops a spec sets are bounded (views.count at most MAX_RANDOM_VIEWS, views.max_attempts
at most MAX_ATTEMPTS, a trajectory at most render.trajectory.MAX_FRAMES frames) and show
progress past a second or so of work (render.spec_fields.LoopProgress).

Every value is checked on load; an unknown key or a value outside its range raises
:class:`SpecError` naming the field (``views.distance``) and the allowed range.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.files import UnreadableFileError, read_text_capped, sha256_capped
from omnisynth.core.reporting import shown
from omnisynth.render.cameras import CameraModelBase
from omnisynth.render.lens import Lens
from omnisynth.render.mitsuba_file import file_head, read_scene_inputs
from omnisynth.render.spec_cameras import (
    TIMING_KEYS,
    check_timing,
    parse_camera,
    parse_rig,
    parse_timing,
)
from omnisynth.render.spec_fields import (
    SpecError,
    integer_field,
    number_field,
    rotation_xyz,
    take_table,
    vector_field,
)
from omnisynth.render.spec_imu import parse_imu
from omnisynth.render.spec_lens import LENS_KEY, parse_lens
from omnisynth.render.spec_types import (
    AUTO_EXPOSURE_STATISTICS,
    BAYER_OUTPUTS,
    BAYER_PATTERNS,
    AroundTargetViews,
    AutoExposure,
    Bayer,
    DatasetInfo,
    DatasetSpec,
    FixedPattern,
    Light,
    ListedViews,
    LookAt,
    Motion,
    MotionViews,
    NoiseModel,
    PlacedTarget,
    RenderSettings,
    Response,
    RigCamera,
    Room,
    SceneSettings,
    SensorResponse,
    TrajectoryViews,
    Waypoint,
)
from omnisynth.render.spline import NS_PER_S, fit_poses, fit_waypoints
from omnisynth.render.targets import AprilGrid, Charuco, Checkerboard, TargetError
from omnisynth.render.targets.aprilgrid import FAMILIES as APRILGRID_FAMILIES
from omnisynth.render.targets.deformation import parse_deformation
from omnisynth.render.trajectory import MAX_FRAMES, interpolate, read_tum

VARIANTS = ("llvm_ad_rgb", "cuda_ad_rgb", "scalar_rgb")
"""Mitsuba variants a dataset can be rendered with: RGB ones (the PNG and the EXR's R, G, B
layers need three channels; the mono variants render one)."""

MIN_VALID_FRACTION = 0.01
"""Smallest share of the image a camera's valid region may cover. Below it the image is all
but black (a focal length of 1e-9 px or xi = 1e6 shrink the image circle to under a pixel);
1 % is a disc of radius 31 px on a 640x480 image, far below any real lens."""
CURVES = ("srgb", "gamma", "linear", "measured")
MAX_PRNU = 0.2
"""Largest PRNU (relative sigma): the gain 1 + prnu z stays above 0.13 for every z of
render.response's normal table (|z| < 4.34)."""
MAX_RANDOM_VIEWS = 10_000
"""Most views ``views.mode = "around_target"`` may ask for: placing a view and computing its
truth take about 1 ms each here (10,000 views: about 12 s before the first frame, with
progress); a calibration uses 20 to 500 (before, 100,000 took a 171 s dry run)."""
MAX_ATTEMPTS = 1_000_000
"""Most ``views.max_attempts``: an attempt that fails costs about 0.3 ms here, so a spec whose
views can never fit gives up within about 5 minutes, with progress (1e12 spun for ever)."""
MAX_SPP = 65536
"""Most samples per pixel a spec or --spp may ask for (a 640x480 frame at 65536 spp takes
hours here; more is a typo)."""


def _range(value: Any, where: str, lo: float, hi: float) -> tuple[float, float]:
    a, b = vector_field(value, where, 2)
    if not (lo <= a <= b <= hi):
        raise SpecError(f"{where}: must be [min, max] with {lo} <= min <= max <= {hi}, "
                        f"got {list(value)}")
    return float(a), float(b)




def check_camera_usable(camera: CameraModelBase, where: str = "camera") -> float:
    """The share of the image inside the camera's valid region (the pixels it lifts to a ray);
    SpecError naming ``where`` when it is below MIN_VALID_FRACTION.

    The share is measured on a grid of at most about 200,000 pixel centres (every
    ``step``-th pixel), so a huge image is judged without allocating it.
    """
    step = max(1, math.ceil(math.sqrt(camera.width * camera.height / 200_000)))
    valid = camera.unproject(camera.pixel_grid(step))[1]
    fraction = float(valid.mean())
    if fraction < MIN_VALID_FRACTION:
        raise SpecError(
            f"{where}: only {100 * fraction:.3g} % of the {camera.width}x{camera.height} image "
            f"is inside the {camera.MODEL} model's valid region ({_parameters(camera)}); at "
            f"least {100 * MIN_VALID_FRACTION:g} % must be (check the focal lengths, xi and "
            "the distortion)")
    return fraction


def _parameters(camera: CameraModelBase, limit: int = 3) -> str:
    """The first ``limit`` parameters and any named xi, alpha or beta, as ``fu=870.6, ...``."""
    names = [n for k, n in enumerate(camera.PARAMETER_NAMES)
             if k < limit or n in ("xi", "alpha", "beta")]
    return ", ".join(f"{n}={getattr(camera, n):g}" for n in names)


MAX_SPEC_BYTES = 64 * 2**20
"""Largest spec file (TOML): a list of 100,000 look-at views is about 15 MB."""


def read_toml(path: str | Path) -> dict[str, Any]:
    """A spec file's tables; SpecError when it cannot be read (a regular file of at most
    MAX_SPEC_BYTES, read bounded: omnisynth.core.files), is not text or not TOML."""
    path = Path(path)
    try:
        text = read_text_capped(path, MAX_SPEC_BYTES)
    except UnreadableFileError as err:
        if "UTF-8" in str(err) or "NUL" in str(err):
            raise SpecError(f"spec {_display(path)}: not a text file ({err}; TOML is UTF-8 "
                            "text)") from None
        raise SpecError(f"spec: {_unreadable(path, err)}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"spec {_display(path)}: not valid TOML ({err})") from None
    except RecursionError:  # tomllib recurses into nested inline tables and arrays
        raise SpecError(f"spec {_display(path)}: not valid TOML (nested too deep)") from None


def load_spec(path: str | Path) -> DatasetSpec:
    """Read and validate a TOML spec file (the files it names are relative to its folder)."""
    spec = parse_spec(read_toml(path), base=Path(path).resolve().parent)  # absolute: workers
    return dataclasses.replace(spec, spec_file=Path(path).name)


MAX_INPUT_BYTES = 256 * 2**20
"""Largest text file a spec names (a Mitsuba scene file, a file it includes, a trajectory: a
million TUM lines are about 80 MB), and most text all of them may hold together: each is kept,
with its text, in dataset.json."""
MAX_ASSET_BYTES = 4 * 2**30
"""Largest file a Mitsuba scene loads (a mesh, a texture): hashed (streamed, never held in
memory here), while Mitsuba holds it whole, so a larger one would not fit a render machine."""
MAX_ASSETS_BYTES = 16 * 2**30
"""Most bytes all the files a scene loads may hold together (hashing 16 GiB takes about a
minute; Mitsuba would need more memory than the machines omnisynth renders on have)."""


def _unreadable(path: Path | str, err: UnreadableFileError) -> str:
    """``cannot read PATH (why)`` or ``cannot read PATH: why`` for a bounded reader's error."""
    why = str(err)
    if why.startswith("cannot be read "):
        return f"cannot read {_display(path)} {why.removeprefix('cannot be read ')}"
    return f"cannot read {_display(path)}: {why}"


def _display(path: Path | str) -> str:
    """A path for a message: as it is, or bounded (a name can be megabytes long)."""
    text = str(path)
    return text if len(text) <= 200 and text.isprintable() else shown(text, 200)


class Inputs:
    """The files a spec names: read from ``base`` (or taken from ``given``, a dataset's record
    of them, when a dataset is verified elsewhere) and recorded under their name relative to
    ``base``: text files with their text and sha256, the files a Mitsuba scene loads with their
    sha256, size and what names them (render/mitsuba_file.py)."""

    def __init__(self, base: Path | None, given: Mapping[str, Any] | None = None) -> None:
        self.base, self.given = base, given
        self.used: dict[str, dict[str, Any]] = {}
        self.text_bytes = self.asset_bytes = 0

    def _path(self, name: Any, where: str) -> Path:
        if not isinstance(name, str) or not name or "\x00" in name:
            raise SpecError(f"{where}: must be a file name (relative to the spec's folder, "
                            f"no NUL byte), got {shown(name)}")
        return (self.base or Path()) / name

    def text(self, name: Any, where: str) -> str:
        """The text of the file the spec names ``name`` at field ``where`` (a regular file of
        at most MAX_INPUT_BYTES, UTF-8, no NUL byte; all of them together at most
        MAX_INPUT_BYTES)."""
        path = self._path(name, where)
        if name in self.used and "text" in self.used[name]:
            return self.used[name]["text"]
        if self.given is not None:
            entry = self.given.get(name)
            if not isinstance(entry, Mapping) or not isinstance(entry.get("text"), str):
                raise SpecError(f"{where}: {shown(name)} is not among the dataset's inputs")
            text = entry["text"]
        else:
            try:
                text = read_text_capped(path, MAX_INPUT_BYTES - self.text_bytes)
            except UnreadableFileError as err:
                left = "" if not self.text_bytes else " (with the spec's other text files)"
                raise SpecError(f"{where}: {_unreadable(path, err)}{left}") from None
        self.text_bytes += len(text.encode())
        self.used[name] = {"sha256": hashlib.sha256(text.encode()).hexdigest(), "text": text}
        return text

    def asset(self, name: str, where: str, what: str, magic: tuple[bytes, ...] = ()) -> None:
        """Hash and record the file ``name`` a scene loads (a regular file of at most
        MAX_ASSET_BYTES, all of them at most MAX_ASSETS_BYTES; its first bytes one of
        ``magic`` when given). From a dataset's record: its entry, if it has one (a dataset
        rendered before scenes' files were recorded has none, and keeps its run key)."""
        path = self._path(name, where)
        if name in self.used:
            return
        if self.given is not None:
            entry = self.given.get(name)
            if entry is None:
                return
            if not (isinstance(entry, Mapping) and isinstance(entry.get("sha256"), str)
                    and re.fullmatch(r"[0-9a-f]{64}", entry["sha256"])):
                raise SpecError(f"{where}: the dataset's inputs entry for {shown(name)} must "
                                "hold its sha256")
            self.used[name] = dict(entry)
            return
        left = MAX_ASSETS_BYTES - self.asset_bytes
        try:
            digest, size = sha256_capped(path, min(MAX_ASSET_BYTES, left))
            if magic and not file_head(path, max(map(len, magic))).startswith(magic):
                kind = re.search(r'type="([^"]*)"', what)
                raise UnreadableFileError(
                    f"not a {kind.group(1) if kind else 'mesh'} file (it does not start with "
                    f"{magic[0]!r}); the file's bytes are not shown")
        except OSError as err:
            raise SpecError(f"{where}: cannot read {_display(path)} ({err.strerror})"
                            ) from None
        except UnreadableFileError as err:
            both = " (with the scene's other files)" if left < MAX_ASSET_BYTES else ""
            raise SpecError(f"{where}: {_unreadable(path, err)}{both}") from None
        self.asset_bytes += size
        self.used[name] = {"sha256": digest, "size": size, "what": what}

    def confined(self, name: str, folder: str, where: str) -> None:
        """SpecError unless file ``name`` resolves (symlinks followed) inside ``folder``
        (both relative to the spec's folder); a dataset's record is not checked on disk."""
        if self.given is not None:
            return
        root = ((self.base or Path()) / folder).resolve()
        try:
            target = self._path(name, where).resolve()
        except (OSError, RuntimeError) as err:  # a symlink loop
            raise SpecError(f"{where}: {_display(name)}: cannot be resolved ({err})") from None
        if not target.is_relative_to(root):
            raise SpecError(f"{where}: {_display(name)} resolves to {_display(target)}, "
                            f"outside the scene file's folder {_display(root)} (a symlink?); "
                            "every file a scene names must lie inside it")


def parse_spec(data: Mapping[str, Any], base: Path | None = None,
               inputs: Mapping[str, Any] | None = None) -> DatasetSpec:
    """Validate a spec's tables; file names are relative to ``base``, or taken from
    ``inputs`` (a dataset's ``inputs`` record) when given."""
    files = Inputs(base, inputs)
    top = take_table(data, "spec", {"name": ..., "description": "", "seed": 0, "camera": None,
                               "cameras": None, "render": {}, "response": {}, "scene": {},
                               "targets": [], "views": ..., "dataset": None, "imu": None})
    if not isinstance(top["name"], str) or not top["name"]:
        raise SpecError(f"spec.name: must be a non-empty string, got {top['name']!r}")
    if not isinstance(top["description"], str):
        raise SpecError(f"spec.description: must be a string, got {top['description']!r}")
    seed = integer_field(top["seed"], "spec.seed", 0)
    rig = None
    if (top["camera"] is None) == (top["cameras"] is None):
        raise SpecError("spec: needs either [camera] (one camera) or [[cameras]] (a rig), "
                        f"{'not both' if top['camera'] is not None else 'got neither'}")
    if top["camera"] is not None:
        camera = parse_camera(top["camera"], extra=(*TIMING_KEYS, LENS_KEY))
        check_camera_usable(camera)
        timing = parse_timing(top["camera"])
        lens = parse_lens(top["camera"])
    else:
        rig = parse_rig(top["cameras"])
        for k, member in enumerate(rig):
            check_camera_usable(member.camera, where=f"cameras[{k}]")
        camera = rig[0].camera
        timing = rig[0].timing
        lens = Lens()  # a rig's lenses are its cameras' own
    targets = parse_targets(top["targets"])
    views = _parse_views(top["views"], {t.board.id for t in targets}, files)
    scene = _parse_scene(top["scene"], files)
    check_timing(rig if rig is not None else (RigCamera(name="", camera=camera, timing=timing),),
                 views)
    return DatasetSpec(
        name=top["name"], description=top["description"], seed=seed, camera=camera,
        render=_parse_render(top["render"]), response=_parse_response(top["response"]),
        scene=scene, targets=targets, views=views, source=dict(data),
        inputs=files.used, base=base,
        info=None if top["dataset"] is None else parse_dataset_info(top["dataset"]), rig=rig,
        imu=None if top["imu"] is None else parse_imu(top["imu"], views, rig),
        camera_timing=timing, camera_lens=lens)


MAX_CARD_TEXT = 200
"""Longest licence expression or author name (characters): one line of the dataset card."""
MAX_AUTHORS = 100
MAX_DESCRIPTION = 20000
"""Longest ``dataset.description`` (characters): a few paragraphs of the card."""
_LICENSE_TOKEN = re.compile(r"\(|\)|[^\s()]+")
_LICENSE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9.+-]*(:[A-Za-z0-9][A-Za-z0-9.+-]*)?$")
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")


def parse_dataset_info(table: Any) -> DatasetInfo:
    """The ``[dataset]`` table: ``license`` (an SPDX license expression), ``authors`` (a list
    of names), ``description`` (text, may span lines); every field checked."""
    t = take_table(table, "dataset", {"license": None, "authors": [], "description": ""})
    license_ = t["license"]
    if license_ is not None:
        license_ = _one_line_text(license_, "dataset.license", "an SPDX license expression "
                                  "such as 'CC-BY-4.0' or 'MIT OR Apache-2.0'")
        if not _is_license_expression(license_):
            raise SpecError(f"dataset.license: must be an SPDX license expression such as "
                            f"'CC-BY-4.0', 'CC0-1.0' or 'MIT OR Apache-2.0' (identifiers joined "
                            f"by AND, OR, WITH and parentheses), got {license_!r}")
    authors = t["authors"]
    if not isinstance(authors, list) or len(authors) > MAX_AUTHORS:
        raise SpecError(f"dataset.authors: must be a list of at most {MAX_AUTHORS} names "
                        f"(strings), got {shown(authors)}")
    names = tuple(_one_line_text(a, f"dataset.authors[{k}]", "a name")
                  for k, a in enumerate(authors))
    description = t["description"]
    if (not isinstance(description, str) or len(description) > MAX_DESCRIPTION
            or _CONTROL.search(description)):
        raise SpecError(f"dataset.description: must be text of at most {MAX_DESCRIPTION} "
                        f"characters (line breaks allowed, no other control characters), got "
                        f"{shown(description)}")
    return DatasetInfo(license=license_, authors=names, description=description.strip())


def _one_line_text(value: Any, where: str, what: str) -> str:
    """A non-empty one-line string of at most MAX_CARD_TEXT characters."""
    if (not isinstance(value, str) or not value.strip() or len(value) > MAX_CARD_TEXT
            or "\n" in value or _CONTROL.search(value)):
        raise SpecError(f"{where}: must be {what}: a non-empty string on one line of at most "
                        f"{MAX_CARD_TEXT} characters, got {shown(value)}")
    return value.strip()


def _is_license_expression(text: str) -> bool:
    """SPDX's grammar, checked loosely: identifiers (``CC-BY-4.0``, ``LicenseRef-mine``, with
    an optional ``+``) joined by AND / OR, ``WITH`` an exception, in balanced parentheses."""
    tokens = _LICENSE_TOKEN.findall(text)
    position = 0

    def term() -> bool:
        nonlocal position
        if position < len(tokens) and tokens[position] == "(":
            position += 1
            if not expression() or position >= len(tokens) or tokens[position] != ")":
                return False
            position += 1
            return True
        if position >= len(tokens) or not _identifier(tokens[position]):
            return False
        position += 1
        if position < len(tokens) and tokens[position] == "WITH":
            position += 1
            if position >= len(tokens) or not _identifier(tokens[position]):
                return False
            position += 1
        return True

    def expression() -> bool:
        nonlocal position
        if not term():
            return False
        while position < len(tokens) and tokens[position] in ("AND", "OR"):
            position += 1
            if not term():
                return False
        return True

    return bool(tokens) and expression() and position == len(tokens)


def _identifier(token: str) -> bool:
    return token not in ("AND", "OR", "WITH") and bool(_LICENSE_ID.match(token))


def _parse_render(table: Any) -> RenderSettings:
    t = take_table(table, "render", {"spp": 32, "variant": "llvm_ad_rgb", "max_depth": 4})
    if t["variant"] not in VARIANTS:
        raise SpecError(f"render.variant: must be one of {', '.join(VARIANTS)}, "
                        f"got {t['variant']!r}")
    return RenderSettings(spp=integer_field(t["spp"], "render.spp", 1, MAX_SPP),
                          variant=t["variant"],
                          max_depth=integer_field(t["max_depth"], "render.max_depth", 1, 64))


MAX_CURVE_POINTS = 4096
"""Most (linear, value) points a measured curve may list (a 12-bit table's worth)."""
_SENSOR_KEYS = ("exposure_s", "sensitivity", "gain", "curve_points", "bayer", "fixed_pattern",
                "auto_exposure")
"""The ``[response]`` keys of the sensor's effects (render.spec_types.SensorResponse)."""


def _parse_response(table: Any) -> Response:
    """The ``[response]`` table (render/response.py has every formula). ``exposure`` (relative,
    (0, inf)), ``curve`` (srgb, gamma, linear, measured), ``gamma`` [0.1, 10],
    ``[response.noise]`` full_well (electrons, > 0) and read_noise (electrons rms, >= 0); the
    sensor's effects, each off when left out: ``curve_points`` (the measured curve's
    [linear, value] points), ``exposure_s`` (s) with ``sensitivity`` (electrons per unit
    radiance per second), ``gain`` (electrons per 8-bit number), ``[response.bayer]``,
    ``[response.fixed_pattern]``, ``[response.auto_exposure]``. A response without any of them
    is a plain :class:`Response` (the record it always had), else a :class:`SensorResponse`."""
    t = take_table(table, "response", {"exposure": 1.0, "curve": "srgb", "gamma": 2.2,
                                  "noise": None, **dict.fromkeys(_SENSOR_KEYS)})
    if t["curve"] not in CURVES:
        raise SpecError(f"response.curve: must be one of {', '.join(CURVES)}, got "
                        f"{shown(t['curve'])}")
    noise = None
    if t["noise"] is not None:
        n = take_table(t["noise"], "response.noise", {"full_well": ..., "read_noise": 0.0})
        noise = NoiseModel(
            full_well=number_field(n["full_well"], "response.noise.full_well", 0.0, lo_open=True),
            read_noise=number_field(n["read_noise"], "response.noise.read_noise", 0.0))
    base = Response(exposure=number_field(t["exposure"], "response.exposure", 0.0, lo_open=True),
                    curve=t["curve"], gamma=number_field(t["gamma"], "response.gamma", 0.1, 10.0),
                    noise=noise)
    points = _curve_points(t["curve_points"], t["curve"] == "measured")
    if all(t[key] is None for key in _SENSOR_KEYS):
        return base
    for key in ("exposure_s", "gain", "fixed_pattern"):
        if t[key] is not None and noise is None:
            raise SpecError(f"response.{key}: needs [response.noise] (its full_well, electrons, "
                            "sets the scale)")
    exposure_s = sensitivity = gain = None
    if (t["exposure_s"] is None) != (t["sensitivity"] is None):
        raise SpecError("response.exposure_s: give it with response.sensitivity (electrons per "
                        "unit radiance per second), or neither")
    if t["exposure_s"] is not None:
        if isinstance(table, dict) and "exposure" in table:
            raise SpecError("response.exposure: give either exposure (relative) or exposure_s "
                            "with sensitivity, not both")
        exposure_s = number_field(t["exposure_s"], "response.exposure_s", 0.0, 3600.0,
                                  lo_open=True)
        sensitivity = number_field(t["sensitivity"], "response.sensitivity", 0.0, 1e15,
                                   lo_open=True)
        exposure = exposure_s * sensitivity / noise.full_well
        if not 0.0 < exposure < math.inf:
            raise SpecError(f"response.exposure_s: exposure_s x sensitivity / full_well (the "
                            f"relative exposure) must be a positive finite number, got "
                            f"{exposure!r}")
    if t["gain"] is not None:
        gain = number_field(t["gain"], "response.gain", 0.0, 1e6, lo_open=True)
    bayer = fixed = auto = None
    if t["bayer"] is not None:
        b = take_table(t["bayer"], "response.bayer", {"pattern": "RGGB", "output": "raw"})
        if b["pattern"] not in BAYER_PATTERNS:
            raise SpecError(f"response.bayer.pattern: must be one of {', '.join(BAYER_PATTERNS)}"
                            f", got {shown(b['pattern'])}")
        if b["output"] not in BAYER_OUTPUTS:
            raise SpecError(f"response.bayer.output: must be one of {', '.join(BAYER_OUTPUTS)}, "
                            f"got {shown(b['output'])}")
        bayer = Bayer(pattern=b["pattern"], output=b["output"])
    if t["fixed_pattern"] is not None:
        f = take_table(t["fixed_pattern"], "response.fixed_pattern", {"prnu": 0.0, "dsnu": 0.0})
        fixed = FixedPattern(
            prnu=number_field(f["prnu"], "response.fixed_pattern.prnu", 0.0, MAX_PRNU),
            dsnu=number_field(f["dsnu"], "response.fixed_pattern.dsnu", 0.0, noise.full_well))
    if t["auto_exposure"] is not None:
        a = take_table(t["auto_exposure"], "response.auto_exposure",
                       {"statistic": "mean", "target": 0.18, "percentile": 50.0})
        if a["statistic"] not in AUTO_EXPOSURE_STATISTICS:
            raise SpecError(f"response.auto_exposure.statistic: must be one of "
                            f"{', '.join(AUTO_EXPOSURE_STATISTICS)}, got {shown(a['statistic'])}")
        auto = AutoExposure(
            statistic=a["statistic"],
            target=number_field(a["target"], "response.auto_exposure.target", 0.0, 1.0,
                                lo_open=True),
            percentile=number_field(a["percentile"], "response.auto_exposure.percentile", 0.0,
                                    100.0))
    return SensorResponse(exposure=base.exposure, curve=base.curve, gamma=base.gamma, noise=noise,
                          exposure_s=exposure_s, sensitivity=sensitivity, gain=gain,
                          curve_points=points, bayer=bayer, fixed_pattern=fixed,
                          auto_exposure=auto)


def _curve_points(raw: Any, measured: bool) -> tuple[tuple[float, float], ...] | None:
    """``response.curve_points``: 2 to MAX_CURVE_POINTS [linear, value] pairs, linear
    strictly increasing from 0 to 1, value non-decreasing in [0, 1]; required with
    ``curve = "measured"``, refused with any other curve."""
    where = "response.curve_points"
    if not measured:
        if raw is not None:
            raise SpecError(f'{where}: only with curve = "measured"')
        return None
    if raw is None:
        raise SpecError(f'{where}: required with curve = "measured" (a list of [linear, value] '
                        "pairs)")
    if not isinstance(raw, list) or not 2 <= len(raw) <= MAX_CURVE_POINTS:
        raise SpecError(f"{where}: must be a list of 2 to {MAX_CURVE_POINTS} [linear, value] "
                        f"pairs, got {shown(raw)}")
    points = tuple((float(x), float(y)) for x, y in (
        vector_field(p, f"{where}[{k}]", 2) for k, p in enumerate(raw)))
    xs, ys = zip(*points, strict=True)
    if xs[0] != 0.0 or xs[-1] != 1.0 or any(np.diff(xs) <= 0):
        raise SpecError(f"{where}: the linear values must rise strictly from 0 to 1, got "
                        f"{shown(list(xs))}")
    if any(not 0.0 <= y <= 1.0 for y in ys) or any(np.diff(ys) < 0):
        raise SpecError(f"{where}: the values must be in [0, 1] and never fall (a monotone "
                        f"curve), got {shown(list(ys))}")
    return points


ROOM_STYLES = ("box", "furnished")
"""``scene.room.style``: six textured walls (render/scene.py: room_shapes) or a furnished room
with a window, a sky, lamps and an easel under each target (render/furniture.py)."""


def _parse_scene(table: Any, files: Inputs) -> SceneSettings:
    t = take_table(table, "scene", {"environment": 0.5, "room": None, "lights": [],
                                    "mitsuba": None})
    if t["mitsuba"] is not None:
        read_scene_inputs(files, t["mitsuba"], "scene.mitsuba")
    room = None
    if t["room"] is not None:
        r = take_table(t["room"], "scene.room", {"size": ..., "center": [0, 0, 0],
                                            "texture_seed": 0, "style": "box"})
        if r["style"] not in ROOM_STYLES:
            raise SpecError(f"scene.room.style: must be one of {', '.join(ROOM_STYLES)}, "
                            f"got {shown(r['style'])}")
        size = vector_field(r["size"], "scene.room.size", 3)
        if (size <= 0).any():
            raise SpecError(f"scene.room.size: every edge must be > 0 metres, got {r['size']}")
        room = Room(size=tuple(size),
                    center=tuple(vector_field(r["center"], "scene.room.center", 3)),
                    texture_seed=integer_field(r["texture_seed"], "scene.room.texture_seed", 0),
                    style=r["style"])
    if not isinstance(t["lights"], list):
        raise SpecError("scene.lights: must be an array of tables ([[scene.lights]])")
    lights = []
    for k, raw in enumerate(t["lights"]):
        where = f"scene.lights[{k}]"
        lt = take_table(raw, where, {"type": "sphere", "position": ..., "radius": 0.1,
                                "radiance": 10.0})
        if lt["type"] != "sphere":
            raise SpecError(f"{where}.type: must be 'sphere', got {lt['type']!r}")
        lights.append(Light(
            type="sphere", position=tuple(vector_field(lt["position"], f"{where}.position", 3)),
            radius=number_field(lt["radius"], f"{where}.radius", 0.0, lo_open=True),
            radiance=number_field(lt["radiance"], f"{where}.radiance", 0.0)))
    return SceneSettings(environment=number_field(t["environment"], "scene.environment", 0.0),
                         room=room, lights=tuple(lights), mitsuba=t["mitsuba"])


_TARGET_FIELDS: dict[str, dict[str, Any]] = {
    "checkerboard": {"inner_corners": ..., "square_size": ...},
    "aprilgrid": {"tag_cols": ..., "tag_rows": ..., "tag_size": ..., "tag_spacing": ...,
                  "family": "t36h11"},
    "charuco": {"squares": ..., "square_size": ..., "marker_size": ..., "dictionary": ...,
                "legacy": False},
}
"""The fields of each target type besides id, type, border, position and rotation_deg."""


def parse_targets(raw: Any) -> tuple[PlacedTarget, ...]:
    """A spec's ``[[targets]]`` array -> placed targets, or SpecError naming
    ``targets[k].<field>`` (also what a real session's TOML target file holds)."""
    if not isinstance(raw, list):
        raise SpecError("targets: must be an array of tables ([[targets]])")
    out, seen = [], set()
    for k, item in enumerate(raw):
        where = f"targets[{k}]"
        kind = item.get("type", "checkerboard") if isinstance(item, Mapping) else None
        if isinstance(item, Mapping) and (not isinstance(kind, str) or kind not in _TARGET_FIELDS):
            raise SpecError(f"{where}.type: must be one of "
                            f"{', '.join(map(repr, _TARGET_FIELDS))}, got {kind!r}")
        t = take_table(item, where, {"id": ..., "type": "checkerboard", "border": 0.0,
                                     "position": [0, 0, 0], "rotation_deg": [0, 0, 0],
                                     "deformation": None, **_TARGET_FIELDS.get(kind, {})})
        if not isinstance(t["id"], str) or not t["id"] or t["id"] in seen:
            raise SpecError(f"{where}.id: must be a unique non-empty string, got {t['id']!r}")
        seen.add(t["id"])
        border = number_field(t["border"], f"{where}.border", 0.0, 100.0)
        try:
            board = _TARGET_PARSERS[kind](t, where, border)
            deformation = parse_deformation(t["deformation"], f"{where}.deformation", board)
        except TargetError as err:  # the target's own range checks name targets.<id>.<field>
            raise SpecError(str(err).replace(f"targets.{t['id']}", where, 1)) from None
        pose = np.eye(4)
        pose[:3, :3] = rotation_xyz(vector_field(t["rotation_deg"], f"{where}.rotation_deg", 3))
        pose[:3, 3] = vector_field(t["position"], f"{where}.position", 3)
        out.append(PlacedTarget(board=board, T_world_target=pose, deformation=deformation))
    return tuple(out)


def _length(t: Mapping[str, Any], key: str, where: str) -> float:
    """A length in metres, in (0, 100]."""
    return number_field(t[key], f"{where}.{key}", 0.0, 100.0, lo_open=True)


def _checkerboard(t: Mapping[str, Any], where: str, border: float) -> Checkerboard:
    cols, rows = (integer_field(v, f"{where}.inner_corners", 2, 1000)
                  for v in _pair(t["inner_corners"], f"{where}.inner_corners"))
    return Checkerboard(id=t["id"], inner_corners=(cols, rows),
                        square_size=_length(t, "square_size", where), border=border)


def _aprilgrid(t: Mapping[str, Any], where: str, border: float) -> AprilGrid:
    if t["family"] not in APRILGRID_FAMILIES:
        raise SpecError(f"{where}.family: must be one of "
                        f"{', '.join(map(repr, APRILGRID_FAMILIES))} (Kalibr's and basalt's "
                        f"AprilGrid detectors read 36h11 only), got {t['family']!r}")
    return AprilGrid(id=t["id"], tag_cols=integer_field(t["tag_cols"], f"{where}.tag_cols", 3,
                                                        1000),
                     tag_rows=integer_field(t["tag_rows"], f"{where}.tag_rows", 3, 1000),
                     tag_size=_length(t, "tag_size", where),
                     tag_spacing=number_field(t["tag_spacing"], f"{where}.tag_spacing", 0.0,
                                              1.0, lo_open=True),
                     border=border, family=t["family"])


def _charuco(t: Mapping[str, Any], where: str, border: float) -> Charuco:
    sx, sy = (integer_field(v, f"{where}.squares", 2, 1000)
              for v in _pair(t["squares"], f"{where}.squares"))
    if not isinstance(t["dictionary"], str):
        raise SpecError(f"{where}.dictionary: must be a cv2.aruco dictionary name such as "
                        f"'DICT_4X4_50', got {t['dictionary']!r}")
    if not isinstance(t["legacy"], bool):
        raise SpecError(f"{where}.legacy: must be true or false, got {t['legacy']!r}")
    return Charuco(id=t["id"], squares=(sx, sy), square_size=_length(t, "square_size", where),
                   marker_size=_length(t, "marker_size", where), dictionary=t["dictionary"],
                   legacy=t["legacy"], border=border)


_TARGET_PARSERS = {"checkerboard": _checkerboard, "aprilgrid": _aprilgrid, "charuco": _charuco}


def _pair(value: Any, where: str) -> tuple[Any, Any]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise SpecError(f"{where}: must be a list of 2 integers, got {value!r}")
    return value[0], value[1]


def _look_at(raw: Any, where: str) -> LookAt:
    ft = take_table(raw, where, {"origin": ..., "target": ..., "up": [0, -1, 0]})
    origin = vector_field(ft["origin"], f"{where}.origin", 3)
    target = vector_field(ft["target"], f"{where}.target", 3)
    up = vector_field(ft["up"], f"{where}.up", 3)
    fwd = target - origin
    if np.linalg.norm(fwd) < 1e-9 or np.linalg.norm(np.cross(fwd, up)) < 1e-9:
        raise SpecError(f"{where}: origin, target and up must define a frame "
                        "(target != origin, up not along the view direction)")
    return LookAt(origin=origin, target=target, up=up)


def _unit(value: Any, where: str) -> np.ndarray:
    v = vector_field(value, where, 3)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise SpecError(f"{where}: must be a non-zero vector, got {value!r}")
    return v / n


def _parse_motions(raw: Mapping[str, Any]) -> MotionViews:
    t = take_table(raw, "views", {"mode": ..., "base": ..., "motions": ...})
    if not isinstance(t["motions"], list) or not t["motions"]:
        raise SpecError("views.motions: must be a non-empty array of tables")
    motions, names = [], set()
    for k, m in enumerate(t["motions"]):
        where = f"views.motions[{k}]"
        mt = take_table(m, where, {"name": ..., "direction": [0, 0, 1], "distance": 0.0,
                              "rotation_axis": [0, 1, 0], "rotation_deg": 0.0})
        if not isinstance(mt["name"], str) or not mt["name"] or mt["name"] in names:
            raise SpecError(f"{where}.name: must be a unique non-empty string")
        names.add(mt["name"])
        motions.append(Motion(
            name=mt["name"], direction=_unit(mt["direction"], f"{where}.direction"),
            distance=number_field(mt["distance"], f"{where}.distance", 0.0, 100.0),
            rotation_axis=_unit(mt["rotation_axis"], f"{where}.rotation_axis"),
            rotation_deg=number_field(mt["rotation_deg"], f"{where}.rotation_deg", -180.0, 180.0)))
    return MotionViews(base=_look_at(t["base"], "views.base"), motions=tuple(motions))


def _parse_views(raw: Any, target_ids: set[str], files: Inputs
                 ) -> AroundTargetViews | ListedViews | MotionViews | TrajectoryViews:
    mode = raw.get("mode") if isinstance(raw, Mapping) else None
    if mode == "around_target":
        t = take_table(raw, "views", {"mode": ..., "target": ..., "count": ...,
                                 "distance": [0.3, 1.0], "off_axis_deg": [0.0, 90.0],
                                 "tilt_deg": [0.0, 50.0], "margin_px": 4.0,
                                 "max_attempts": 20000})
        if not isinstance(t["target"], str) or t["target"] not in target_ids:
            raise SpecError(f"views.target: {t['target']!r} is not a target id; targets: "
                            f"{', '.join(sorted(target_ids)) or 'none'}")
        return AroundTargetViews(
            target=t["target"], count=integer_field(t["count"], "views.count", 1,
                                                    MAX_RANDOM_VIEWS),
            distance=_range(t["distance"], "views.distance", 1e-3, 1e3),
            off_axis_deg=_range(t["off_axis_deg"], "views.off_axis_deg", 0.0, 180.0),
            tilt_deg=_range(t["tilt_deg"], "views.tilt_deg", 0.0, 89.0),
            margin_px=number_field(t["margin_px"], "views.margin_px", 0.0),
            max_attempts=integer_field(t["max_attempts"], "views.max_attempts", 1,
                                       MAX_ATTEMPTS))
    if mode == "list":
        t = take_table(raw, "views", {"mode": ..., "frames": ...})
        if not isinstance(t["frames"], list) or not t["frames"]:
            raise SpecError("views.frames: must be a non-empty array of tables")
        return ListedViews(frames=tuple(_look_at(f, f"views.frames[{k}]")
                                        for k, f in enumerate(t["frames"])))
    if mode == "motions":
        return _parse_motions(raw)
    if mode == "trajectory":
        return _parse_trajectory(raw, files)
    raise SpecError(f"views.mode: must be 'around_target', 'list', 'motions' or 'trajectory', "
                    f"got {mode!r}")


INTERPOLATIONS = ("catmull-rom", "bspline")
"""``views.interpolation`` of a trajectory: "catmull-rom" (the default: render/trajectory.py's
C1 curve through the waypoints, a TUM file's poses as they are; every spec written before the
option keeps its poses and run key) or "bspline" (render/spline.py's C2 spline, fitted to
the waypoints' C1 curve or to the TUM file's poses; the frames' poses are the spline's)."""
DEFAULT_KNOT_S = 0.05
"""``views.knot_s``, the B-spline's knot spacing (s). On scenes/room_sequence.toml's loop
(1.2 m/s, 0.9 rad/s) 0.05 s keeps the spline within 0.07 mm and 0.002 degrees of the
waypoints' C1 curve (0.1 s: 0.27 mm and 0.009 degrees; 0.5 s: 6 mm and 0.27 degrees) for a
0.4 s fit a 10 s sequence, and the spline's acceleration stays as bounded as the motion's
(1.7 m/s^2 at 0.02 to 0.2 s); a TUM file at 30 Hz gives 1.5 poses a knot."""
MIN_KNOT_S = 1e-3
MAX_KNOT_S = 60.0


def _parse_trajectory(raw: Mapping[str, Any], files: Inputs) -> TrajectoryViews:
    """A trajectory's views: a TUM ``file`` or ``[[views.waypoints]]`` at ``rate_hz``;
    ``interpolation`` (INTERPOLATIONS) and, with "bspline", ``knot_s`` (s, in [MIN_KNOT_S,
    MAX_KNOT_S], default DEFAULT_KNOT_S)."""
    t = take_table(raw, "views", {"mode": ..., "file": None, "waypoints": None,
                                  "rate_hz": None, "interpolation": "catmull-rom",
                                  "knot_s": None})
    if (t["file"] is None) == (t["waypoints"] is None):
        raise SpecError("views: a trajectory needs exactly one of views.file (a TUM file) "
                        "and [[views.waypoints]]")
    if t["interpolation"] not in INTERPOLATIONS:
        raise SpecError(f"views.interpolation: must be one of {', '.join(INTERPOLATIONS)}, got "
                        f"{shown(t['interpolation'])}")
    bspline = t["interpolation"] == "bspline"
    knot_ns = 0
    if t["knot_s"] is not None and not bspline:
        raise SpecError('views.knot_s: only with interpolation = "bspline"')
    if bspline:
        knot_s = number_field(DEFAULT_KNOT_S if t["knot_s"] is None else t["knot_s"],
                              "views.knot_s", MIN_KNOT_S, MAX_KNOT_S)
        knot_ns = round(knot_s * NS_PER_S)
    if t["file"] is not None:
        if t["rate_hz"] is not None:
            raise SpecError("views.rate_hz: only with [[views.waypoints]] (a TUM file's "
                            "lines are its frames)")
        stamps, poses = read_tum(files.text(t["file"], "views.file"), "views.file")
        if not bspline:
            return TrajectoryViews(timestamps_ns=stamps, poses=poses)
        if len(stamps) < 2:
            raise SpecError('views.file: interpolation = "bspline" needs at least 2 poses, got '
                            f"{len(stamps)}")
        spline = fit_poses(stamps, np.array(poses), knot_ns, where="views.file")
        return TrajectoryViews(timestamps_ns=stamps, poses=tuple(spline.poses(stamps)),
                               interpolation="bspline", spline=spline)
    if t["rate_hz"] is None:
        raise SpecError("views.rate_hz: required with [[views.waypoints]] (frames a second)")
    rate = number_field(t["rate_hz"], "views.rate_hz", 1e-3, 1e6)
    if not isinstance(t["waypoints"], list) or len(t["waypoints"]) < 2:
        raise SpecError("views.waypoints: must be an array of at least 2 tables "
                        "([[views.waypoints]] with time, origin, target, up)")
    waypoints = []
    for k, w in enumerate(t["waypoints"]):
        where = f"views.waypoints[{k}]"
        if not isinstance(w, Mapping):
            raise SpecError(f"{where}: expected a table, got {type(w).__name__}")
        time = number_field(w.get("time"), f"{where}.time", 0.0, 1e6)
        if waypoints and time <= waypoints[-1].time:
            raise SpecError(f"{where}.time: must be greater than the previous waypoint's "
                            f"({waypoints[-1].time:g} s), got {time:g}")
        view = _look_at({k2: v for k2, v in w.items() if k2 != "time"}, where)
        waypoints.append(Waypoint(time=time, view=view))
    count = math.floor((waypoints[-1].time - waypoints[0].time) * rate + 1e-9) + 1
    if count > MAX_FRAMES:
        raise SpecError(f"views.rate_hz: {count} frames between the first and last waypoint; "
                        f"at most {MAX_FRAMES}")
    stamps, poses = interpolate(waypoints, rate)
    if not bspline:
        return TrajectoryViews(timestamps_ns=stamps, poses=poses)
    spline = fit_waypoints(waypoints, knot_ns)
    return TrajectoryViews(timestamps_ns=stamps, poses=tuple(spline.poses(np.array(stamps))),
                           interpolation="bspline", spline=spline)
