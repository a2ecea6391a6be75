"""What each EXR and PNG setting would cost a frame's files, measured in one run (issue 27 item 3).

The per-pixel work of a frame is mostly its files (bench/speed_verify_pixel.py: the response
and noise, OpenCV's PNG, OpenEXR's ZIP, sha256). This bench takes real frames' layers (the EXRs
of a rendered dataset of the calibration spec, ``--dataset``; default outputs/ci/orifl190_calib,
else a temporary render) and, for each setting a dataset format could choose, times the write
of those same layers, one frame at a time in this process:

- **EXR** (OpenEXR, the project's binding, float32 scanlines, OpenEXR's threads on every core
  as render.exr.use_all_cores sets them): the compression the datasets use (ZIP, 16 lines a
  block, OpenEXR's default deflate level), ZIP at levels 1 to 9, ZIPS (one line a block), PIZ,
  RLE, none, and ZSTD (readable by OpenEXR 3.4 or newer only: the reference the format
  declined); ZIP with the ``valid`` layer as HALF (0 and 1 are exact in half). The level is
  OpenEXR's process-wide default (``exr_set_default_zip_compression_level`` of its core
  library, reached through ctypes: the binding passes no level; a ``zipCompressionLevel`` key
  in its header dict is written into the file as a plain int attribute and compresses nothing
  differently, which this bench checks), restored to the library's own default after.
  For each: median CPU and wall ms of a write, mean file size, median ms to read it back
  (render.exr.read_exr), and whether every channel reads back bit for bit.
- **PNG** (OpenCV's ``imencode`` of the frame's 8-bit response, format 2's rule): the
  datasets' call (OpenCV's defaults), IMWRITE_PNG_COMPRESSION 0/1/3/6, each
  IMWRITE_PNG_STRATEGY, IMWRITE_PNG_FILTER none/sub/fast: median CPU ms, mean size.
- the response itself (format 2) and sha256 of both files, for scale.

Run: ``.venv/bin/python bench/encode_options.py [--dataset DIR] [--frames 6] [--repeats 3]``.
CPU time (every thread of the process) is the figure to read on a shared machine; the load
average is printed beside it.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # read before cv2 first reads a file

import cv2
import numpy as np
import OpenEXR

ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "scenes" / "orifl190_calib.toml"
DATASET = ROOT / "outputs" / "ci" / "orifl190_calib"
LIBRARY_DEFAULT_LEVEL = -1
"""OpenEXR's core library's own default zip level (``exr_get_default_zip_compression_level``
before anything sets it: -1, the deflate library's default)."""


def load_layers(dataset: Path | None, frames: int) -> list[dict[str, np.ndarray]]:
    """The first ``frames`` frames' EXR layers (float32, C-contiguous) of ``dataset``, or of a
    dataset of the calibration spec rendered into a temporary folder when it has none."""
    from omnisynth.render.exr import read_exr

    if dataset is None or not (dataset / "exr").is_dir():
        from omnisynth.render.dataset import write_dataset
        from omnisynth.render.spec import load_spec

        dataset = Path(tempfile.mkdtemp(prefix="omnisynth-encode-options-")) / "calib"
        write_dataset(load_spec(SPEC), dataset, frame_limit=frames)
    paths = sorted((dataset / "exr").glob("*.exr"))[:frames]
    return [{k: np.ascontiguousarray(v) for k, v in read_exr(p).items()} for p in paths]


def core_library() -> ctypes.CDLL | None:
    """OpenEXR's core library inside the binding (its exported C API), or None without the
    zip-level functions."""
    lib = ctypes.CDLL(OpenEXR.__file__)
    if not hasattr(lib, "exr_set_default_zip_compression_level"):
        return None
    return lib


def timed(fn: Callable[[], object]) -> tuple[object, float, float]:
    """``fn()`` and its (CPU, wall) seconds, CPU of every thread of the process."""
    cpu, wall = time.process_time(), time.perf_counter()
    out = fn()
    return out, time.process_time() - cpu, time.perf_counter() - wall


def write_exr(path: str, layers: dict[str, np.ndarray], compression: object,
              half: tuple[str, ...] = (), extra: dict | None = None) -> None:
    """One scanline EXR of ``layers`` (float32; the ``half`` ones as float16) with
    ``compression`` and any ``extra`` header entries."""
    header = {"compression": compression, "type": OpenEXR.scanlineimage, **(extra or {})}
    data = {k: (v.astype(np.float16) if k in half else v) for k, v in layers.items()}
    OpenEXR.File(header, data).write(path)


def exr_cases(lib: ctypes.CDLL | None) -> dict[str, tuple[object, int, tuple[str, ...]]]:
    """name -> (compression, zip level or LIBRARY_DEFAULT_LEVEL, layers stored as half)."""
    zip_ = OpenEXR.ZIP_COMPRESSION
    cases: dict[str, tuple[object, int, tuple[str, ...]]] = {
        "ZIP (the datasets': OpenEXR's default level)": (zip_, LIBRARY_DEFAULT_LEVEL, ())}
    if lib is not None:
        cases.update({f"ZIP level {level}": (zip_, level, ()) for level in range(1, 10)})
    cases.update({
        "ZIP, valid as HALF": (zip_, LIBRARY_DEFAULT_LEVEL, ("valid",)),
        "ZIPS (1 line a block)": (OpenEXR.ZIPS_COMPRESSION, LIBRARY_DEFAULT_LEVEL, ()),
        "PIZ": (OpenEXR.PIZ_COMPRESSION, LIBRARY_DEFAULT_LEVEL, ()),
        "RLE": (OpenEXR.RLE_COMPRESSION, LIBRARY_DEFAULT_LEVEL, ()),
        "none": (OpenEXR.NO_COMPRESSION, LIBRARY_DEFAULT_LEVEL, ()),
    })
    if hasattr(OpenEXR, "ZSTD_COMPRESSION"):
        cases["ZSTD (OpenEXR >= 3.4 only)"] = (OpenEXR.ZSTD_COMPRESSION, LIBRARY_DEFAULT_LEVEL,
                                               ())
    return cases


def exr_figures(frames: list[dict[str, np.ndarray]], repeats: int, scratch: Path
                ) -> list[tuple[str, float, float, float, float, bool]]:
    """Per case: (name, median write CPU ms, median write wall ms, mean MB, median read ms,
    every channel read back bit for bit)."""
    from omnisynth.render.exr import read_exr, use_all_cores

    use_all_cores()
    lib = core_library()
    cases = exr_cases(lib)
    got: dict[str, list[tuple[float, float, int, float, bool]]] = {name: [] for name in cases}
    path = str(scratch / "case.exr")
    try:
        for _ in range(repeats):
            for name, (compression, level, half) in cases.items():
                if lib is not None:
                    lib.exr_set_default_zip_compression_level(level)
                for layers in frames:
                    _, cpu, wall = timed(lambda la=layers, c=compression, h=half:
                                         write_exr(path, la, c, h))
                    back, _, read = timed(lambda: read_exr(path))
                    exact = all(np.array_equal(back[k], v) for k, v in layers.items())
                    got[name].append((cpu, wall, os.path.getsize(path), read, exact))
    finally:
        if lib is not None:
            lib.exr_set_default_zip_compression_level(LIBRARY_DEFAULT_LEVEL)
    return [(name, 1e3 * statistics.median(r[0] for r in rows),
             1e3 * statistics.median(r[1] for r in rows),
             float(np.mean([r[2] for r in rows])) / 1e6,
             1e3 * statistics.median(r[3] for r in rows), all(r[4] for r in rows))
            for name, rows in got.items()]


def header_level_applied(layers: dict[str, np.ndarray], scratch: Path) -> bool:
    """Whether a ``zipCompressionLevel`` entry of the binding's header dict changes the
    compressed pixels: levels 1 and 9 give files of different sizes when it does (the
    attribute itself, an int, has the same size at either level)."""
    sizes = []
    for level in (1, 9):
        path = scratch / f"header-{level}.exr"
        write_exr(str(path), layers, OpenEXR.ZIP_COMPRESSION,
                  extra={"zipCompressionLevel": level})
        sizes.append(path.stat().st_size)
    return sizes[0] != sizes[1]


def png_cases() -> dict[str, list[int]]:
    """name -> cv2.imencode parameters."""
    cases = {"OpenCV's defaults (the datasets')": []}
    cases.update({f"COMPRESSION {n}": [cv2.IMWRITE_PNG_COMPRESSION, n] for n in (0, 1, 3, 6)})
    for name in ("DEFAULT", "FILTERED", "HUFFMAN_ONLY", "RLE", "FIXED"):
        cases[f"STRATEGY {name}"] = [cv2.IMWRITE_PNG_STRATEGY,
                                     getattr(cv2, f"IMWRITE_PNG_STRATEGY_{name}")]
    if hasattr(cv2, "IMWRITE_PNG_FILTER"):
        for name in ("NONE", "SUB"):
            cases[f"FILTER {name}"] = [cv2.IMWRITE_PNG_FILTER,
                                       getattr(cv2, f"IMWRITE_PNG_FILTER_{name}")]
        cases["FILTER FAST"] = [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FAST_FILTERS]
    return cases


def png_figures(frames: list[dict[str, np.ndarray]], repeats: int
                ) -> tuple[list[tuple[str, float, float]], float, float]:
    """Per PNG case (name, median CPU ms, mean kB); the median CPU ms of format 2's response
    and of sha256 over a frame's PNG and EXR (the datasets' settings)."""
    from omnisynth.render.encode import exr_bytes
    from omnisynth.render.response import apply_response, response_tables
    from omnisynth.render.spec import load_spec

    spec = load_spec(SPEC)
    response_tables(spec.response, 2)
    images, response_ms, hash_ms = [], [], []
    for index, layers in enumerate(frames):
        rgb = np.ascontiguousarray(np.stack([layers["R"], layers["G"], layers["B"]], axis=-1))
        for _ in range(repeats):
            image, cpu, _ = timed(lambda r=rgb, i=index: apply_response(
                r, spec.response, np.random.default_rng([spec.seed, i]), 2))
            response_ms.append(1e3 * cpu)
        images.append(np.ascontiguousarray(image[..., ::-1]))
        files = (cv2.imencode(".png", images[-1])[1].tobytes(), exr_bytes(layers))
        for _ in range(repeats):
            _, cpu, _ = timed(lambda f=files: [hashlib.sha256(b).hexdigest() for b in f])
            hash_ms.append(1e3 * cpu)
    rows = []
    for name, params in png_cases().items():
        cpu_ms, sizes = [], []
        for _ in range(repeats):
            for image in images:
                (ok, encoded), cpu, _ = timed(lambda im=image, p=params:
                                              cv2.imencode(".png", im, p))
                assert ok, name
                cpu_ms.append(1e3 * cpu)
                sizes.append(encoded.size)
        rows.append((name, statistics.median(cpu_ms), float(np.mean(sizes)) / 1e3))
    return rows, statistics.median(response_ms), statistics.median(hash_ms)


def opencv_reads_exr(scratch: Path, layers: dict[str, np.ndarray]) -> str:
    """Whether this OpenCV's imread reads a dataset EXR's R, G, B bit for bit (its pip wheels
    may be built without OpenEXR; OPENCV_IO_ENABLE_OPENEXR must be set before cv2 loads)."""
    from omnisynth.render.exr import write_exr_file

    path = scratch / "opencv.exr"
    write_exr_file(path, layers)
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        return "no (this cv2 reads no EXR: its build has no OpenEXR)"
    same = all(np.array_equal(image[..., k], layers[c]) for k, c in enumerate("BGR"))
    return "yes, R, G, B bit for bit" if same else "yes, but R, G, B differ"


def main() -> None:
    """Print the tables (module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", type=Path, default=DATASET,
                        help="a rendered dataset of the calibration spec (default: %(default)s; "
                        "rendered into a temporary folder when it is not there)")
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    frames = load_layers(args.dataset, args.frames)
    height, width = frames[0]["R"].shape
    raw_mb = sum(v.nbytes for v in frames[0].values()) / 1e6
    print(f"# a frame's files, {len(frames)} frames of {width}x{height} ({raw_mb:.1f} MB of "
          f"float32 layers), {args.repeats} repeats; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores\n")
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp)
        exr = exr_figures(frames, args.repeats, scratch)
        applied = header_level_applied(frames[0], scratch)
        opencv = opencv_reads_exr(scratch, frames[0])
    print("## EXR (OpenEXR, every core)\n")
    print("| setting | write CPU ms | write wall ms | MB | read ms | exact |")
    print("|---|---|---|---|---|---|")
    for name, cpu, wall, mb, read, exact in exr:
        print(f"| {name} | {cpu:.1f} | {wall:.1f} | {mb:.3f} | {read:.1f} | {exact} |")
    print(f"\n- the binding's header key zipCompressionLevel changes the pixels' compression: "
          f"{'yes' if applied else 'no (an int attribute in the file, nothing else)'}")
    print(f"- OpenCV {cv2.__version__} imread of a dataset EXR: {opencv}\n")
    png, response_ms, hash_ms = png_figures(frames, args.repeats)
    print("## PNG (cv2.imencode of the frame's 8-bit response)\n")
    print("| setting | CPU ms | kB |")
    print("|---|---|---|")
    for name, cpu, kb in png:
        print(f"| {name} | {cpu:.2f} | {kb:.0f} |")
    print(f"\n- the response (format 2) {response_ms:.1f} ms CPU; sha256 of the PNG and the EXR "
          f"{hash_ms:.2f} ms")
    print(f"\nload average after {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
