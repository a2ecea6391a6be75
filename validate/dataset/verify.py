"""Integrity check of a dataset folder (``omnisynth verify DATASET``): one line per problem.

Every problem is one line that starts with the file it concerns, as a path inside the dataset
(``images/0003.png: ...``, ``dataset.json: frames[2] (0002).T_cam_world: ...``); an empty
list means the folder is what render/dataset.py wrote. Nothing here raises on a malformed
folder: a missing key, a wrong type, NaN or a file that is not what it claims is a problem
line. Mitsuba is never imported.

The quick check (``full=False``), which ``validate`` and ``motion`` run on their input:

1. ``dataset.json`` exists (absent beside a ``frames/`` folder: an unfinished render, rerun
   the same command to resume), is a JSON object with ``format = "omnisynth-dataset"`` and a
   ``format_version`` this omnisynth knows, and its ``camera`` gives the image size;
2. the folder is not being written now (another process holds its lock, omnisynth.core.locking);
3. ``files`` maps paths inside the folder to sha256 digests: every listed file exists and
   matches its digest, and every frame's ``image`` and ``exr`` is listed under the names the
   writer gives them (``images/ID.png``, ``exr/ID.exr``);
4. image sizes, from the file headers: every PNG is 8-bit RGB of the camera's width x height;
   every EXR has the camera's size and exactly the layers of ``render.exr_channels``.

The full check (``full=True``, the default) adds:

5. every PNG decodes completely; every EXR reads (render.exr.read_exr) with exactly the
   documented layers (render.dataset_format.EXR_CHANNELS, also recorded as ``render.exr_channels``),
   each of the camera's size and finite; its ``valid`` layer is the camera's validity mask
   (``camera.unproject(camera.pixel_grid())[1]``, pixel for pixel) and the geometry layers
   are 0 outside it;
6. the PNG is the camera response (render.response) of the EXR's R, G, B with the frame's
   seeded noise (the writer's rule), to one 8-bit level;
7. the ``camera`` record is one camera in all its forms: ``K``/``D``/``xi`` (what validate
   reads), ``parameters``, ``kalibr`` (None exactly when there is skew), width and height;
8. the embedded ``spec`` parses (render.spec.parse_spec, the files it names taken from
   dataset.json's ``inputs``, which the run key covers); its camera scaled to the dataset's
   size equals the dataset's camera; ``response`` and ``targets`` are the spec's; ``render``
   holds a valid spp, variant and max_depth and ``seed`` an integer >= 0; and ``run_key``
   reproduces (render.dataset_format.run_key of the spec with the dataset's camera, render settings
   and seed, and the recorded ``software``), so nothing that made the images was edited;
9. the frames are the spec's (render.scene.build_frames of that effective spec): the same ids
   in order (a dataset may hold only the first N, ``render --frames N``), the same
   ``T_cam_world`` and ``T_world_cam``, and per target the same ``T_cam_target``,
   ``object_points``, ``corners_valid`` and ``corners_px``; a sequence's frames the same
   ``timestamp_ns`` (and other frames none); ``motions`` are the spec's motions between the
   frames present.

A navigation memory is a dataset like any other: its embedded spec lists the teach views
(omnisynth/navigation/spec.py), so the run key and the poses are checked as for a render.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import math
import os
import re
import sys
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from omnisynth import __version__
from omnisynth.core import locking
from omnisynth.core.reporting import one_line
from omnisynth.render.cameras import CameraParameterError, UnifiedCamera
from omnisynth.render.dataset_format import EXR_CHANNELS, FORMAT_VERSION, run_key, valid_mask
from omnisynth.render.exr import read_exr
from omnisynth.render.response import apply_response
from omnisynth.render.scene import build_frames, motion_records
from omnisynth.render.spec import VARIANTS, parse_spec
from omnisynth.render.spec_types import RenderSettings
from omnisynth.validate.errors import ValidationError

DATASET_JSON = "dataset.json"
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_RGB = 2
"""PNG colour type of truecolour RGB without alpha (PNG specification, IHDR)."""
_SHA256 = re.compile(r"^[0-9a-f]{64}$")

CAMERA_RTOL = 1e-9
"""Relative tolerance between the spec's camera scaled to the dataset's size and the dataset's
camera. The writer stores ``spec.camera.scaled(W, H)`` (or the spec's own camera), and JSON
round-trips float64 exactly; ``scaled`` to the same size recomputes u0 as (u0 + 0.5) - 0.5,
which may move it by an ulp (~1e-16 relative), so 1e-9 only forgives arithmetic order."""
POSE_ATOL = 1e-9
"""Tolerance on pose entries (rotation entries unitless, translations in metres) and object
points (metres). The stored poses are the spec's poses round-tripped through JSON (exact to
float64); recomputing them runs the same float64 arithmetic, which another BLAS or libm may
order differently (~1e-15), so 1e-9 forgives only that."""
CORNER_TOL_PX = 1e-6
"""Tolerance on corners_px in pixels. A float64 round trip through JSON is exact to ~1e-12 px,
so 1e-6 px is generous against arithmetic order differences only; an edited corner, pose or
intrinsic moves corners by far more."""
RESPONSE_TOL_LEVELS = 1
"""The PNG may differ from the recomputed camera response by one 8-bit level: pow and exp
are vectorised differently on other CPUs (a few ulps), enough to cross a rounding boundary."""
GEOMETRY_LAYERS = ("distance", "position.X", "position.Y", "position.Z", "normal.X",
                   "normal.Y", "normal.Z")
"""EXR layers that are 0 where the pixel is outside the valid region (render/dataset.py)."""


def verify_dataset(root: Path, full: bool = True,
                   progress: Callable[[int, int], None] | None = None) -> list[str]:
    """The problems of the dataset folder ``root``, one line each (see the module docstring);
    ``full=False`` runs the quick check only. ``progress(done, total)`` is called after each
    frame's checks."""
    root = Path(root)
    if locking.is_locked(root):
        return [f"{locking.locked_message(root)}: verify it when the writer has finished"]
    with np.errstate(all="ignore"):  # garbage numbers are problem lines, not warnings
        return _verify(root, full, progress)


def _verify(root: Path, full: bool, progress: Callable[[int, int], None] | None) -> list[str]:
    problems: list[str] = []
    raw = _read_dataset_json(root, problems)
    if raw is None:
        return problems
    size = _camera_size(raw, problems)
    files = _listed_files(raw, problems)
    frames = _frame_entries(raw, problems)
    full_check = _FullCheck(raw, size, problems, len(frames)) if full else None
    hashed: set[str] = set()
    for done, frame in enumerate(frames, start=1):
        names = _frame_files(frame, files, problems)
        for name in names.values():
            _check_file(root, name, files[name], problems)
            hashed.add(name)
        if size is not None:
            if "image" in names:
                _check_png_header(root / names["image"], names["image"], size, problems)
            if "exr" in names and not full:
                _check_exr_header(root / names["exr"], names["exr"], size, problems)
        if full_check is not None:
            full_check.frame(root, frame, names)
        if progress:
            progress(done, len(frames))
    for name in sorted(set(files or {}) - hashed):  # listed but no frame's: still checked
        _check_file(root, name, files[name], problems)
    return problems


def verify_inputs(root: Path) -> None:
    """Refuse a dataset that fails the quick check, with ONE line: the count and the first
    problem (``omnisynth verify`` lists them all)."""
    problems = verify_dataset(root, full=False)
    if problems:
        n = len(problems)
        raise ValidationError(
            f"{root}: failed verification ({n} problem{'s' if n > 1 else ''}; first: "
            f"{problems[0]}); run 'omnisynth verify {root}' for all, or pass --no-verify")


# ---------------------------------------------------------------------------------------------
# dataset.json
# ---------------------------------------------------------------------------------------------


def _read_dataset_json(root: Path, problems: list[str]) -> dict[str, Any] | None:
    """dataset.json as a dict of a known format, or None with the reason in ``problems``."""
    path = root / DATASET_JSON
    if not root.is_dir():
        problems.append(f"{root}: not a folder")
        return None
    if not path.is_file():
        if (root / "frames").is_dir():
            problems.append(f"{DATASET_JSON}: not found; frames/ exists, so the render did not "
                            "finish: run the same render command again to resume")
        else:
            problems.append(f"{DATASET_JSON}: not found (not an omnisynth dataset folder)")
        return None
    try:
        raw = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as err:
        problems.append(f"{DATASET_JSON}: cannot read ({err.strerror})")
        return None
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
        problems.append(f"{DATASET_JSON}: not JSON ({one_line(err)})")
        return None
    if not isinstance(raw, dict):
        problems.append(f"{DATASET_JSON}: not a JSON object ({_kind(raw)}); not an omnisynth "
                        "dataset")
        return None
    if raw.get("format") != "omnisynth-dataset":
        problems.append(f"{DATASET_JSON}: format: expected 'omnisynth-dataset', got "
                        f"{_short(raw.get('format'))}; not an omnisynth dataset")
        return None

    version = raw.get("format_version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        problems.append(f"{DATASET_JSON}: format_version: {_short(version)} is not a version "
                        f"this omnisynth reads (it reads {FORMAT_VERSION})")
        return None
    return raw


def _camera_size(raw: dict[str, Any], problems: list[str]) -> tuple[int, int] | None:
    """(width, height) of dataset.json's camera, or None with a problem."""
    camera = _get(raw, "camera", dict, "camera", problems)
    if camera is None:
        return None
    size = []
    for key in ("width", "height"):
        value = _get(camera, key, int, f"camera.{key}", problems)
        if value is not None and value < 1:
            problems.append(f"{DATASET_JSON}: camera.{key}: must be >= 1 pixel, got {value}")
            value = None
        size.append(value)
    return None if None in size else (size[0], size[1])


def _listed_files(raw: dict[str, Any], problems: list[str]) -> dict[str, str] | None:
    """``files`` (name -> sha256) with the malformed entries reported and left out; None when
    ``files`` itself is missing or not an object."""
    files = _get(raw, "files", dict, "files", problems)
    if files is None:
        return None
    out = {}
    for name, digest in files.items():
        if not _inside(name):
            problems.append(f"{DATASET_JSON}: files: {_short(name)} is not a relative path "
                            "inside the dataset")
        elif not isinstance(digest, str) or not _SHA256.match(digest):
            problems.append(f"{DATASET_JSON}: files[{name!r}]: not a sha256 digest (64 hex "
                            f"digits), got {_short(digest)}")
        else:
            out[name] = digest
    return out


@dataclasses.dataclass
class _Frame:
    """One entry of dataset.json's ``frames`` (``id`` None when it has none)."""

    index: int
    id: str | None
    raw: dict[str, Any]

    @property
    def where(self) -> str:
        return f"{DATASET_JSON}: frames[{self.index}]" + (f" ({self.id})" if self.id else "")


def _frame_entries(raw: dict[str, Any], problems: list[str]) -> list[_Frame]:
    """The frames that are JSON objects (the others reported), with their ids checked."""
    frames = _get(raw, "frames", list, "frames", problems)
    if frames is None:
        return []
    out, seen = [], set()
    for k, entry in enumerate(frames):
        if not isinstance(entry, dict):
            problems.append(f"{DATASET_JSON}: frames[{k}]: must be an object, got "
                            f"{_kind(entry)}")
            continue
        frame_id = _get(entry, "id", str, f"frames[{k}].id", problems)
        if frame_id is not None and frame_id in seen:
            problems.append(f"{DATASET_JSON}: frames[{k}].id: {frame_id!r} appears twice")
        seen.add(frame_id)
        out.append(_Frame(index=k, id=frame_id, raw=entry))
    return out


def _frame_files(frame: _Frame, files: dict[str, str] | None, problems: list[str]
                 ) -> dict[str, str]:
    """The frame's ``image`` and ``exr`` names that are well formed and listed in ``files``
    (none when ``files`` is malformed, which is reported once)."""
    names = {}
    for key, folder, ext in (("image", "images", "png"), ("exr", "exr", "exr")):
        name = _get(frame.raw, key, str, f"frames[{frame.index}].{key}", problems)
        if name is None:
            continue
        if frame.id is not None and name != f"{folder}/{frame.id}.{ext}":
            problems.append(f"{frame.where}.{key}: {name!r}, but frame {frame.id}'s "
                            f"{key} is {folder}/{frame.id}.{ext}")
        if files is None:
            continue
        if name not in files:
            problems.append(f"{frame.where}.{key}: {name!r} is not listed in files (no "
                            "checksum)")
            continue
        names[key] = name
    return names


# ---------------------------------------------------------------------------------------------
# files: checksums and headers
# ---------------------------------------------------------------------------------------------


def _check_file(root: Path, name: str, digest: str, problems: list[str]) -> None:
    path = root / name
    if not path.is_file():
        problems.append(f"{name}: missing (dataset.json lists it)")
        return
    try:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError as err:
        problems.append(f"{name}: cannot read ({err.strerror})")
        return
    if h.hexdigest() != digest:
        problems.append(f"{name}: sha256 does not match dataset.json (changed or replaced)")


def _check_png_header(path: Path, name: str, size: tuple[int, int], problems: list[str]
                      ) -> None:
    """PNG signature, IHDR size, bit depth 8 and colour type RGB."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(29)
    except OSError:
        return  # reported by the checksum
    if len(head) < 29 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        problems.append(f"{name}: not a PNG file")
        return
    width, height = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    depth, colour = head[24], head[25]
    if (width, height) != size:
        problems.append(f"{name}: {width}x{height} pixels, the camera's size is "
                        f"{size[0]}x{size[1]}")
    if depth != 8 or colour != PNG_RGB:
        problems.append(f"{name}: not 8-bit RGB (bit depth {depth}, PNG colour type {colour})")


def _check_exr_header(path: Path, name: str, size: tuple[int, int], problems: list[str]
                      ) -> None:
    """The EXR header's data window and channel names (the quick check reads no pixels)."""
    import OpenEXR

    if not path.is_file():
        return
    try:
        with _native_stderr() as said, OpenEXR.File(str(path), header_only=True) as exr:
            header = exr.header()
            lo, hi = header["dataWindow"]
            channels = [c.name for c in header["channels"]]
    except Exception as err:  # OpenEXR raises RuntimeError, ValueError... on a bad file
        problems.append(f"{name}: not a readable EXR ({_exr_reason(err, said)})")
        return
    _check_layers(name, channels, problems)
    width, height = int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1
    if (width, height) != size:
        problems.append(f"{name}: {width}x{height} pixels, the camera's size is "
                        f"{size[0]}x{size[1]}")


def _check_layers(name: str, channels: list[str], problems: list[str]) -> bool:

    missing = [c for c in EXR_CHANNELS if c not in channels]
    extra = sorted(set(channels) - set(EXR_CHANNELS))
    if missing:
        problems.append(f"{name}: missing layer(s) {', '.join(missing)}")
    if extra:
        problems.append(f"{name}: unexpected layer(s) {', '.join(extra)}")
    return not missing and not extra


@contextlib.contextmanager
def _native_stderr() -> Iterator[list[str]]:
    """Keep what native code (OpenEXR's C core) prints on file descriptor 2 off the terminal
    and hand its lines back, so that a bad file is one problem line, not a screenful."""
    said: list[str] = []
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        saved = None
    if saved is None:
        yield said
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield said
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            said += [line.strip() for line in tmp.read().decode(errors="replace").splitlines()
                     if line.strip()]


def _exr_reason(err: Exception, said: list[str]) -> str:
    """The exception's message and OpenEXR's first own complaint (its path prefix dropped)."""
    reason = one_line(err) or type(err).__name__
    for line in said:
        detail = line.split(": ", 1)[-1] if line.startswith("/") else line
        if detail and detail not in reason:
            return f"{reason}; {detail}"
    return reason


# ---------------------------------------------------------------------------------------------
# the full check: contents, spec, truth
# ---------------------------------------------------------------------------------------------


class _FullCheck:
    """Spec-level checks on construction, then :meth:`frame` for each frame's contents."""

    def __init__(self, raw: dict[str, Any], size: tuple[int, int] | None, problems: list[str],
                 n_frames: int) -> None:
        self.raw = raw
        self.size = size
        self.problems = problems
        self.camera = _dataset_camera(raw, problems)
        self.spec = None  # the effective spec (dataset's camera, render settings and seed)
        self.reference: list[Any] | None = None  # frames the spec makes, None if unknown
        self._valid: np.ndarray | None = None
        self._spec_checks(n_frames)

    # -- spec level ---------------------------------------------------------------------------

    def _spec_checks(self, n_frames: int) -> None:

        raw, problems = self.raw, self.problems
        render = _get(raw, "render", dict, "render", problems)
        settings = None
        if render is not None:
            channels = render.get("exr_channels")
            if channels != list(EXR_CHANNELS):
                problems.append(f"{DATASET_JSON}: render.exr_channels: expected the documented "
                                f"layers {', '.join(EXR_CHANNELS)}, got {_short(channels)}")
            spp = _get(render, "spp", int, "render.spp", problems)
            variant = _get(render, "variant", str, "render.variant", problems)
            depth = _get(render, "max_depth", int, "render.max_depth", problems)
            if variant is not None and variant not in VARIANTS:
                problems.append(f"{DATASET_JSON}: render.variant: {variant!r} is not one of "
                                f"{', '.join(VARIANTS)}")
                variant = None
            for key, value in (("spp", spp), ("max_depth", depth)):
                if value is not None and value < 1:
                    problems.append(f"{DATASET_JSON}: render.{key}: must be >= 1, got {value}")
            if None not in (spp, variant, depth) and spp >= 1 and depth >= 1:
                settings = RenderSettings(spp=spp, variant=variant, max_depth=depth)
        seed = _get(raw, "seed", int, "seed", problems)
        if seed is not None and seed < 0:
            problems.append(f"{DATASET_JSON}: seed: must be >= 0, got {seed}")
            seed = None

        source = _get(raw, "spec", dict, "spec", problems)
        if source is None:
            return
        inputs = raw.get("inputs", {})  # the files the spec names, as the render read them
        try:
            spec = parse_spec(source, inputs=inputs if isinstance(inputs, dict) else {})
        except Exception as err:  # the spec is untrusted data: any failure is a problem line
            problems.append(f"{DATASET_JSON}: spec: does not parse ({one_line(err)})")
            return
        if self.camera is not None:
            self._compare_cameras(spec.camera)
        self._compare(raw.get("response"), dataclasses.asdict(spec.response), "response",
                      "the spec's [response]")
        self._compare(raw.get("targets"), _target_records(spec), "targets",
                      "the spec's [[targets]]")
        if self.camera is None or settings is None or seed is None:
            return  # the effective spec cannot be built; the reasons are reported above
        self.spec = dataclasses.replace(spec, camera=self.camera, render=settings, seed=seed)
        self._check_run_key()
        self._reference_frames(n_frames)

    def _compare_cameras(self, spec_camera: Any) -> None:

        try:
            expected = spec_camera.scaled(self.camera.width, self.camera.height)
        except CameraParameterError as err:
            self.problems.append(f"{DATASET_JSON}: spec.camera: cannot be scaled to the "
                                 f"dataset's size ({err})")
            return
        mine, theirs = self.camera.to_dict(), expected.to_dict()
        for key, value in mine.items():
            other = theirs[key]
            if abs(value - other) > CAMERA_RTOL * max(abs(value), abs(other)):
                self.problems.append(
                    f"{DATASET_JSON}: camera.{key}: {value!r}, but the spec's camera at "
                    f"{self.camera.width}x{self.camera.height} has {other!r}")

    def _compare(self, stored: Any, expected: Any, key: str, what: str) -> None:
        difference = _difference(stored, _jsonable(expected), key)
        if difference:
            self.problems.append(f"{DATASET_JSON}: {difference}, unlike {what}")

    def _check_run_key(self) -> None:

        raw, problems = self.raw, self.problems
        stored = _get(raw, "run_key", str, "run_key", problems)
        software = _get(raw, "software", dict, "software", problems)
        if stored is None or software is None:
            return
        if not all(isinstance(v, str) for v in software.values()):
            problems.append(f"{DATASET_JSON}: software: every version must be a string")
            return
        try:
            key = run_key(self.spec, software)
        except Exception as err:  # the spec's views may fail to generate
            problems.append(f"{DATASET_JSON}: run_key: cannot be recomputed ({one_line(err)})")
            return
        if key != stored:

            writer = software.get("omnisynth")
            why = (f"written by omnisynth {writer}, this is {__version__}, whose run key may "
                   "differ" if writer != __version__ else "a setting, the spec or a pose was "
                   "edited")
            problems.append(f"{DATASET_JSON}: run_key: does not match the spec, the render "
                            f"settings, the seed and the software recorded in dataset.json "
                            f"({why})")

    def _reference_frames(self, n_frames: int) -> None:

        try:
            frames = build_frames(self.spec)
        except Exception as err:  # a spec whose views cannot be made
            self.problems.append(f"{DATASET_JSON}: spec: its frames cannot be made "
                                 f"({one_line(err)})")
            return
        if n_frames > len(frames):
            self.problems.append(f"{DATASET_JSON}: frames: {n_frames} frames, the spec makes "
                                 f"only {len(frames)}")
        self.reference = frames
        listed = self.raw.get("frames")
        present = {f.get("id") for f in (listed if isinstance(listed, list) else [])
                   if isinstance(f, dict) and isinstance(f.get("id"), str)}
        expected = [m for m in motion_records(self.spec) if {m["first"], m["second"]} <= present]
        self._compare(self.raw.get("motions", []), expected, "motions", "the spec's motions")

    # -- frame level --------------------------------------------------------------------------

    def frame(self, root: Path, frame: _Frame, names: dict[str, str]) -> None:
        """The frame's truth against the spec and its files' contents."""
        reference = self._reference_frame(frame)
        if reference is not None:
            self._check_truth(frame, reference)
        rgb = None
        if "exr" in names:
            rgb = self._check_exr(root / names["exr"], names["exr"])
        if "image" in names:
            png = self._decode_png(root / names["image"], names["image"])
            if png is not None and rgb is not None and reference is not None:
                self._check_response(png, rgb, reference.index, names["image"], names["exr"])

    def _reference_frame(self, frame: _Frame) -> Any | None:
        """The frame the spec makes at this position, or None when it cannot be known."""
        if self.spec is None:
            return None
        if self.reference is None or frame.index >= len(self.reference):
            return None
        reference = self.reference[frame.index]
        if frame.id is not None and frame.id != reference.id:
            self.problems.append(f"{frame.where}.id: the spec's frame {frame.index} is "
                                 f"{reference.id!r} (frames missing or out of order)")
        return reference

    def _check_truth(self, frame: _Frame, ref: Any) -> None:
        where, problems = frame.where, self.problems
        stamp = frame.raw.get("timestamp_ns")
        if stamp != ref.timestamp_ns or isinstance(stamp, bool):
            expected = "none" if ref.timestamp_ns is None else f"{ref.timestamp_ns} ns"
            problems.append(f"{where}.timestamp_ns: {_short(stamp)} is not the spec's "
                            f"timestamp ({expected})")
        for key, expected in (("T_cam_world", ref.T_cam_world),
                              ("T_world_cam", ref.T_world_cam)):
            self._close(frame.raw.get(key), expected, f"{where}.{key}", POSE_ATOL,
                        "the spec's pose")
        targets = frame.raw.get("targets")
        if not isinstance(targets, list) or len(targets) != len(ref.targets):
            problems.append(f"{where}.targets: must list the spec's {len(ref.targets)} "
                            f"target(s), got {_short(targets)}")
            return
        for k, (stored, truth) in enumerate(zip(targets, ref.targets, strict=True)):
            at = f"{where}.targets[{k}]"
            if not isinstance(stored, dict) or stored.get("id") != truth.id:
                problems.append(f"{at}: must be the spec's target {truth.id!r}")
                continue
            at = f"{at} ({truth.id})"
            self._close(stored.get("T_cam_target"), truth.T_cam_target, f"{at}.T_cam_target",
                        POSE_ATOL, "the spec's pose")
            self._close(stored.get("object_points"), truth.object_points,
                        f"{at}.object_points", POSE_ATOL, "the spec's board")
            valid = stored.get("corners_valid")
            if (not isinstance(valid, list) or not all(isinstance(v, bool) for v in valid)
                    or valid != truth.corners_valid.tolist()):
                problems.append(f"{at}.corners_valid: differs from the spec's visibility")
            self._check_corners(stored.get("corners_px"), truth, at)

    def _check_corners(self, stored: Any, truth: Any, at: str) -> None:
        n = len(truth.corners_valid)
        if not isinstance(stored, list) or len(stored) != n:
            self.problems.append(f"{at}.corners_px: must list {n} corners")
            return
        worst, worst_k = 0.0, None
        for k, (corner, ok, exact) in enumerate(zip(stored, truth.corners_valid,
                                                    truth.corners_px, strict=True)):
            if not ok:
                if corner != [None, None]:
                    self.problems.append(f"{at}.corners_px[{k}]: must be [null, null] (the "
                                         "corner is not visible)")
                    return
                continue
            value = _matrix(corner, (2,))
            error = math.inf if value is None else float(np.max(np.abs(value - exact)))
            if error > worst:
                worst, worst_k = error, k
        if worst > CORNER_TOL_PX:
            self.problems.append(f"{at}.corners_px[{worst_k}]: {worst:.3g} px from the spec's "
                                 f"projection (tolerance {CORNER_TOL_PX:g} px)")

    def _close(self, stored: Any, expected: np.ndarray, where: str, tol: float, what: str
               ) -> None:
        value = _matrix(stored, expected.shape)
        if value is None:
            self.problems.append(f"{where}: must be a {'x'.join(map(str, expected.shape))} "
                                 "array of finite numbers")
            return
        error = float(np.max(np.abs(value - expected))) if value.size else 0.0
        if error > tol:
            self.problems.append(f"{where}: differs from {what} by {error:.3g} (tolerance "
                                 f"{tol:g})")

    # -- files --------------------------------------------------------------------------------

    def _check_exr(self, path: Path, name: str) -> np.ndarray | None:
        """Layers, sizes, finiteness, the valid mask; the RGB (H, W, 3) when all is well."""

        if not path.is_file():
            return None
        try:
            with _native_stderr() as said:
                layers = read_exr(path)
        except Exception as err:  # OpenEXR raises RuntimeError, ValueError... on a bad file
            self.problems.append(f"{name}: not a readable EXR ({_exr_reason(err, said)})")
            return None
        ok = _check_layers(name, list(layers), self.problems)
        if self.size is None:
            return None
        shape = (self.size[1], self.size[0])
        wrong = sorted(k for k, v in layers.items() if v.shape != shape)
        if wrong:
            got = layers[wrong[0]].shape
            self.problems.append(f"{name}: layer(s) {', '.join(wrong)} are "
                                 f"{got[1] if len(got) > 1 else '?'}x{got[0]} pixels, the "
                                 f"camera's size is {self.size[0]}x{self.size[1]}")
            return None
        bad = sorted(k for k, v in layers.items() if not np.isfinite(v).all())
        if bad:
            self.problems.append(f"{name}: layer(s) {', '.join(bad)} hold NaN or infinity")
        if "valid" in layers and self.camera is not None and self.camera.size == self.size:
            valid = self._valid_mask()
            if not np.array_equal(layers["valid"], valid.astype(np.float32)):
                wrong_px = int(np.count_nonzero(layers["valid"] != valid))
                self.problems.append(f"{name}: valid layer differs from the camera's validity "
                                     f"mask at {wrong_px} pixel(s)")
            outside = [k for k in GEOMETRY_LAYERS if k in layers
                       and np.any(layers[k][~valid] != 0.0)]
            if outside:
                self.problems.append(f"{name}: layer(s) {', '.join(outside)} are not 0 "
                                     "outside the valid region")
        if not ok or bad:
            return None
        return np.stack([layers["R"], layers["G"], layers["B"]], axis=-1)

    def _valid_mask(self) -> np.ndarray:
        """The camera's validity mask (H, W), computed once (only for a size an EXR has)."""
        if self._valid is None:  # the writer's rule, lifted in bands of rows (large frames)

            self._valid = valid_mask(self.camera)
        return self._valid

    def _decode_png(self, path: Path, name: str) -> np.ndarray | None:
        """The decoded 8-bit RGB image (H, W, 3), or None with a problem."""
        from PIL import Image

        try:
            data = path.read_bytes()
            with Image.open(io.BytesIO(data)) as img:
                img.load()
                mode, pixels = img.mode, np.asarray(img)
        except OSError:
            if path.is_file():
                self.problems.append(f"{name}: does not decode as a PNG image")
            return None
        except Exception as err:  # Pillow's decoders raise several kinds on a bad file
            self.problems.append(f"{name}: does not decode as a PNG image ({one_line(err)})")
            return None
        if mode != "RGB" or pixels.dtype != np.uint8 or pixels.ndim != 3:
            self.problems.append(f"{name}: decodes as {mode}, not 8-bit RGB")
            return None
        if self.size is None or pixels.shape[:2] != (self.size[1], self.size[0]):
            return None  # the header check reported the size
        return pixels

    def _check_response(self, png: np.ndarray, rgb: np.ndarray, index: int, name: str,
                        exr: str) -> None:

        if png.shape != rgb.shape:
            return
        try:
            expected = apply_response(rgb, self.spec.response,
                                      np.random.default_rng([self.spec.seed, index]))
        except ValueError as err:  # an absurd noise model (numpy refuses the Poisson mean)
            self.problems.append(f"{name}: the spec's camera response cannot be applied to "
                                 f"{exr} ({one_line(err)})")
            return
        error = int(np.max(np.abs(expected.astype(np.int16) - png.astype(np.int16))))
        if error > RESPONSE_TOL_LEVELS:
            self.problems.append(f"{name}: is not the camera response of {exr}'s R, G, B "
                                 f"(off by up to {error} levels of 255)")


def _dataset_camera(raw: dict[str, Any], problems: list[str]) -> Any | None:
    """The camera of dataset.json's ``parameters``, checked against K/D/xi, width/height and
    the Kalibr form (exactly: every form is written from the same float64 values)."""

    record = raw.get("camera")
    if not isinstance(record, dict):
        return None  # reported with the size
    try:
        camera = UnifiedCamera.from_dict(_get(record, "parameters", dict, "camera.parameters",
                                              problems) or {}, where="camera.parameters")
    except Exception as err:  # garbage parameters: a problem line, not an exception
        if isinstance(record.get("parameters"), dict):  # the model names fields camera.NAME
            message = re.sub(r"^camera\.(?!parameters)", "camera.parameters.", one_line(err))
            problems.append(f"{DATASET_JSON}: {message}")
        return None
    if record.get("model") != UnifiedCamera.MODEL:
        problems.append(f"{DATASET_JSON}: camera.model: expected {UnifiedCamera.MODEL!r}, got "
                        f"{_short(record.get('model'))}")
    for key in ("width", "height"):
        if record.get(key) != getattr(camera, key):
            problems.append(f"{DATASET_JSON}: camera.{key}: {_short(record.get(key))}, but "
                            f"camera.parameters.{key} is {getattr(camera, key)}")
    K, D, xi = _matrix(record.get("K"), (3, 3)), _matrix(record.get("D"), (4,)), record.get("xi")
    if K is None or D is None or isinstance(xi, bool) or not isinstance(xi, int | float):
        problems.append(f"{DATASET_JSON}: camera.K/D/xi: must be a 3x3 matrix, 4 numbers and "
                        "a number")
    else:
        try:
            opencv = UnifiedCamera.from_opencv(K, D, xi, camera.width, camera.height)
        except CameraParameterError as err:
            problems.append(f"{DATASET_JSON}: camera.K/D/xi: not a camera ({one_line(err)})")
        else:
            _same_camera(opencv, camera, "camera.K/D/xi", problems)
    kalibr = record.get("kalibr", "missing")
    if camera.s != 0.0:
        if kalibr is not None:
            problems.append(f"{DATASET_JSON}: camera.kalibr: must be null for a camera with "
                            "skew (Kalibr's omni model has none)")
    elif not isinstance(kalibr, dict):
        problems.append(f"{DATASET_JSON}: camera.kalibr: must be an object (the Kalibr omni "
                        f"form of a camera without skew), got {_kind(kalibr)}")
    else:
        try:
            other = UnifiedCamera.from_kalibr(kalibr)
        except Exception as err:  # malformed Kalibr form
            problems.append(f"{DATASET_JSON}: camera.kalibr: not a camera ({one_line(err)})")
        else:
            _same_camera(other, camera, "camera.kalibr", problems)
    return camera


def _same_camera(other: Any, camera: Any, where: str, problems: list[str]) -> None:
    mine, theirs = camera.to_dict(), other.to_dict()
    differ = [k for k in mine if mine[k] != theirs[k]]
    if differ:
        k = differ[0]
        problems.append(f"{DATASET_JSON}: {where}: gives {k} = {theirs[k]!r}, but "
                        f"camera.parameters.{k} is {mine[k]!r}")


def _target_records(spec: Any) -> list[dict[str, Any]]:
    """dataset.json's ``targets`` as the writer makes them from ``spec``."""
    return [{"id": t.board.id, **t.board.record(), "T_world_target": t.T_world_target.tolist()}
            for t in spec.targets]


# ---------------------------------------------------------------------------------------------
# helpers on untrusted JSON
# ---------------------------------------------------------------------------------------------

_KINDS = {dict: "an object", list: "a list", str: "a string", int: "an integer",
          float: "a number", bool: "a boolean", type(None): "null"}


def _kind(value: Any) -> str:
    """What a JSON value is, with its article: ``an object``, ``a list``, ``null``..."""
    return _KINDS.get(type(value), f"a {type(value).__name__}")


def _get(obj: dict[str, Any], key: str, kind: type, where: str, problems: list[str]) -> Any:
    """``obj[key]`` if present and of ``kind`` (bool is not an int here), else None with a
    problem naming dataset.json and ``where``."""
    if key not in obj:
        problems.append(f"{DATASET_JSON}: {where}: missing")
        return None
    value = obj[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        problems.append(f"{DATASET_JSON}: {where}: must be {_KINDS[kind]}, got {_kind(value)}")
        return None
    return value


def _matrix(value: Any, shape: tuple[int, ...]) -> np.ndarray | None:
    """``value`` as a float64 array of ``shape`` with finite entries, else None."""
    if not _numbers_only(value):
        return None
    try:
        array = np.array(value, dtype=np.float64)
    except ValueError:  # ragged nesting
        return None
    if array.shape != shape or not np.isfinite(array).all():
        return None
    return array


def _numbers_only(value: Any) -> bool:
    """True for a (nested) list whose leaves are all JSON numbers (no bool, string, null)."""
    if isinstance(value, list):
        return all(_numbers_only(v) for v in value)
    return isinstance(value, int | float) and not isinstance(value, bool)


def _jsonable(value: Any) -> Any:
    """``value`` as dataset.json holds it (tuples become lists, arrays nested lists)."""
    return json.loads(json.dumps(value, default=lambda v: v.tolist()))


def _difference(stored: Any, expected: Any, where: str) -> str | None:
    """``where.path: stored vs expected`` at the first difference (numbers within POSE_ATOL,
    the tolerance of the float64 arithmetic that made them), None when they agree."""
    if isinstance(expected, dict):
        if not isinstance(stored, dict) or set(stored) != set(expected):
            return f"{where}: {_short(stored)}"
        for key in expected:
            found = _difference(stored[key], expected[key], f"{where}.{key}")
            if found:
                return found
        return None
    if isinstance(expected, list):
        if not isinstance(stored, list) or len(stored) != len(expected):
            return f"{where}: {_short(stored)}"
        for k, (a, b) in enumerate(zip(stored, expected, strict=True)):
            found = _difference(a, b, f"{where}[{k}]")
            if found:
                return found
        return None
    numbers = (int, float)
    if (isinstance(expected, numbers) and not isinstance(expected, bool)
            and isinstance(stored, numbers) and not isinstance(stored, bool)):
        return None if abs(stored - expected) <= POSE_ATOL else f"{where}: {stored!r}"
    return None if stored == expected and type(stored) is type(expected) else (
        f"{where}: {_short(stored)}")


def _inside(name: Any) -> bool:
    """True for a relative POSIX path that stays inside the dataset folder."""
    if not isinstance(name, str) or not name or "\\" in name or "\0" in name:
        return False
    path = PurePosixPath(name)
    return not path.is_absolute() and ".." not in path.parts and name == str(path)


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."

