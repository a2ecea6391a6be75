"""Property-based tests (hypothesis): a randomly broken input is accepted or refused with ONE
line naming what is wrong, never another exception, a crash or a traceback.

(a) Specs: each shipped spec (scenes/*.toml, read with tomllib) gets one or two random
    mutations (a key dropped, a value replaced by one of another type or a random one of its
    own type, a nested value replaced, an unknown key added), is written back with the small
    TOML writer below (:func:`dumps_toml`, checked to round-trip) and checked:

    * dataset specs: ``omnisynth render SPEC --out DIR --dry-run`` exits 0 or 2, with one
      ``omnisynth: error: ...`` line on stderr for 2, and writes nothing; for a few examples
      the real ``render ... --frames 1 --resolution 40x30 --spp 1`` exits 0 (a dataset) or 2
      (one line, nothing written);
    * navigation specs: ``load_navigation_spec`` and the truth of the teach views
      (``build_frames``) succeed or raise SpecError / CameraParameterError with one line.

    The around_target specs' ``views.max_attempts`` is lowered from the default 20000 to 500
    before mutating (the shipped views need a few dozen attempts): a mutation that makes the
    views impossible to place then fails in milliseconds instead of ~7 s (itself a finding).

(b) Calibration files (OpenCV FileStorage YAML written with cv2.FileStorage, a Kalibr camchain,
    omnisynth JSON): fields dropped or replaced, bytes truncated, flipped, inserted or deleted;
    ``read_result(path, 640, 480)`` returns a 640x480 camera or raises ValidationError with one
    line. It runs in a forked child (reading the file three times): OpenCV corrupts the heap
    on some malformed matrices, and a crash must fail this test, not end the test run.

Children forked here (to survive a crash or a runaway allocation) have their address space
limited to what they use plus 4 GiB, so a mutation that allocates without bound fails as a
MemoryError instead of exhausting the machine.
"""

from __future__ import annotations

import contextlib
import copy
import faulthandler
import io
import json
import math
import os
import pickle
import re
import resource
import select
import signal
import subprocess
import sys
import tempfile
import tomllib
import traceback
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

from omnisynth.commands import main
from tests.conftest import SCENES
from tests.stderr_capture import printed_warnings

SPECS = sorted(p.name for p in SCENES.glob("*.toml"))
NAVIGATION_SPECS = [n for n in SPECS if n.startswith("navigation")]
DATASET_SPECS = [n for n in SPECS if n not in NAVIGATION_SPECS]
ONE_LINE = re.compile(r"^omnisynth( [a-z]+)?: error: \S")
QUICK_ATTEMPTS = 500

FUZZ = os.environ.get("OMNISYNTH_FUZZ") == "1"
"""The fuzz lane (README, "Tests"): ``OMNISYNTH_FUZZ=1`` draws new examples on every run. By
default the draws are derandomized (the same examples from the tests' own source every run),
so the README's test command and CI give one answer; a case the fuzz lane finds is kept as an
explicit test (tests/render/cameras/test_cameras.py: the 10**400 width)."""
COMMON = {"deadline": None, "database": None, "derandomize": not FUZZ,
          "suppress_health_check": [HealthCheck.function_scoped_fixture, HealthCheck.too_slow]}

# ---------------------------------------------------------------------------------------------
# a tiny TOML writer
# ---------------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return "".join(out) + '"'


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _toml_string(key)


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}"
                                for k, v in value.items()) + " }"
    raise TypeError(f"no TOML for {type(value).__name__}")


def _array_of_tables(value: object) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def _emit(lines: list[str], path: list[str], table: dict) -> None:
    for key, value in table.items():
        if not isinstance(value, dict) and not _array_of_tables(value):
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in table.items():
        sub = [*path, _toml_key(key)]
        if isinstance(value, dict):
            lines += ["", f"[{'.'.join(sub)}]"]
            _emit(lines, sub, value)
        elif _array_of_tables(value):
            for item in value:
                lines += ["", f"[[{'.'.join(sub)}]]"]
                _emit(lines, sub, item)


def dumps_toml(data: dict) -> str:
    """``data`` (str keys; bool, int, float incl. nan/inf, str, list, dict values) as TOML:
    scalars first, then ``[tables]`` and ``[[arrays of tables]]``, inline tables inside
    arrays that mix tables with other values."""
    lines: list[str] = []
    _emit(lines, [], data)
    return "\n".join(lines) + "\n"


def same(a: object, b: object) -> bool:
    """Equality that counts NaN equal to NaN and keeps bool apart from int."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@pytest.mark.parametrize("name", SPECS)
def test_toml_writer_round_trips_every_shipped_spec(name):
    data = tomllib.loads((SCENES / name).read_text())
    assert same(tomllib.loads(dumps_toml(data)), data)


def test_toml_writer_round_trips_awkward_values():
    data = {"B\n": 1, "a b": "q\"\\\x00\x7f\n", "n": [math.nan, math.inf, -math.inf, -0.0, 1e308],
            "mixed": [1, {"x": [{"y": True}]}, "s"], "big": 10**30,
            "t": {"sub": {"deep": [[1, 2], []]}, "aot": [{"k": 1, "sub": {"z": 2}}, {}]}}
    assert same(tomllib.loads(dumps_toml(data)), data)


# ---------------------------------------------------------------------------------------------
# mutations
# ---------------------------------------------------------------------------------------------

TEXT = st.one_of(
    st.text(alphabet=st.characters(exclude_categories=("Cs",)), max_size=8),
    st.sampled_from(["", "870.6", "nan", "inf", "true", "1e9", "list", "motions",
                     "around_target", "board", "sphere", "checkerboard", "srgb", "gamma",
                     "linear", "llvm_ad_mono", "x" * 300]))
INTS = st.one_of(
    st.integers(-2**31, 2**31),
    st.sampled_from([0, -1, 1, 2, 3, 7, 8, 1000, 1001, 65536, 65537, 100000, 2**63 - 1,
                     -2**63, 10**30, 10**400]))
"""Integers; widths of 2^33..2^58 are left out on purpose: with a height of a few hundred
they make check_camera_usable allocate tens of GB (its grid is sized for moderate aspect
ratios), which a test machine shared with others must not try; see test_bad_inputs."""
FLOATS = st.one_of(
    st.floats(),
    st.sampled_from([0.0, -0.0, 1e-9, -1.0, 0.5, 3.0, 1e300, 1e308, -1e308, math.nan, math.inf,
                     -math.inf]))
SCALARS = st.one_of(TEXT, st.booleans(), INTS, FLOATS)
KEYS = st.text(alphabet=st.characters(exclude_categories=("Cs",)), min_size=1, max_size=8)
TABLES = st.dictionaries(KEYS, SCALARS, max_size=3)
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=6), TABLES,
                   st.lists(TABLES, min_size=1, max_size=3))


def _paths(node: object, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and list indices) to a value inside ``node``."""
    out: list[tuple] = []
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, value in items:
        out.append((*prefix, key))
        out += _paths(value, (*prefix, key))
    return out


def _tables(node: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if isinstance(node, dict) else []
    items = node.items() if isinstance(node, dict) else enumerate(node) \
        if isinstance(node, list) else ()
    for key, value in items:
        out += _tables(value, (*prefix, key))
    return out


def _at(node: object, path: tuple) -> object:
    for key in path:
        node = node[key]  # type: ignore[index]
    return node


BY_KIND = {"str": TEXT, "bool": st.booleans(), "number": st.one_of(INTS, FLOATS),
           "list": st.lists(SCALARS, max_size=6), "dict": TABLES,
           "array of tables": st.lists(TABLES, min_size=1, max_size=3)}


def _kind(value: object) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float):
        return "number"
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        return "array of tables"
    return type(value).__name__


def _other_kind_value(draw: st.DrawFn, old: object) -> object:
    """A random value of another kind than ``old``'s (a string for a number, ...)."""
    kind = draw(st.sampled_from([k for k in BY_KIND if k != _kind(old)]))
    return draw(BY_KIND[kind])


def _same_kind_value(draw: st.DrawFn, old: object) -> object:
    """A random value of ``old``'s own kind (a number out of range, a list of another
    length made of its own or random items, another string, another table)."""
    if isinstance(old, bool):
        return not old
    if isinstance(old, int | float):
        return draw(st.one_of(INTS, FLOATS))
    if isinstance(old, str):
        return draw(TEXT)
    if isinstance(old, list):
        pool = st.sampled_from(old) if old else SCALARS
        return draw(st.lists(st.one_of(pool, SCALARS), max_size=6))
    return draw(TABLES)


def mutate(draw: st.DrawFn, data: dict) -> tuple[dict, list[str]]:
    """One or two mutations of a copy of ``data``; returns it and what was done."""
    data = copy.deepcopy(data)
    done = []
    for _ in range(draw(st.integers(1, 2))):
        paths = _paths(data)
        kind = draw(st.sampled_from(["drop", "retype", "revalue", "add"]))
        if kind == "add" or not paths:
            where = draw(st.sampled_from(_tables(data)))
            key = draw(st.one_of(st.sampled_from(["extra", "spp", "fu", "mode", "frames"]), KEYS))
            value = draw(VALUES)
            _at(data, where)[key] = value  # type: ignore[index]
            done.append(f"add {'.'.join(map(str, (*where, key)))} = {value!r}")
            continue
        depth = draw(st.sampled_from(sorted({len(p) for p in paths})))  # top-level tables
        path = draw(st.sampled_from([p for p in paths if len(p) == depth]))  # as often as leaves
        parent, key = _at(data, path[:-1]), path[-1]
        old = parent[key]  # type: ignore[index]
        if kind == "drop":
            del parent[key]  # type: ignore[arg-type]
            done.append(f"drop {'.'.join(map(str, path))}")
            continue
        if kind == "retype":
            new = _other_kind_value(draw, old)
        else:
            new = _same_kind_value(draw, old)
        parent[key] = new  # type: ignore[index]
        done.append(f"set {'.'.join(map(str, path))} = {new!r} (was {old!r})")
    return data, done


def base_spec(name: str) -> dict:
    data = tomllib.loads((SCENES / name).read_text())
    views = data.get("views")
    if isinstance(views, dict) and views.get("mode") == "around_target":
        views["max_attempts"] = QUICK_ATTEMPTS
    return data


def write_spec(folder: Path, data: dict) -> Path:
    text = dumps_toml(data)
    assert same(tomllib.loads(text), data), "the test's TOML writer did not round-trip"
    path = folder / "spec.toml"
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------
# running in a forked child: crashes and runaway allocations stay there
# ---------------------------------------------------------------------------------------------

CHILD_MEMORY = 4 * 2**30
CHILD_TIMEOUT_S = 60


def _limit_memory(extra: int) -> None:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            used = int(line.split()[1]) * 1024
            resource.setrlimit(resource.RLIMIT_AS, (used + extra, used + extra))
            return


def isolated(fn, *args):
    """``fn(*args)`` in a forked child: ("ok", value), ("raised", type name, message, last
    traceback line), ("crashed", signal name) or ("timeout", seconds)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns
        os.close(r)
        faulthandler.disable()  # its crash is reported as an outcome, not dumped on stderr
        try:
            try:
                _limit_memory(CHILD_MEMORY)
                result = ("ok", fn(*args))
            except BaseException as exc:
                last = traceback.format_exception_only(type(exc), exc)[-1].strip()
                result = ("raised", type(exc).__name__, str(exc), last)
            payload = pickle.dumps(result)
        except BaseException as exc:
            payload = pickle.dumps(("raised", "PicklingError", repr(exc), ""))
        with os.fdopen(w, "wb") as pipe:
            pipe.write(payload)
        os._exit(0)
    os.close(w)
    chunks = []
    with os.fdopen(r, "rb") as pipe:
        while True:
            ready, _, _ = select.select([pipe], [], [], CHILD_TIMEOUT_S)
            if not ready:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return ("timeout", CHILD_TIMEOUT_S)
            chunk = pipe.read1(1 << 16)
            if not chunk:
                break
            chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        return ("crashed", signal.Signals(os.WTERMSIG(status)).name)
    return pickle.loads(b"".join(chunks)) if chunks else ("crashed", f"exit {status}")



def run_main(argv: list[str]) -> tuple[int | None, str, str]:
    """main(argv) with its own stdout / stderr (warnings included, as the shell shows them):
    (exit status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
            printed_warnings(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else 1
    return code, out.getvalue(), err.getvalue()


def assert_one_line_refusal(err: str, shown: str) -> None:
    lines = err.split("\n")
    assert len(lines) == 2 and lines[1] == "" and "\r" not in err and lines[0].strip(), \
        "stderr must be exactly one non-empty line" + shown
    assert ONE_LINE.match(lines[0]), "expected 'omnisynth: error: ...'" + shown
    assert "out of memory" not in lines[0], \
        "a spec must be refused naming its field before anything allocates" + shown


@pytest.fixture(scope="module")
def mitsuba_variant(mitsuba_llvm):
    """Mitsuba imported and its variant set once (the dry run checks the variant); restored
    if an example changed it."""
    yield mitsuba_llvm
    if mitsuba_llvm.variant() != "llvm_ad_rgb":
        mitsuba_llvm.set_variant("llvm_ad_rgb")


def _restore_variant(mi) -> None:
    if mi.variant() != "llvm_ad_rgb":
        mi.set_variant("llvm_ad_rgb")


# ---------------------------------------------------------------------------------------------
# (a) specs
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", DATASET_SPECS)
@settings(max_examples=150, **COMMON)
@given(data=st.data())
def test_mutated_dataset_spec_dry_run_is_accepted_or_refused_in_one_line(
        name, data, tmp_path, mitsuba_variant):
    spec, done = mutate(data.draw, base_spec(name))
    note(f"mutations of {name}: {done}")
    work = Path(tempfile.mkdtemp(dir=tmp_path))
    path = write_spec(work, spec)
    out = work / "out"
    code, stdout, err = run_main(["render", str(path), "--out", str(out), "--dry-run"])
    _restore_variant(mitsuba_variant)
    shown = f"\n  {name} with {done}\n  exit: {code}\n  stderr: {err!r}"
    assert "Traceback" not in err + stdout, shown
    assert code in (0, 2), shown
    if code == 2:
        assert_one_line_refusal(err, shown)
    else:
        assert "dry run" in stdout, shown
    assert not out.exists(), "--dry-run wrote the output folder" + shown
    assert sorted(p.name for p in work.iterdir()) == ["spec.toml"], shown


@settings(max_examples=10, **COMMON)
@given(data=st.data())
def test_mutated_dataset_spec_renders_or_is_refused_in_one_line(data, tmp_path,
                                                                 mitsuba_variant):
    name = data.draw(st.sampled_from(DATASET_SPECS))
    spec, done = mutate(data.draw, base_spec(name))
    note(f"mutations of {name}: {done}")
    work = Path(tempfile.mkdtemp(dir=tmp_path))
    path = write_spec(work, spec)
    out = work / "out"
    code, stdout, err = run_main(["render", str(path), "--out", str(out), "--frames", "1",
                                  "--resolution", "40x30", "--spp", "1"])
    _restore_variant(mitsuba_variant)
    shown = f"\n  {name} with {done}\n  exit: {code}\n  stderr: {err!r}"
    assert "Traceback" not in err + stdout, shown
    assert code in (0, 2), shown
    if code == 2:
        assert_one_line_refusal(err, shown)
        assert not out.exists(), "a refused render left its output folder" + shown
    else:  # the progress bar is on stderr; the dataset is complete
        assert "error" not in err, shown
        assert (out / "dataset.json").is_file(), shown


def _load_navigation(path: str) -> str:
    from omnisynth.navigation import load_navigation_spec
    from omnisynth.render.cameras import CameraParameterError
    from omnisynth.render.scene import build_frames
    from omnisynth.render.spec_fields import SpecError

    err = io.StringIO()
    try:
        with printed_warnings(err):
            spec = load_navigation_spec(path)
            build_frames(spec.dataset)  # the truth of the teach views
    except (SpecError, CameraParameterError) as exc:
        return f"refused: {exc}", err.getvalue()
    return "accepted", err.getvalue()


@pytest.mark.parametrize("name", NAVIGATION_SPECS)
@settings(max_examples=60, **COMMON)
@given(data=st.data())
def test_mutated_navigation_spec_loads_or_is_refused_in_one_line(name, data, tmp_path):
    spec, done = mutate(data.draw, base_spec(name))
    note(f"mutations of {name}: {done}")
    path = write_spec(Path(tempfile.mkdtemp(dir=tmp_path)), spec)
    outcome = isolated(_load_navigation, str(path))
    shown = f"\n  {name} with {done}\n  outcome: {outcome}"
    assert outcome[0] == "ok", "neither loaded nor a SpecError / CameraParameterError" + shown
    message, printed = outcome[1]
    assert not printed, "warnings (the shell prints them on stderr)" + shown
    if message.startswith("refused: "):
        text = message.removeprefix("refused: ")
        assert text.strip() and "\n" not in text, "the message must be one line" + shown


# ---------------------------------------------------------------------------------------------
# (b) calibration files
# ---------------------------------------------------------------------------------------------


def _camera():
    from omnisynth.render.cameras import ORIFL190

    return ORIFL190


def opencv_bytes(folder: Path) -> bytes:
    from omnisynth.validate.models.results import write_opencv_yaml

    path = folder / "opencv.yaml"
    write_opencv_yaml(path, _camera())
    return path.read_bytes()


def kalibr_data() -> dict:
    return {"cam0": {**_camera().to_kalibr(), "rostopic": "/cam0/image_raw",
                     "T_cam_imu": [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0],
                                   [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]],
                     "cam_overlaps": []}}


def json_calibration() -> dict:
    cam = _camera()
    return {"calibrator": "omnisynth", "camera": cam.to_dict(),
            "opencv": {**cam.to_opencv(), "width": cam.width, "height": cam.height}}


def json_dataset_camera() -> dict:
    from omnisynth.render.dataset_format import camera_record

    return {"camera": camera_record(_camera())}


def _plain(value: object) -> object:
    """NumPy arrays and scalars as lists and floats (for json / yaml)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _read_repeatedly(path: str, times: int = 3) -> list[tuple]:
    from omnisynth.validate.errors import ValidationError
    from omnisynth.validate.models.results import read_result

    outcomes = []
    for _ in range(times):  # OpenCV's heap corruption shows on a later read or allocation
        churn = [bytearray(64 + k % 512) for k in range(2000)]
        del churn
        try:
            camera = read_result(path, 640, 480)
            outcomes.append(("camera", type(camera).__name__, camera.size))
        except ValidationError as err:
            outcomes.append(("ValidationError", str(err)))
    return outcomes


def check_read(path: Path, what: str, times: int = 3) -> None:
    outcome = isolated(_read_repeatedly, str(path), times)
    content = path.read_bytes() if path.is_file() else b""
    shown = f"\n  {what}\n  file {path.name}: {content[:600]!r}\n  outcome: {outcome}"
    assert outcome[0] == "ok", "read_result must return a camera or raise ValidationError" \
        + shown
    outcomes = outcome[1]
    assert all(o == outcomes[0] for o in outcomes), "three reads disagree" + shown
    first = outcomes[0]
    if first[0] == "camera":
        assert first[1:] == ("UnifiedCamera", (640, 480)), shown
    else:
        message = first[1]
        assert message.strip() and "\n" not in message and "\r" not in message, \
            "the message must be one line" + shown
        assert message.startswith(f"--result {path}"), "the message must name the flag and " \
            "the file" + shown


def _dump(kind: str, data: object) -> bytes:
    if kind == "json":
        return json.dumps(data).encode()
    return yaml.safe_dump(data, allow_unicode=True).encode()


STRUCTURED = {"kalibr": ("yaml", kalibr_data), "json-calibration": ("json", json_calibration),
              "json-dataset-camera": ("json", json_dataset_camera)}


@pytest.mark.parametrize("base", sorted(STRUCTURED))
@settings(max_examples=100, **COMMON)
@given(data=st.data())
def test_mutated_calibration_fields_are_read_or_refused_in_one_line(base, data, tmp_path):
    suffix, make = STRUCTURED[base]
    tree, done = mutate(data.draw, _plain(make()))
    path = Path(tempfile.mkdtemp(dir=tmp_path)) / f"calibration.{suffix}"
    path.write_bytes(_dump(suffix, tree))
    check_read(path, f"{base} with {done}")


MATRICES = st.builds(
    lambda rows, cols, values: (rows, cols, values),
    st.integers(0, 4), st.integers(0, 4),
    st.lists(st.one_of(FLOATS, st.floats(-1e4, 1e4)), min_size=16, max_size=16))


def _write_opencv(path: Path, fields: dict[str, tuple[str, object]]) -> None:
    import cv2
    import numpy as np

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, (kind, value) in fields.items():
        if kind == "matrix":
            rows, cols, values = value
            if rows * cols:
                fs.write(name, np.array(values[:rows * cols], dtype=float).reshape(rows, cols))
            else:
                fs.write(name, np.zeros((0, 0)))
        elif kind == "int":
            fs.write(name, int(value))
        elif kind == "float":
            fs.write(name, float(value))
        else:
            fs.write(name, str(value))
    fs.release()


OPENCV_VALUES = st.one_of(
    st.tuples(st.just("matrix"), MATRICES),
    st.tuples(st.just("int"), st.integers(-2**31, 2**31 - 1)),
    st.tuples(st.just("float"), FLOATS),
    st.tuples(st.just("string"), st.text(alphabet=st.characters(
        min_codepoint=0x20, max_codepoint=0x7E), min_size=1, max_size=8)))


@settings(max_examples=100, **COMMON)
@given(data=st.data())
def test_opencv_filestorage_with_random_fields_is_read_or_refused_in_one_line(data, tmp_path):
    cam = _camera()
    fields: dict[str, tuple[str, object]] = {
        "image_width": ("int", 640), "image_height": ("int", 480),
        "K": ("matrix", (3, 3, [*cam.K.ravel().tolist(), *[0.0] * 7])),
        "D": ("matrix", (1, 4, [0.0] * 16)), "xi": ("float", cam.xi)}
    for name in list(fields):
        action = data.draw(st.sampled_from(["keep", "keep", "drop", "replace"]), label=name)
        if action == "drop":
            del fields[name]
        elif action == "replace":
            fields[name] = data.draw(OPENCV_VALUES, label=f"{name} value")
    if data.draw(st.booleans(), label="extra node"):
        fields["extra"] = data.draw(OPENCV_VALUES, label="extra value")
    path = Path(tempfile.mkdtemp(dir=tmp_path)) / "calibration.yaml"
    _write_opencv(path, fields)
    check_read(path, f"OpenCV FileStorage with {fields}")


BYTE_BASES = ("opencv", "kalibr", "json-calibration", "json-dataset-camera")


def _base_bytes(base: str, folder: Path) -> tuple[bytes, str]:
    if base == "opencv":
        return opencv_bytes(folder), "yaml"
    suffix, make = STRUCTURED[base]
    return _dump(suffix, _plain(make())), suffix


@st.composite
def byte_mutations(draw: st.DrawFn, content: bytes) -> tuple[bytes, list[str]]:
    b = bytearray(content)
    done = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "insert", "delete", "duplicate"]))
        at = draw(st.integers(0, max(len(b) - 1, 0)))
        if kind == "truncate":
            b = b[:at]
        elif kind == "flip" and b:
            bit = draw(st.integers(0, 7))
            b[at] ^= 1 << bit
        elif kind == "insert":
            b[at:at] = draw(st.binary(min_size=1, max_size=6))
        elif kind == "delete":
            del b[at:at + draw(st.integers(1, 40))]
        elif kind == "duplicate":
            b[at:at] = b[at:at + draw(st.integers(1, 40))]
        done.append(f"{kind} at {at}")
    return bytes(b), done


@pytest.mark.parametrize("base", BYTE_BASES)
@settings(max_examples=100, **COMMON)
@given(data=st.data())
def test_byte_mutated_calibration_files_are_read_or_refused_in_one_line(base, data, tmp_path):
    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    content, suffix = _base_bytes(base, folder)
    mutated, done = data.draw(byte_mutations(content))
    suffix = data.draw(st.sampled_from([suffix, suffix, suffix, "yaml", "json", "txt"]),
                       label="suffix")
    path = folder / f"calibration.{suffix}"
    path.write_bytes(mutated)
    check_read(path, f"{base} with {done}")


READ_IN_A_FRESH_PROCESS = """
import gc, json, sys
from omnisynth.validate.errors import ValidationError
from omnisynth.validate.models.results import read_result
for _ in range(5):
    try:
        print(json.dumps(["camera", list(read_result(sys.argv[1], 640, 480).size)]))
    except ValidationError as err:
        print(json.dumps(["ValidationError", str(err)]))
    sys.stdout.flush()
    churn = [bytearray(64 + k % 1000) for k in range(10000)]  # the heap in use, as a
    del churn                                                 # command goes on working
    gc.collect()
"""


def test_an_opencv_matrix_without_cols_is_refused_without_corrupting_memory(tmp_path):
    """Found by the byte mutations: an ``!!opencv-matrix`` that lacks ``cols`` makes OpenCV
    (cv2.FileNode.mat) write past its buffer; a second read in the same process aborts
    ("free(): invalid next size", SIGABRT). The reader must refuse the node before OpenCV
    reads it. A fresh interpreter reads it five times (a forked child of a large process
    may survive the corruption by chance)."""
    path = tmp_path / "calibration.yaml"
    path.write_text("%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 3\n   dt: d\n"
                    "   data: [ 870.6, 0., 327.37, 0., 868.34, 231.87, 0., 0., 1. ]\n"
                    "D: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n"
                    "   data: [ 0., 0., 0., 0. ]\nxi: 2.916\n")
    proc = subprocess.run([sys.executable, "-c", READ_IN_A_FRESH_PROCESS, str(path)],
                          capture_output=True, text=True, timeout=120)
    shown = f"\n  exit: {proc.returncode}\n  stdout: {proc.stdout!r}\n  stderr: {proc.stderr!r}"
    assert proc.returncode == 0, "reading it crashed the process" + shown
    outcomes = [json.loads(line) for line in proc.stdout.splitlines()]
    assert len(outcomes) == 5, shown
    for kind, message in outcomes:
        assert kind == "ValidationError" and "K" in message and "\n" not in message, shown


def test_the_children_report_crashes_and_allocations():
    """The isolation itself: a crash, a runaway allocation and a value come back as such."""
    assert isolated(os.abort)[0] == "crashed"
    assert isolated(bytearray, 64 * 2**30)[:2] == ("raised", "MemoryError")
    assert isolated(sum, [1, 2]) == ("ok", 3)


# ---------------------------------------------------------------------------------------------
# one answer: derandomized draws, and the fuzz lane's findings kept as examples
# ---------------------------------------------------------------------------------------------


def test_every_hypothesis_test_in_the_repository_draws_derandomized_by_default():
    """Each ``@given`` test's settings hold COMMON (derandomize unless OMNISYNTH_FUZZ=1, no
    example database), so the README's test command and CI give the same answer every run:
    a hypothesis test elsewhere, or one without COMMON, fails this test."""
    assert COMMON["derandomize"] is not FUZZ and COMMON["database"] is None
    root = Path(__file__).resolve().parents[1]
    found = []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        if "@given" not in text:
            continue
        for match in re.finditer(r"((?:^@.*\n)+)^def (\w+)", text, flags=re.MULTILINE):
            decorators, name = match.groups()
            if "@given" in decorators:
                found.append(name)
                assert path == Path(__file__).resolve(), f"{path}: {name}: move it here"
                assert re.search(r"@settings\([^)]*\*\*COMMON\)", decorators), \
                    f"{name}: its @settings must include **COMMON"
    assert len(found) >= 6, found  # the spec, navigation and calibration-file tests


@pytest.mark.parametrize("value", [10**400, -(10**400), 10**19], ids=["1e400", "-1e400", "1e19"])
def test_a_huge_integer_in_a_spec_is_one_line_as_the_fuzz_lane_found(tmp_path, value):
    """The hypothesis test once drew camera.width = 10**400: formatting the value for the
    error raised OverflowError (int too large to convert to float), a traceback that made the
    README's test command fail once. Kept as explicit examples, for the camera and a view."""
    spec = tomllib.loads((SCENES / "orifl190_calib.toml").read_text())
    for table, key in (("camera", "width"), ("views", "count"), ("views", "max_attempts")):
        mutated = copy.deepcopy(spec)
        mutated[table][key] = value
        (tmp_path / "spec.toml").write_text(dumps_toml(mutated))
        code, _, err = run_main(["render", str(tmp_path / "spec.toml"), "--out",
                                 str(tmp_path / "out"), "--dry-run"])
        shown = f"\n  {table}.{key} = {value}\n  stderr: {err!r}"
        assert code == 2, shown
        assert_one_line_refusal(err, shown)
        assert f"{table}.{key}: " in err and len(err) < 300, shown
        assert not (tmp_path / "out").exists()


FULL_WELL = {"noise": {"full_well": 1000.0, "read_noise": 2.0}}
BAD_RESPONSES = [
    # (the [response] table, the field the one line must name, what it must say)
    ({"curve": "log"}, "response.curve", "measured"),
    ({"curve": "measured"}, "response.curve_points", "required"),
    ({"curve_points": [[0, 0], [1, 1]]}, "response.curve_points", 'curve = "measured"'),
    ({"curve": "measured", "curve_points": [[0, 0]]}, "response.curve_points", "2 to 4096"),
    ({"curve": "measured", "curve_points": [[0, 0], [0.5, 0.6], [0.4, 0.7], [1, 1]]},
     "response.curve_points", "rise strictly from 0 to 1"),
    ({"curve": "measured", "curve_points": [[0.1, 0], [1, 1]]}, "response.curve_points",
     "from 0 to 1"),
    ({"curve": "measured", "curve_points": [[0, 0], [0.5, 0.6], [1, 0.5]]},
     "response.curve_points", "never fall"),
    ({"curve": "measured", "curve_points": [[0, 0], [1, 1.5]]}, "response.curve_points",
     "[0, 1]"),
    ({"curve": "measured", "curve_points": [[0, 0], [1, "a"]]}, "response.curve_points[1][1]",
     "number"),
    ({"gain": 2.0}, "response.gain", "needs [response.noise]"),
    ({**FULL_WELL, "gain": 0.0}, "response.gain", "(0.0, 1000000.0]"),
    ({**FULL_WELL, "gain": True}, "response.gain", "number"),
    ({"exposure_s": 0.01}, "response.exposure_s", "needs [response.noise]"),
    ({**FULL_WELL, "exposure_s": 0.01}, "response.exposure_s", "sensitivity"),
    ({**FULL_WELL, "sensitivity": 1e4}, "response.exposure_s", "sensitivity"),
    ({**FULL_WELL, "exposure_s": 4000.0, "sensitivity": 1e4}, "response.exposure_s",
     "(0.0, 3600.0]"),
    ({**FULL_WELL, "exposure_s": 0.01, "sensitivity": -1.0}, "response.sensitivity",
     "(0.0, 1000000000000000.0]"),
    ({**FULL_WELL, "exposure": 2.0, "exposure_s": 0.01, "sensitivity": 1e4},
     "response.exposure", "not both"),
    ({"bayer": {"pattern": "RGBG"}}, "response.bayer.pattern", "RGGB, BGGR, GRBG, GBRG"),
    ({"bayer": {"output": "ahd"}}, "response.bayer.output", "raw, bilinear, ea, vng"),
    ({"bayer": {"patern": "RGGB"}}, "response.bayer", "unknown key"),
    ({"bayer": "RGGB"}, "response.bayer", "expected a table"),
    ({"fixed_pattern": {"prnu": 0.01}}, "response.fixed_pattern", "needs [response.noise]"),
    ({**FULL_WELL, "fixed_pattern": {"prnu": 0.3}}, "response.fixed_pattern.prnu",
     "[0.0, 0.2]"),
    ({**FULL_WELL, "fixed_pattern": {"dsnu": 2000.0}}, "response.fixed_pattern.dsnu",
     "[0.0, 1000.0]"),
    ({**FULL_WELL, "fixed_pattern": {"dsnu": -1.0}}, "response.fixed_pattern.dsnu",
     "[0.0, 1000.0]"),
    ({"auto_exposure": {"statistic": "median"}}, "response.auto_exposure.statistic",
     "mean, percentile"),
    ({"auto_exposure": {"target": 1.5}}, "response.auto_exposure.target", "(0.0, 1.0]"),
    ({"auto_exposure": {"statistic": "percentile", "percentile": 101}},
     "response.auto_exposure.percentile", "[0.0, 100.0]"),
]


@pytest.mark.parametrize("table,field,says", BAD_RESPONSES,
                         ids=[f"{c[1]}-{k}" for k, c in enumerate(BAD_RESPONSES)])
def test_a_bad_sensor_setting_is_one_spec_error_naming_its_field(table, field, says):
    from omnisynth.render.spec import _parse_response
    from omnisynth.render.spec_fields import SpecError

    with pytest.raises(SpecError) as caught:
        _parse_response(table)
    message = str(caught.value)
    assert message.startswith(f"{field}: ") and says in message and "\n" not in message, message


def test_the_sensor_settings_parse_to_their_record():
    import dataclasses

    from omnisynth.render.spec import _parse_response
    from omnisynth.render.spec_types import Response, SensorResponse

    table = {"curve": "measured", "curve_points": [[0, 0], [0.25, 0.5], [1, 1]],
             "noise": {"full_well": 8000.0, "read_noise": 3.0}, "exposure_s": 0.02,
             "sensitivity": 4e5, "gain": 12.0, "bayer": {"pattern": "GRBG", "output": "ea"},
             "fixed_pattern": {"prnu": 0.01, "dsnu": 5.0},
             "auto_exposure": {"statistic": "percentile", "percentile": 90, "target": 0.7}}
    response = _parse_response(table)
    assert type(response) is SensorResponse
    record = dataclasses.asdict(response)
    assert record == {
        "exposure": 1.0, "curve": "measured", "gamma": 2.2,
        "noise": {"full_well": 8000.0, "read_noise": 3.0}, "exposure_s": 0.02,
        "sensitivity": 4e5, "gain": 12.0, "curve_points": ((0.0, 0.0), (0.25, 0.5), (1.0, 1.0)),
        "bayer": {"pattern": "GRBG", "output": "ea"},
        "fixed_pattern": {"prnu": 0.01, "dsnu": 5.0},
        "auto_exposure": {"statistic": "percentile", "target": 0.7, "percentile": 90.0}}
    # the defaults of each sub-table, and a response without any effect stays a Response
    defaults = _parse_response({"bayer": {}, "auto_exposure": {}})
    assert (defaults.bayer.pattern, defaults.bayer.output) == ("RGGB", "raw")
    assert (defaults.auto_exposure.statistic, defaults.auto_exposure.target) == ("mean", 0.18)
    assert type(_parse_response({"exposure": 2.0, "curve": "gamma"})) is Response


def test_a_bad_sensor_setting_is_one_line_from_the_command(tmp_path):
    spec = tomllib.loads((SCENES / "orifl190_calib.toml").read_text())
    spec["response"]["bayer"] = {"pattern": "RGBG"}
    (tmp_path / "spec.toml").write_text(dumps_toml(spec))
    code, _, err = run_main(["render", str(tmp_path / "spec.toml"), "--out",
                             str(tmp_path / "out"), "--dry-run"])
    assert code == 2
    assert_one_line_refusal(err, f"\n  stderr: {err!r}")
    assert "response.bayer.pattern: must be one of RGGB" in err
    assert not (tmp_path / "out").exists()
