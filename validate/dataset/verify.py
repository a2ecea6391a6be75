"""Integrity check of a dataset folder (``omnisynth verify DATASET``): one line per problem.

Every problem is one line that starts with the file it concerns, as a path inside the dataset
(``images/0003.png: ...``, ``dataset.json: frames[2] (0002).T_cam_world: ...``); an empty
list means the folder is what render/dataset.py wrote. Nothing here raises on a malformed
folder: a missing key, a wrong type, NaN or a file that is not what it claims is a problem
line. Mitsuba is never imported.

The quick check (``full=False``):

1. ``dataset.json`` exists (absent beside a ``frames/`` folder: an unfinished render, rerun
   the same command to resume), is a JSON object with ``format = "omnisynth-dataset"`` and a
   ``format_version`` this omnisynth knows (render.dataset_format.FORMAT_VERSIONS: each is
   checked by its own rules), and its ``camera`` gives the image size; a rig's ``rig`` lists
   its cameras (each a name that is also its folder, a camera record giving that camera's
   size and T_rig_cam, a 4 x 4 matrix), and every frame names one of them (``camera``; a
   one-camera dataset's frames name none); frames are unique by (camera, id);
2. the folder is not being written now (another process holds its lock, omnisynth.core.locking);
3. ``files`` maps paths inside the folder to sha256 digests: every listed file exists and
   matches its digest, and every frame's ``image`` and ``exr`` is listed under the names the
   writer gives them (``images/ID.png``, ``exr/ID.exr``; ``cam0/images/ID.png`` ... for a
   rig's camera ``cam0``: render.dataset_format.frame_paths); the IMU (a spec with ``[imu]``,
   render/spec_imu.py): dataset.json's ``imu`` record is there exactly when the embedded
   spec has an ``imu`` table, its ``sha256`` names exactly ``imu0/data.csv`` and
   ``imu0/truth.csv`` (render.dataset_format.IMU_FILES), each listed in ``files`` with the
   same digest (so both are checksummed like every listed file), and ``files`` lists those two
   exactly when there is an IMU and nothing else under ``imu0/`` beside them (this check reads
   only dataset.json's listing: files in the folder that nothing lists are never looked at,
   ``imu0/`` or any other);
4. image sizes, from the file headers: every PNG is 8-bit RGB of its camera's width x height
   (8-bit grayscale, PNG colour type 0, exactly when dataset.json's ``response.bayer.output``
   is "raw": the sensor's Bayer mosaic itself; the records' check holds that record to the
   spec's); every EXR has its camera's size and exactly the layers of ``render.exr_channels``.

The records' check (``full=False, records=True``: :func:`verify_inputs`, which ``validate``,
``motion`` and every command that compares with the truth run on their input) is the quick
check and items 7 to 10 below, which decode no file: about 0.1 s for 25 frames, so the truth a
validation compares with is the one the embedded spec makes (an edited ``camera.xi``, corner
or pose is refused). The full check (``full=True``, the default) adds the rest:

5. every PNG decodes completely; every EXR reads (render.exr.read_exr) with exactly the
   documented layers (render.dataset_format.exr_channels of the spec: EXR_CHANNELS, and
   ``vignetting`` where a camera's lens has vignetting, the layer then equal to
   render.lens.vignetting_layer; recorded as ``render.exr_channels``; a frame's predicted
   ``blur`` is checked with the records against render.dataset_format.target_blur),
   each of the camera's size and finite; its ``valid`` layer is the camera's validity mask
   (``camera.unproject(camera.pixel_grid())[1]``, pixel for pixel) and the geometry layers
   are 0 outside it;
6. the PNG is the camera response (render.response) of the EXR's R, G, B with the frame's
   seeded noise (the writer's rule), to one 8-bit level, of the same shape (a raw Bayer
   mosaic: one channel); with the fixed pattern of the frame's camera (the spec seed and its
   place in the rig, passed explicitly) and, with auto-exposure, at the frame's recorded
   ``auto_exposure.exposure``, which is itself re-derived from the EXR's layers
   (render.encode.frame_exposure: the board's pixels, their luminance statistic) and must
   agree with the record (validate/dataset/verify_full.py's AUTO_EXPOSURE_RTOL); items 5
   and 6 are the same for a camera with a timing (the valid mask and the response do not
   depend on when the rows were exposed: a rolling-shutter or motion-blurred dataset passes
   them as any other);
7. the ``camera`` record is one camera in all its forms: ``K``/``D``/``xi`` (what validate
   reads), ``parameters``, ``kalibr`` (None exactly when there is skew), width and height;
   beside them a timed camera's record holds ``timing`` (any model; item 8 checks it), a
   rig camera's record none (its timing is its ``rig.cameras`` entry's);
8. the embedded ``spec`` parses (render.spec.parse_spec, the files it names taken from
   dataset.json's ``inputs``, which the run key covers); its camera scaled to the dataset's
   size equals the dataset's camera; ``response``, ``targets`` and ``dataset`` (the
   card's licence, authors, description) are the spec's; ``render``
   holds a valid spp, variant and max_depth and ``seed`` an integer >= 0; the ``timing``
   of the ``camera`` record and of each ``rig.cameras`` entry is
   render.dataset_format.timing_record of that camera's timing in the spec (``time_offset``,
   ``exposure``, ``shutter``, ``line_delay``, ``convention``: copied, so exactly), there
   exactly when that timing is not the default (render/spec_cameras.py); and ``run_key``
   reproduces (render.dataset_format.run_key of the spec with the dataset's camera, render settings
   and seed, and the recorded ``software``), so nothing that made the images was edited;
9. a frame's ``auto_exposure`` record is there exactly when the spec's response has
   auto-exposure, its ``exposure`` a positive finite number; the frames are the spec's
   (render.scene.build_frames of that effective spec): the same ids in order (a dataset may
   hold only the first N, ``render --frames N``), the same ``T_cam_world`` and
   ``T_world_cam``, and per target the same ``T_cam_target``,
   ``object_points``, ``corners_valid`` and ``corners_px``; a sequence's frames the same
   ``timestamp_ns`` (and other frames none); a timed camera's frames the same ``t_frame_ns``
   (timestamp_ns + time_offset, integers: exactly; other frames none) and a rolling
   shutter's targets the same ``corner_times_ns`` (null where the corner is invalid, the
   others within verify_full.CORNER_TIME_TOL_ROWS x the line delay: the time is the row v of
   ``corners_px`` times the line delay; other targets none); ``motions`` are the spec's
   motions between the frames present;
10. the IMU's record and the frames' motion: ``imu`` is render.dataset_format.imu_record of
    the effective spec (its seed gives the noise's seed): ``rate_hz``, ``gravity``, the four
    ``noise`` values, ``accel_bias0``/``gyro_bias0``, ``seed``, the span (``samples``,
    ``first_ns``, ``last_ns``: render.imu.sample_times, nothing simulated), the ``spline``'s
    knots, ``folder``, ``files`` and ``conventions`` exactly (values copied from the spec),
    ``T_rig_imu`` within POSE_ATOL (made by sin and cos); one line at the first difference.
    Every frame of a spline sequence (``interpolation = "bspline"``, with or without an IMU)
    carries ``v_world_rig`` (m/s, world) and ``omega_rig`` (rad/s, rig frame) equal to
    render.dataset_format.frame_motion(spec)[timestamp_ns] within verify_full.MOTION_ATOL;
    the frames of other views carry neither.

The full check's last item, after the frames:

11. ``imu0/data.csv`` and ``imu0/truth.csv`` are the bytes render.dataset_format.imu_files
    makes of the spec (what the writer wrote: about 0.35 s for 30 s at 200 Hz), so a sample
    edited with its checksums updated is caught; the line names the file, its first differing
    line, the sample's timestamp and the column (a missing file is the checksum's line only).

The card files (README.md, contact_sheet.png) are listed in ``files`` and checked like every
listed file; a dataset written before them lists neither and verifies as it did. A folder
unpacked from a PNG-only pack holds ``pack.json`` (validate/dataset/pack_manifest.py): the EXRs
it names must be exactly every frame's and absent, every other file is checked, and the checks
that need an EXR are skipped and said to be (``notes``). An archive (``omnisynth pack``) is
checked by validate/dataset/archive.py through this module.

A navigation memory is a dataset like any other: its embedded spec lists the teach views
(omnisynth/navigation/spec.py), so the run key and the poses are checked as for a render.

Frames are checked in parallel by threads (:func:`check_workers`: one per core, fewer where
their frames' layers would not fit :data:`VERIFY_MEMORY_BYTES`). Threads, not processes: a
process forked from one that runs OpenEXR's or Dr.Jit's thread pools (a render, a test
session) deadlocks in OpenEXR's reader (its pool's threads are not in the child: seen), and a
spawned one imports numpy, OpenEXR and omnisynth again (about a second, the length of the
whole check). The sha256, Pillow's decoder and numpy's response run outside the GIL;
OpenEXR's Python reader holds it (a pure-Python loop beside it ran at 45 % of its speed) and
redirects file descriptor 2 to catch its messages (validate.dataset.problems.native_stderr),
so EXR reads go one at a time under that function's lock, and progress is reported under it
too (a bar drawn while fd 2 is redirected would be lost). A frame's lines are its own list,
printed in frame order: the output is that of one thread.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core import locking
from omnisynth.core.reporting import one_line
from omnisynth.render.allocator import retain_freed_memory
from omnisynth.render.dataset_format import (
    FORMAT_VERSION,
    FORMAT_VERSIONS,
    IMU_FILES,
    IMU_FOLDER,
    frame_paths,
    input_files,
)
from omnisynth.render.spec_cameras import MAX_NAME_CHARS, MAX_RIG_CAMERAS, RESERVED_NAMES
from omnisynth.validate.dataset.pack_manifest import read_left_out, skipped_notes
from omnisynth.validate.dataset.problems import (
    DATASET_JSON,
    NATIVE_STDERR_LOCK,
    FrameEntry,
    check_layers,
    exr_reason,
    get_field,
    inside_folder,
    kind_of,
    matrix_of,
    native_stderr,
    recorded_channels,
    safe_name,
    short,
)
from omnisynth.validate.dataset.verify_full import FullCheck, raw_bayer_record
from omnisynth.validate.errors import ValidationError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_RGB = 2
"""PNG colour type of truecolour RGB without alpha (PNG specification, IHDR)."""
PNG_GRAY = 0
"""PNG colour type of greyscale (PNG specification, IHDR): a raw Bayer sensor's mosaic."""
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_CAMERA_NAME = re.compile(r"^[A-Za-z0-9_-]+$")
"""A rig camera's name as the spec allows it (render/spec_cameras.py)."""

Size = tuple[int, int]

VERIFY_MEMORY_BYTES = 2 << 30
"""Memory the frames checked at once may hold: a frame's EXR layers, its PNG and the response's
buffers are about :data:`FRAME_BYTES_PER_PIXEL` bytes a pixel (a 640x480 frame: 33 MB, a
4096x4096 frame 1.5 GB, checked one at a time)."""
FRAME_BYTES_PER_PIXEL = 110
"""11 float32 layers (44 B), their RGB stacked (12 B), the noisy signal and its draws (12 +
6 B), the curve's float64 band, the decoded PNG (3 B) and the difference (6 B), with slack."""


def check_workers(frames: int, width: int | None, height: int | None) -> int:
    """Threads that check frames at once: one per core, at most one per frame, and no more
    than :data:`VERIFY_MEMORY_BYTES` / (``FRAME_BYTES_PER_PIXEL`` x pixels) (at least 1)."""
    workers = min(os.cpu_count() or 1, max(frames, 1))
    if width and height:
        workers = min(workers, max(1, VERIFY_MEMORY_BYTES // (FRAME_BYTES_PER_PIXEL * width
                                                               * height)))
    return workers


def _checked_frames(check: Callable[[int], list[str]], count: int, workers: int,
                    progress: Callable[[int, int], None] | None) -> list[list[str]]:
    """``check(k)`` for every frame k, in order, in ``workers`` threads (here for one);
    ``progress`` after each, in order, under native_stderr's lock (see the module)."""
    out: list[list[str]] = []
    if workers <= 1:
        for k in range(count):
            out.append(check(k))
            if progress:
                progress(k + 1, count)
        return out
    with ThreadPoolExecutor(workers, thread_name_prefix="omnisynth-verify") as pool:
        for lines in pool.map(check, range(count)):
            out.append(lines)
            if progress:
                with NATIVE_STDERR_LOCK:
                    progress(len(out), count)
    return out


def verify_dataset(root: Path, full: bool = True,
                   progress: Callable[[int, int], None] | None = None,
                   notes: list[str] | None = None, records: bool = False,
                   workers: int | None = None) -> list[str]:
    """The problems of the dataset folder ``root``, one line each (see the module docstring);
    ``full=False`` runs the quick check only, with ``records=True`` also the records' checks
    (items 7 to 10). ``progress(done, total)`` is called after each frame's checks, in frame
    order. ``notes`` receives a line for each check that could not run (a PNG-only pack's EXR
    checks), which is no problem but must not pass unsaid. ``workers``: frames checked at
    once (default :func:`check_workers`; the lines are the same for any number)."""
    root = Path(root)
    if locking.is_locked(root):
        return [f"{locking.locked_message(root)}: verify it when the writer has finished"]
    if full:
        retain_freed_memory()  # a frame's arrays reuse the last one's pages (render/allocator)
    with np.errstate(all="ignore"):  # garbage numbers are problem lines, not warnings
        return _verify(root, full, progress, notes if notes is not None else [],
                       records or full, workers)


def _verify(root: Path, full: bool, progress: Callable[[int, int], None] | None,
            notes: list[str], records: bool, workers: int | None) -> list[str]:
    problems: list[str] = []
    raw = _read_dataset_json(root, problems)
    if raw is None:
        return problems
    left_out = read_left_out(root, raw, problems)  # a PNG-only pack's EXRs: not here
    notes += skipped_notes(left_out, full)
    if full or records:  # the files it was made from: what dataset.json lets us check
        for item in input_files(raw):
            if item.embedded and not item.checkable:
                problems.append(f"dataset.json: inputs[{item.name[:80]}]: {item.note}")
            elif not item.embedded:
                notes.append(f"inputs[{item.name[:80]}]: {item.note}")
    size = _camera_size(raw, problems)
    sizes = _camera_sizes(raw, size, problems)  # each camera folder's ("" for one camera)
    files = _listed_files(raw, problems)
    _check_imu_entry(raw, files, problems)
    frames = _frame_entries(raw, sizes, problems)
    mono = raw_bayer_record(raw.get("response"))  # the PNGs are raw Bayer mosaics (8-bit gray)
    full_check = (FullCheck(raw, sizes, problems, len(frames), raw["format_version"],
                            images=full) if records else None)
    if full_check is not None:
        notes += full_check.notes
    hashed: set[str] = set()

    def check(k: int) -> list[str]:
        """Frame k's lines, in the order one thread gives them (its files, then contents)."""
        frame = frames[k]
        lines: list[str] = []
        names = _frame_files(frame, files, lines)
        for key, name in list(names.items()):
            if name in left_out:  # absent by the pack's manifest: nothing to read
                del names[key]
                continue
            _check_file(root, name, files[name], lines)
        own_size = None if frame.camera is None else sizes.get(frame.camera)
        if own_size is not None:
            if "image" in names:
                _check_png_header(root / names["image"], names["image"], own_size, lines,
                                  mono)
            if "exr" in names and not full:
                _check_exr_header(root / names["exr"], names["exr"], own_size, lines,
                                  recorded_channels(raw))
        if full_check is not None:
            lines += full_check.frame(root, frame, names)
        return lines

    for frame in frames:  # the names the frames list, checked or not (the rest are the card's)
        for key in ("image", "exr"):
            name = frame.raw.get(key)
            if isinstance(name, str) and name in (files or {}):
                hashed.add(name)
    known = [s for s in sizes.values() if s is not None]
    largest = max(known, key=lambda s: s[0] * s[1]) if known else (None, None)
    n = workers or check_workers(len(frames), *largest)
    if not full:
        n = 1  # the quick and the records' checks: a few ms a frame
    for lines in _checked_frames(check, len(frames), n, progress):
        problems += lines
    for name in sorted(set(files or {}) - hashed):  # listed but no frame's (the card): checked
        _check_file(root, name, files[name], problems)
    if full and full_check is not None:
        problems += full_check.imu_files(root)  # re-derived from the spec (item 11)
    return problems


def verify_inputs(root: Path) -> None:
    """Refuse a dataset that fails the quick check or the records' checks (the camera's forms
    agree, the spec reproduces the camera, the run key, every pose and corner: the truth a
    validation compares with), with ONE line: the count and the first problem (``omnisynth
    verify`` lists them all). Only the checks that decode the images stay behind ``verify``."""
    problems = verify_dataset(root, full=False, records=True)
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
        started = [p for p in (root / "frames", *sorted(root.glob("*/frames"))) if p.is_dir()]
        if started:
            shown = f"{started[0].relative_to(root).as_posix()}/"
            problems.append(f"{DATASET_JSON}: not found; {shown} exists, so the render did not "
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
        problems.append(f"{DATASET_JSON}: not a JSON object ({kind_of(raw)}); not an omnisynth "
                        "dataset")
        return None
    if raw.get("format") != "omnisynth-dataset":
        problems.append(f"{DATASET_JSON}: format: expected 'omnisynth-dataset', got "
                        f"{short(raw.get('format'))}; not an omnisynth dataset")
        return None

    version = raw.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version not in \
            FORMAT_VERSIONS:
        problems.append(f"{DATASET_JSON}: format_version: {short(version)} is not a version "
                        f"this omnisynth reads (it reads {', '.join(map(str, FORMAT_VERSIONS))}"
                        f"; it writes {FORMAT_VERSION})")
        return None
    return raw


def _camera_size(raw: dict[str, Any], problems: list[str]) -> Size | None:
    """(width, height) of dataset.json's camera, or None with a problem."""
    camera = get_field(raw, "camera", dict, "camera", problems)
    if camera is None:
        return None
    return _record_size(camera, "camera", problems)


def _camera_sizes(raw: dict[str, Any], size: Size | None, problems: list[str]
                  ) -> dict[str, Size | None]:
    """Each frame folder's camera size: ``{"": size}`` for a one-camera dataset, the rig's
    camera names (their folders) -> their records' (width, height) for a rig (None where the
    record gives none); the ``rig`` entry's structure is checked here, a problem line for each
    fault (its camera records' contents are the records' check's: verify_full)."""
    if "rig" not in raw:
        return {"": size}
    rig = get_field(raw, "rig", dict, "rig", problems)
    cameras = None if rig is None else get_field(rig, "cameras", list, "rig.cameras", problems)
    if cameras is None:
        return {}
    if not 1 <= len(cameras) <= MAX_RIG_CAMERAS:
        problems.append(f"{DATASET_JSON}: rig.cameras: must list 1 to {MAX_RIG_CAMERAS} "
                        f"cameras, got {len(cameras)}")
    sizes: dict[str, Size | None] = {}
    for k, entry in enumerate(cameras):
        where = f"rig.cameras[{k}]"
        if not isinstance(entry, dict):
            problems.append(f"{DATASET_JSON}: {where}: must be an object, got {kind_of(entry)}")
            continue
        name = get_field(entry, "name", str, f"{where}.name", problems)
        if name is None:
            continue
        if (not _CAMERA_NAME.match(name) or len(name) > MAX_NAME_CHARS or not safe_name(name)
                or name in RESERVED_NAMES):
            problems.append(f"{DATASET_JSON}: {where}.name: {short(name)} is not a camera "
                            f"folder (1 to {MAX_NAME_CHARS} letters, digits, '_' or '-', not "
                            f"one of {', '.join(sorted(RESERVED_NAMES))})")
            continue
        if name in sizes:
            problems.append(f"{DATASET_JSON}: {where}.name: {name!r} names another camera too")
            continue
        if entry.get("folder") != name:
            problems.append(f"{DATASET_JSON}: {where}.folder: {short(entry.get('folder'))}, "
                            f"but the folder of camera {name!r} is {name!r}")
        if matrix_of(entry.get("T_rig_cam"), (4, 4)) is None:
            problems.append(f"{DATASET_JSON}: {where}.T_rig_cam: must be a 4x4 array of "
                            "finite numbers")
        record = get_field(entry, "camera", dict, f"{where}.camera", problems)
        sizes[name] = None if record is None else _record_size(record, f"{where}.camera",
                                                               problems)
    return sizes


def _record_size(record: dict[str, Any], where: str, problems: list[str]) -> Size | None:
    """(width, height) of a camera record, or None with a problem naming ``where``."""
    size = []
    for key in ("width", "height"):
        value = get_field(record, key, int, f"{where}.{key}", problems)
        if value is not None and value < 1:
            problems.append(f"{DATASET_JSON}: {where}.{key}: must be >= 1 pixel, got {value}")
            value = None
        size.append(value)
    return None if None in size else (size[0], size[1])


def _listed_files(raw: dict[str, Any], problems: list[str]) -> dict[str, str] | None:
    """``files`` (name -> sha256) with the malformed entries reported and left out; None when
    ``files`` itself is missing or not an object."""
    files = get_field(raw, "files", dict, "files", problems)
    if files is None:
        return None
    out = {}
    for name, digest in files.items():
        if not inside_folder(name):
            problems.append(f"{DATASET_JSON}: files: {short(name)} is not a relative path "
                            "inside the dataset")
        elif not isinstance(digest, str) or not _SHA256.match(digest):
            problems.append(f"{DATASET_JSON}: files[{name!r}]: not a sha256 digest (64 hex "
                            f"digits), got {short(digest)}")
        else:
            out[name] = digest
    return out


def _check_imu_entry(raw: dict[str, Any], files: dict[str, str] | None, problems: list[str]
                     ) -> None:
    """The ``imu`` record's place (item 3): there exactly when the embedded spec has an
    ``imu`` table (the spec itself is the records' check's: a spec with the table that parses
    has an IMU); its ``sha256`` names exactly IMU_FILES, each listed in ``files`` with the same
    digest (so the files' checksums are the ones checked); ``files`` lists the IMU's two files
    exactly when there is an IMU, and nothing else under ``imu0/`` with one."""
    spec = raw.get("spec")
    wants = isinstance(spec, dict) and "imu" in spec
    listed = sorted(n for n in (files or {}) if n.startswith(f"{IMU_FOLDER}/"))
    if wants:
        odd = [n for n in listed if n not in IMU_FILES]
        if odd:
            problems.append(f"{DATASET_JSON}: files: {short(odd[0])} is not one of the IMU's "
                            f"files ({', '.join(IMU_FILES)})")
    else:
        stray = [n for n in listed if n in IMU_FILES]  # a rig camera may be named imu0
        if stray:
            problems.append(f"{DATASET_JSON}: files: {', '.join(stray)} listed, but the spec "
                            "has no [imu] (the dataset has no IMU)")
    if "imu" not in raw:
        if wants:
            problems.append(f"{DATASET_JSON}: imu: missing, but the spec has [imu] (the IMU's "
                            f"record: rate, noise, pose, the sha256 of {', '.join(IMU_FILES)})")
        return
    if isinstance(spec, dict) and not wants:
        problems.append(f"{DATASET_JSON}: imu: the spec has no [imu], so the dataset has no "
                        "IMU record")
        return
    record = get_field(raw, "imu", dict, "imu", problems)
    digests = None if record is None else get_field(record, "sha256", dict, "imu.sha256",
                                                    problems)
    if digests is None:
        return
    if sorted(digests) != sorted(IMU_FILES):
        problems.append(f"{DATASET_JSON}: imu.sha256: must name exactly "
                        f"{', '.join(IMU_FILES)}, got {short(sorted(digests))}")
    for name in IMU_FILES:
        if name not in digests or files is None:
            continue
        if name not in files:
            problems.append(f"{DATASET_JSON}: imu.sha256[{name!r}]: {name} is not listed in "
                            "files (no checksum)")
        elif digests[name] != files[name]:
            problems.append(f"{DATASET_JSON}: imu.sha256[{name!r}]: {short(digests[name])} "
                            f"differs from files[{name!r}]")


def _frame_entries(raw: dict[str, Any], sizes: dict[str, Size | None], problems: list[str]
                   ) -> list[FrameEntry]:
    """The frames that are JSON objects (the others reported), with their ids and cameras
    checked: a rig's frame names one of ``sizes``' cameras, a one-camera dataset's none; no
    (camera, id) twice."""
    frames = get_field(raw, "frames", list, "frames", problems)
    if frames is None:
        return []
    rig = "rig" in raw
    out, seen = [], set()
    for k, entry in enumerate(frames):
        if not isinstance(entry, dict):
            problems.append(f"{DATASET_JSON}: frames[{k}]: must be an object, got "
                            f"{kind_of(entry)}")
            continue
        frame_id = get_field(entry, "id", str, f"frames[{k}].id", problems)
        camera: str | None = ""
        if rig:
            camera = entry.get("camera")
            if not isinstance(camera, str) or camera not in sizes:
                problems.append(f"{DATASET_JSON}: frames[{k}].camera: must name one of the "
                                f"rig's cameras ({', '.join(map(repr, sizes)) or 'none'}), got "
                                f"{short(camera)}")
                camera = None
        elif "camera" in entry:
            problems.append(f"{DATASET_JSON}: frames[{k}].camera: a one-camera dataset's frames "
                            f"name no camera (there is no rig), got {short(entry['camera'])}")
        if frame_id is not None and camera is not None:
            if (camera, frame_id) in seen:
                problems.append(f"{DATASET_JSON}: frames[{k}].id: {frame_id!r} appears twice"
                                + (f" for camera {camera!r}" if camera else ""))
            seen.add((camera, frame_id))
        out.append(FrameEntry(index=k, id=frame_id, raw=entry, camera=camera))
    return out


def _frame_files(frame: FrameEntry, files: dict[str, str] | None, problems: list[str]
                 ) -> dict[str, str]:
    """The frame's ``image`` and ``exr`` names that are well formed and listed in ``files``
    (none when ``files`` is malformed, which is reported once)."""
    names = {}
    own = (None if frame.id is None or frame.camera is None else
           frame_paths(f"{frame.camera}/" if frame.camera else "", frame.id))
    for key in ("image", "exr"):
        name = get_field(frame.raw, key, str, f"frames[{frame.index}].{key}", problems)
        if name is None:
            continue
        if own is not None and name != own[key]:
            shown = f"{frame.camera}/{frame.id}" if frame.camera else frame.id
            problems.append(f"{frame.where}.{key}: {name!r}, but frame {shown}'s "
                            f"{key} is {own[key]}")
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


def _check_png_header(path: Path, name: str, size: tuple[int, int], problems: list[str],
                      mono: bool = False) -> None:
    """PNG signature, IHDR size, bit depth 8 and colour type RGB (``mono``: greyscale, the
    raw Bayer mosaic of a response whose ``bayer.output`` is "raw")."""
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
    if mono and (depth != 8 or colour != PNG_GRAY):
        problems.append(f"{name}: not 8-bit grayscale, the raw Bayer mosaic dataset.json's "
                        f"response.bayer.output = 'raw' gives (bit depth {depth}, PNG colour "
                        f"type {colour})")
    elif not mono and (depth != 8 or colour != PNG_RGB):
        problems.append(f"{name}: not 8-bit RGB (bit depth {depth}, PNG colour type {colour}"
                        + ("; 8-bit grayscale is a raw Bayer mosaic, which dataset.json's "
                           "response does not give" if (depth, colour) == (8, PNG_GRAY) else "")
                        + ")")


def _check_exr_header(path: Path, name: str, size: tuple[int, int], problems: list[str],
                      expected: tuple[str, ...]) -> None:
    """The EXR header's data window and channel names (``expected``: problems.
    recorded_channels; the quick check reads no pixels)."""
    import OpenEXR

    if not path.is_file():
        return
    try:
        with native_stderr() as said, OpenEXR.File(str(path), header_only=True) as exr:
            header = exr.header()
            lo, hi = header["dataWindow"]
            channels = [c.name for c in header["channels"]]
    except Exception as err:  # OpenEXR raises RuntimeError, ValueError... on a bad file
        problems.append(f"{name}: not a readable EXR ({exr_reason(err, said)})")
        return
    check_layers(name, channels, problems, expected)
    width, height = int(hi[0]) - int(lo[0]) + 1, int(hi[1]) - int(lo[1]) + 1
    if (width, height) != size:
        problems.append(f"{name}: {width}x{height} pixels, the camera's size is "
                        f"{size[0]}x{size[1]}")


# ---------------------------------------------------------------------------------------------
# the full check: contents, spec, truth
# ---------------------------------------------------------------------------------------------


# ---------------------------------------------------------------------------------------------
# helpers on untrusted JSON
# ---------------------------------------------------------------------------------------------
