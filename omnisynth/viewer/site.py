"""``omnisynth view``'s static site: one folder, ``index.html`` and its assets, that a browser
opens from ``file://`` with no server and no network.

The folder (written into a staging folder beside it and renamed into place when complete,
:func:`omnisynth.exports.staging.staged_folder`):

========================  =======================================================================
``index.html``            the page: the header (camera, counts, the report's calibrations), the
                          trajectory views (inline SVG, :mod:`omnisynth.viewer.trajectory`) and
                          every frame's data as JSON in a ``<script type="application/json">``
                          (a page opened from file:// may not fetch files beside it)
``viewer.js``, ``.css``   the page's behaviour and style (no library, nothing fetched)
``images/ID.png``         the dataset's images, copied byte for byte
``thumbs/ID.jpg``         160 px wide thumbnails for the frame strip
``layers/ID-*.png``       the EXR's ``distance``, ``normal`` and ``valid`` layers as colour maps
                          (:mod:`omnisynth.viewer.layers`)
``legend-distance.png``   the distance map's colour bar (metres) and its two special colours
========================  =======================================================================

Corner pixels are OpenCV's (the centre of the top-left pixel is (0, 0)); the page's overlay
puts pixel (u, v) at (u + 0.5, v + 0.5) of an SVG whose view box is the image.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from collections.abc import Callable
from html import escape
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any

import cv2
import numpy as np

from omnisynth.core.reporting import OutputFolderError
from omnisynth.exports.staging import staged_folder
from omnisynth.render.exr import read_exr
from omnisynth.validate.dataset.load import Dataset, TargetView
from omnisynth.viewer import layers, trajectory
from omnisynth.viewer.report import Report, reprojected

THUMB_WIDTH = 160
ASSETS = ("viewer.js", "viewer.css")
TRUTH_COLOURS = ("#00e5ff", "#ffea00", "#76ff03", "#ff80ab")
"""The truth corners' colour of the frame's 1st, 2nd, ... target."""
CALIBRATION_COLOURS = ("#ff1744", "#ff9100", "#d500f9", "#2979ff", "#00c853", "#ffd180")
"""The reprojected corners' colour of the report's 1st, 2nd, ... calibration."""
MODELS = {"omnidir": "unified (Mei / OpenCV cv2.omnidir)"}

Progress = Callable[[int, int], None]
"""progress(frames written, frames in all), after each frame."""


def check_out(out: Path, dataset: Path, report: Path | None, overwrite: bool) -> bool:
    """Refuse an ``--out`` that must not be written (OutputFolderError naming the flag):
    a non-empty folder without ``overwrite``, a file, the dataset or report folder, a folder
    holding either, a folder inside the dataset (which holds only what render wrote). Returns
    whether ``out`` exists (as an empty folder, or one to replace)."""
    out = Path(out)
    where = out.resolve()
    for flag, folder in (("DATASET", dataset), ("--report", report)):
        if folder is None:
            continue
        folder = Path(folder).resolve()
        if where == folder or where in folder.parents:
            raise OutputFolderError(f"--out {out}: would replace {flag} {folder}; choose a "
                                    "folder of its own")
    if Path(dataset).resolve() in where.parents:
        raise OutputFolderError(f"--out {out}: inside DATASET {dataset} (a dataset folder "
                                "holds only what render wrote); choose a folder beside it")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"--out {out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise OutputFolderError(f"--out {out}: exists and is not empty; choose a new folder "
                                "or pass --overwrite")
    return out.exists()


def build_site(dataset: Dataset, out: Path, report: Report | None = None,
               overwrite: bool = False, progress: Progress | None = None) -> dict[str, Any]:
    """Write the site of ``dataset`` (and of its validate ``report``) to ``out``; returns a
    summary (``frames``, ``files``, ``seconds``). ``out`` is refused by :func:`check_out`."""
    start = time.perf_counter()
    exists = check_out(out, dataset.root, report.root if report else None, overwrite)
    frames = dataset.raw["frames"]
    by_frame: dict[str, list[TargetView]] = {}
    for tv in dataset.views:
        by_frame.setdefault(tv.frame_id, []).append(tv)
    with staged_folder(Path(out), overwrite=exists) as stage:
        for sub in ("images", "thumbs", "layers"):
            (stage / sub).mkdir()
        # one distance range over the dataset, so that a colour is a distance in every frame
        ranges = [layers.distance_range(read_exr(dataset.root / f["exr"])) for f in frames]
        known = [r for r in ranges if r is not None]
        lo = min((r[0] for r in known), default=0.0)
        hi = max((r[1] for r in known), default=1.0)
        layers.distance_colour_bar(stage / "legend-distance.png", lo, hi)
        records = []
        for k, frame in enumerate(frames):
            records.append(_write_frame(dataset, frame, by_frame.get(str(frame["id"]), []),
                                        stage, (lo, hi), report))
            if progress is not None:
                progress(k + 1, len(frames))
        page = _page(dataset, records, report, (lo, hi))
        (stage / "index.html").write_text(page, encoding="utf-8")
        for name in ASSETS:
            (stage / name).write_bytes(resources.files("omnisynth.viewer").joinpath(name)
                                       .read_bytes())
        files = sum(1 for p in stage.rglob("*") if p.is_file())
    return {"frames": len(frames), "files": files, "seconds": time.perf_counter() - start,
            "distance_range_m": [lo, hi]}


def _corners(uv: np.ndarray, keep: np.ndarray) -> list[list[float] | None]:
    """Pixels as [u, v] rounded to 1e-3 px, None where not ``keep`` or not finite."""
    ok = keep & np.isfinite(uv).all(axis=1)
    return [[round(float(u), 3), round(float(v), 3)] if o else None
            for (u, v), o in zip(uv, ok, strict=True)]


def _write_frame(dataset: Dataset, frame: dict, views: list[TargetView], stage: Path,
                 distance: tuple[float, float], report: Report | None) -> dict[str, Any]:
    """One frame's files in ``stage``, and its record in the page's data."""
    fid = str(frame["id"])
    image = dataset.root / frame["image"]
    shutil.copyfile(image, stage / "images" / f"{fid}.png")
    bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if bgr is None:
        raise OutputFolderError(f"{image}: not a readable PNG")
    h, w = bgr.shape[:2]
    thumb = cv2.resize(bgr, (THUMB_WIDTH, max(1, round(h * THUMB_WIDTH / w))),
                       interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(stage / "thumbs" / f"{fid}.jpg"), thumb, [cv2.IMWRITE_JPEG_QUALITY, 85])
    exr = read_exr(dataset.root / frame["exr"])
    maps = {"distance": layers.distance_rgb(exr, *distance), "normal": layers.normal_rgb(exr),
            "valid": layers.valid_rgb(exr)}
    paths = {}
    for name, rgb in maps.items():
        paths[name] = f"layers/{fid}-{name}.png"
        cv2.imwrite(str(stage / paths[name]), np.ascontiguousarray(rgb[..., ::-1]))
    valid = exr["valid"] > 0
    hit = layers.hits(exr)
    own = layers.distance_range(exr)

    targets, reproj, detection = [], {}, {}
    for tv in views:
        entry = {"id": tv.target_id, "type": tv.target_type,
                 "corners": _corners(tv.corners_px, tv.corners_valid),
                 "valid": int(tv.corners_valid.sum()), "total": len(tv.corners_valid)}
        if tv.corner_ids is not None:
            entry["ids"] = [int(i) for i in tv.corner_ids]
        targets.append(entry)
        if report is None:
            continue
        for cal in report.calibrations:
            if cal.camera is None:
                continue
            uv = reprojected(cal.camera, tv.T_cam_target, tv.object_points)
            keep = tv.corners_valid & np.isfinite(uv).all(axis=1)
            offset = np.linalg.norm(uv[keep] - tv.corners_px[keep], axis=1)
            reproj.setdefault(cal.name, {})[tv.target_id] = {
                "corners": _corners(uv, tv.corners_valid),
                "offset_mean_px": float(offset.mean()) if offset.size else None,
                "offset_max_px": float(offset.max()) if offset.size else None}
        for detector, per_view in report.detection.items():
            if tv.view_id in per_view:
                detection.setdefault(detector, {})[tv.target_id] = per_view[tv.view_id]
    T_world_cam = np.asarray(frame["T_world_cam"], float)
    return {"id": fid, "image": f"images/{fid}.png", "thumb": f"thumbs/{fid}.jpg",
            "layers": paths, "centre": [round(float(c), 6) for c in T_world_cam[:3, 3]],
            "timestamp_ns": frame.get("timestamp_ns"),
            "hit_share": float(hit.sum() / valid.sum()) if valid.any() else 0.0,
            "distance_m": list(own) if own else None, "targets": targets,
            "reprojected": reproj, "detection": detection}


def _finite(value: Any) -> Any:
    """``value`` with every NaN or infinity (a report.json may hold them) as None (null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _fmt(value: Any, digits: int = 6) -> str:
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return escape(str(value))


def _header(dataset: Dataset, records: list[dict], report: Report | None) -> str:
    """The page's header as HTML: the dataset, its camera, its counts, the report."""
    raw = dataset.raw
    cam = raw["camera"]
    params = cam.get("parameters") or dataset.camera.to_dict()
    rows = "".join(f"<tr><th>{escape(k)}</th><td>{_fmt(v)}</td></tr>"
                   for k, v in params.items() if k not in ("width", "height"))
    targets = ", ".join(f"{escape(t['id'])} ({escape(t.get('type', 'checkerboard'))})"
                        for t in raw.get("targets", [])) or "none"
    n_corners = sum(t["valid"] for r in records for t in r["targets"])
    render = raw.get("render", {})
    software = raw.get("software", {})
    counts = [("frames", len(records)), ("targets", targets),
              ("target views", len(dataset.views)), ("valid corners", n_corners),
              ("image size", f"{cam['width']} x {cam['height']} px"),
              ("render", f"{render.get('spp', '?')} spp, {render.get('variant', '?')}, "
                         f"seed {raw.get('seed', '?')}"),
              ("written by", f"omnisynth {software.get('omnisynth', '?')}, Mitsuba "
                             f"{software.get('mitsuba', '?')}")]
    count_rows = "".join(f"<tr><th>{escape(k)}</th><td>{v if k == 'targets' else _fmt(v)}"
                         "</td></tr>" for k, v in counts)
    model = MODELS.get(cam.get("model", ""), cam.get("model", "?"))
    out = [f'<h1>{escape(dataset.name)}</h1><p class="description">'
           f'{escape(str(raw.get("description", "")))}</p>',
           '<div class="cards"><section class="card" id="camera"><h2>Camera</h2>'
           f'<p><span id="camera-model">{escape(model)}</span>, '
           f'<span id="camera-size">{cam["width"]} x {cam["height"]}</span> px</p>'
           f'<table class="kv">{rows}</table></section>'
           f'<section class="card" id="counts"><h2>Dataset</h2><table class="kv">{count_rows}'
           f'</table><p class="path">{escape(str(dataset.root))}</p></section>']
    if report is not None:
        out.append(_report_card(report))
    out.append("</div>")
    return "".join(out)


def _report_card(report: Report) -> str:
    rows = []
    drawn = [c for c in report.calibrations if c.camera is not None]
    for cal in report.calibrations:
        s = cal.summary
        if cal.camera is not None:
            colour = CALIBRATION_COLOURS[drawn.index(cal) % len(CALIBRATION_COLOURS)]
            toggle = f'<span class="swatch" style="background:{colour}"></span>'
        else:
            toggle = ""
        cells = [s.get("model", ""), s.get("xi"), s.get("rms_px"),
                 s.get("projection_diff_mean_px")]
        rows.append(f"<tr><td>{toggle}</td><td>{escape(cal.name)}</td>"
                    + "".join(f"<td>{'' if v is None else _fmt(v, 4)}</td>" for v in cells)
                    + f"<td>{escape(cal.note)}</td></tr>")
    results = (f"<p>Calibrations given with --result (not drawn: the report keeps their "
               f"parameters, no file): {escape(', '.join(report.results))}</p>"
               if report.results else "")
    return ('<section class="card" id="report"><h2>Validation report</h2>'
            f'<p class="path">{escape(str(report.root))}</p>'
            f'<p>Calibrated corners: {escape(report.source)}. The report keeps per-view '
            'detection statistics, not the detected corners or the recovered board poses: '
            'the crosses are each calibration\'s camera projecting the board\'s corners at '
            'their true pose.</p>'
            '<table class="calibrations"><tr><th></th><th>calibrator</th><th>model</th>'
            '<th>xi</th><th>rms px</th><th>projection diff mean px</th><th></th></tr>'
            + "".join(rows) + f"</table>{results}</section>")


def _page(dataset: Dataset, records: list[dict], report: Report | None,
          distance: tuple[float, float]) -> str:
    cam = dataset.raw["camera"]
    drawn = [c.name for c in report.calibrations if c.camera is not None] if report else []
    data = {"name": dataset.name, "width": cam["width"], "height": cam["height"],
            "frames": records, "truth_colours": list(TRUTH_COLOURS),
            "calibrations": [{"name": n, "colour": CALIBRATION_COLOURS[k %
                                                                       len(CALIBRATION_COLOURS)]}
                             for k, n in enumerate(drawn)],
            "distance_range_m": list(distance)}
    views = trajectory.views(dataset.raw)
    swatches = layers.normal_swatches()
    normal_legend = "".join(f'<span class="key"><span class="swatch" style="background:{c}">'
                            f"</span>{escape(axis)}</span>" for axis, c in swatches.items())
    special = (f'<span class="key"><span class="swatch" style="background:'
               f'{layers.css(layers.NO_HIT_RGB)}"></span>no hit (distance 0)</span>'
               f'<span class="key"><span class="swatch" style="background:'
               f'{layers.css(layers.OUTSIDE_RGB)}"></span>outside image (valid 0)</span>')
    valid_legend = (f'<span class="key"><span class="swatch" style="background:'
                    f'{layers.css(layers.VALID_RGB)}"></span>valid 1 (the model has a ray)</span>'
                    f'<span class="key"><span class="swatch" style="background:'
                    f'{layers.css(layers.OUTSIDE_RGB)}"></span>valid 0</span>')
    template = Template(resources.files("omnisynth.viewer").joinpath("page.html")
                        .read_text(encoding="utf-8"))
    # "<" only occurs inside JSON strings: escaped, no text can close the script element
    blob = json.dumps(_finite(data), separators=(",", ":"), allow_nan=False
                      ).replace("<", "\\u003c")
    return template.substitute(
        title=escape(f"{dataset.name}: omnisynth viewer"), header=_header(dataset, records,
                                                                          report),
        trajectory_top=views["top"], trajectory_front=views["front"],
        normal_legend=normal_legend + special, distance_legend="",
        valid_legend=valid_legend, data=blob,
        width=cam["width"], height=cam["height"])
