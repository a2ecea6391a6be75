"""The dataset card: ``README.md`` (what the dataset is, how to check and load it) and
``contact_sheet.png`` (a thumbnail of every frame, or of an even sample, labelled with its id).

Both are made from dataset.json's record (render/dataset_format.py: dataset_record) and the
frames' PNGs, so they are a function of the dataset: the same dataset gives the same bytes
(OpenCV's Hershey font and area resampling, Pillow's PNG writer with no time chunk).
render/dataset.py writes them, atomically, just before dataset.json, which lists their sha256
in ``files`` (so ``omnisynth verify`` and ``sha256sum -c`` check them like every other file).

:data:`README_MARKER` opens every card and the contact sheet carries :data:`SHEET_KEY` in a
PNG text chunk: that is how the writer knows a ``README.md`` or ``contact_sheet.png`` in a
folder is its own (render/dataset_folder.py), not the user's, before overwriting it.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from omnisynth.render.cameras import MODELS, CameraModelBase, UnifiedCamera
from omnisynth.render.dataset_format import (
    CARD_CONTACT_SHEET,
    CARD_README,
    CARD_TABLE,
    EXR_CHANNELS,
)

README_MARKER = "<!-- omnisynth dataset card"
"""The first characters of every README.md the writer makes."""
SHEET_KEY = "omnisynth-contact-sheet"
"""The contact sheet's PNG text chunk: JSON with each thumbnail's frame id and rectangle."""

SHEET_MAX_WIDTH = 1600
"""Widest contact sheet (pixels)."""
SHEET_MAX_FRAMES = 64
"""Most thumbnails: a dataset with more frames shows an even sample (first and last kept)."""
SHEET_GAP = 4
LABEL_HEIGHT = 20
"""Pixels of the label strip under each thumbnail (the frame id, black on white)."""
SHEET_BACKGROUND = (40, 40, 40)

VERIFY_SHA256SUM = ("python3 -c 'import json; [print(f\"{d}  {n}\") for n, d in "
                    "json.load(open(\"dataset.json\"))[\"files\"].items()]' | sha256sum -c -")
"""The card's sha256sum line (run in the dataset folder): dataset.json's ``files`` in
sha256sum's own format (``DIGEST  NAME``), checked by coreutils."""
VERIFY_SHA256SUM_JQ = ("jq -r '.files | to_entries[] | \"\\(.value)  \\(.key)\"' dataset.json"
                       " | sha256sum -c -")
"""The same check with jq instead of Python."""


# ---------------------------------------------------------------------------------------------
# README.md
# ---------------------------------------------------------------------------------------------


def card_text(dataset: dict[str, Any], spec_file: str | None = None) -> str:
    """The card (markdown) of the dataset whose dataset.json content is ``dataset``;
    ``spec_file``: the spec's file name, if it came from one. Every command it gives runs in
    the dataset's folder, so the card does not depend on where the folder is or its name."""
    camera = record_camera(dataset["camera"])
    frames = dataset["frames"]
    info = dataset.get(CARD_TABLE) or {}
    render, response = dataset["render"], dataset["response"]
    shown = len(sampled_frames(len(frames)))
    lines = [f"{README_MARKER}: written by omnisynth with dataset.json, which lists its "
             "sha256 -->", f"# {dataset['name']}", ""]
    for paragraph in (dataset.get("description") or "", info.get("description") or ""):
        if paragraph.strip():
            lines += [paragraph.strip(), ""]
    lines += [f"![contact sheet: {shown} of {len(frames)} frames, each labelled with its id]"
              f"({CARD_CONTACT_SHEET})", "", "## What it is", "", "| | |", "|---|---|"]
    rig = dataset.get("rig")
    cameras = ([(None, camera)] if rig is None else
               [(c["name"], record_camera(c["camera"])) for c in rig["cameras"]])
    rows = []
    if rig is not None:
        rows.append(("rig", f"{len(cameras)} cameras, each with its own folder and truth: "
                            + "; ".join(_member_text(c) for c in rig["cameras"])))
    for name, member in cameras:
        label = "" if name is None else f" ({name})"
        rows += [
            (f"camera model{label}", f"`{member.MODEL}`: {MODEL_TEXT[member.MODEL]}; pixels and "
                                     "axes as OpenCV's: (0, 0) is the centre of the top-left "
                                     "pixel, x right, y down, z forward, metres"),
            (f"lens parameters{label}", _parameters_text(member)),
            (f"image size{label}", f"{member.width} x {member.height} pixels"),
            (f"field of view{label}", field_of_view_text(member)),
        ]
    rows += [
        ("frames", _frames_text(dataset)),
        ("targets", _targets_text(dataset["targets"])),
        ("rendering", f"{render['spp']} samples per pixel, Mitsuba variant "
                      f"`{render['variant']}`, max depth {render['max_depth']}, seed "
                      f"{dataset['seed']}; camera response {_response_text(response)}"),
        ("spec", (f"`{spec_file}`, " if spec_file else "") + "embedded whole in dataset.json "
                 "(`spec`)"),
        ("licence", f"`{info['license']}` (SPDX)" if info.get("license") else
                    "not stated (the spec has no `[dataset] license`)"),
        ("authors", ", ".join(info["authors"]) if info.get("authors") else
                    "not stated (the spec has no `[dataset] authors`)"),
        ("software", _software_text(dataset.get("software") or {})),
    ]
    lines += [f"| {name} | {_cell(text)} |" for name, text in rows]
    lines += [
        "", "The ground truth is in dataset.json: per frame `T_cam_world` (4x4, world to "
        "camera) and per target `T_cam_target`, `object_points` (metres, the target's frame), "
        "`corners_px` (exact projections) and `corners_valid`; "
        + ("the camera in OpenCV (`K`, `D`, `xi`) and Kalibr form." if rig is None
           and camera.MODEL == UnifiedCamera.MODEL else
           "each camera by its model and parameters (`camera`"
           + (", and `rig`: every camera with its `T_rig_cam`; a frame's `camera` names the "
              "camera and `T_world_rig` the rig's pose)." if rig is not None else ").")),
        "",
        "## Verify", "",
        "Every file's sha256 is listed in dataset.json (`files`). In this folder, with "
        "coreutils' sha256sum:", "", "```sh", VERIFY_SHA256SUM, "```", "",
        "or with jq:", "", "```sh", VERIFY_SHA256SUM_JQ, "```", "",
        "With omnisynth (checksums, image sizes, every EXR's layers, each PNG the camera "
        "response of its EXR, the poses and corners against the embedded spec), in this "
        "folder (or give its path instead of `.`):", "", "```sh", "omnisynth verify .", "```",
        "", "## Load", "", "```python", "import omnisynth", "",
        'dataset = omnisynth.load(".")  # this folder; from elsewhere, its path', "```", ""]
    return "\n".join(lines)


MODEL_TEXT = {
    "omnidir": "the unified sphere model (Mei; OpenCV `cv2.omnidir`)",
    "ucm": "the unified camera model in basalt's alpha form",
    "eucm": "the enhanced unified camera model (Khomutenko et al. 2016; basalt's eucm)",
    "ds": "the double sphere model (Usenko et al. 2018; basalt's ds, Kalibr's ds)",
    "kb4": "Kannala-Brandt (OpenCV `cv2.fisheye`, Kalibr's pinhole-equidistant, basalt's kb4)",
    "pinhole_radtan8": "a pinhole with OpenCV's rational radial-tangential distortion "
                       "(k1, k2, p1, p2, k3 .. k6)",
}
"""How the card names each registry model."""


def record_camera(record: dict[str, Any]) -> CameraModelBase:
    """dataset.json's camera record -> its registry camera (model and parameters)."""
    return MODELS[record.get("model", UnifiedCamera.MODEL)].from_dict(record["parameters"])


def _parameters_text(camera: CameraModelBase) -> str:
    """The lens parameters, xi first for the unified model (as the paper gives them)."""
    names = camera.PARAMETER_NAMES
    if camera.MODEL == UnifiedCamera.MODEL:
        names = ("xi", *(n for n in names if n != "xi"))
    return ", ".join(f"{name} = {_number(getattr(camera, name))}" for name in names)


def _member_text(member: dict[str, Any]) -> str:
    """A rig camera in one clause: its name, model and position in the rig (metres)."""
    position = ", ".join(f"{v:.4g}" for v in np.asarray(member["T_rig_cam"])[:3, 3])
    return (f"`{member['name']}/` ({member['camera']['model']}, "
            f"{member['camera']['width']}x{member['camera']['height']}, at ({position}) m in "
            "the rig)")


def field_of_view_text(camera: CameraModelBase) -> str:
    """The field of view the image sees over the lens' image circle (its valid region)."""
    seen, share = camera.seen_field_of_view()  # as `omnisynth camera show` gives it
    if share == 0.0:
        return "none: no pixel lifts to a ray"
    share *= 100.0
    circle = 2.0 * math.degrees(camera.max_theta)
    us, vs = np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float)
    edges = np.concatenate([np.stack([us, np.zeros_like(us)], -1),
                            np.stack([us, np.full_like(us, camera.height - 1)], -1),
                            np.stack([np.zeros_like(vs), vs], -1),
                            np.stack([np.full_like(vs, camera.width - 1), vs], -1)])
    cut = bool(camera.unproject(edges)[1].any())  # a valid pixel on the image's edge
    if cut:
        return (f"{seen:.1f} degrees over the image: the widest ray a pixel sees is "
                f"{seen / 2:.1f} degrees off the axis; the image's edges cut the image circle "
                f"(the lens model's {circle:.1f} degrees), {share:.1f} % of the pixels lie "
                "inside it")
    return (f"{seen:.1f} degrees: the whole image circle lies inside the image "
            f"({share:.1f} % of the pixels; the widest ray is {seen / 2:.1f} degrees off the "
            "axis)")


def _frames_text(dataset: dict[str, Any]) -> str:
    frames = dataset["frames"]
    rig = dataset.get("rig")
    # the recorded layers (EXR_CHANNELS, and ``vignetting`` where a camera has vignetting)
    layers = ", ".join(dataset.get("render", {}).get("exr_channels") or EXR_CHANNELS)
    if rig is None:
        text = (f"{len(frames)}: `images/NNNN.png` (8-bit RGB after the camera response), "
                f"`exr/NNNN.exr` (linear layers {layers}), `frames/NNNN.json`")
    else:
        poses = len({f["id"] for f in frames})
        text = (f"{len(frames)} images, {poses} rig poses seen by {len(rig['cameras'])} "
                "cameras: `CAMERA/images/NNNN.png` (8-bit RGB after the camera response), "
                f"`CAMERA/exr/NNNN.exr` (linear layers {layers}), "
                "`CAMERA/frames/NNNN.json`")
    stamps = [f["timestamp_ns"] for f in frames if "timestamp_ns" in f]
    if stamps:
        text += (f"; a sequence with `timestamp_ns` from {stamps[0] / 1e9:.3f} to "
                 f"{stamps[-1] / 1e9:.3f} s")
    if dataset.get("motions"):
        text += f"; {len(dataset['motions'])} camera motions between frames (`motions`)"
    return text


def _targets_text(targets: list[dict[str, Any]]) -> str:
    if not targets:
        return "none"
    return f"{len(targets)}: " + "; ".join(target_text(t) for t in targets)


def target_text(record: dict[str, Any]) -> str:
    """One target of dataset.json's ``targets``: id, type, pattern and printed size."""
    kind = record.get("type", "checkerboard")
    if kind == "checkerboard":
        cols, rows = record["inner_corners"]
        square = record["square_size"]
        pattern = (f"checkerboard, {cols} x {rows} inner corners ({cols * rows} corners), "
                   f"{_mm(square)} squares")
        size = ((cols + 1) * square + 2 * record["border"],
                (rows + 1) * square + 2 * record["border"])
    elif kind == "aprilgrid":
        cols, rows, tag = record["tag_cols"], record["tag_rows"], record["tag_size"]
        spacing = record["tag_spacing"] * tag
        pattern = (f"Kalibr AprilGrid {record['family']}, {cols} x {rows} tags "
                   f"({4 * cols * rows} corners) of {_mm(tag)}, spacing ratio "
                   f"{_number(record['tag_spacing'])}")
        size = (cols * tag + (cols + 1) * spacing + 2 * record["border"],
                rows * tag + (rows + 1) * spacing + 2 * record["border"])
    elif kind == "charuco":
        sx, sy = record["squares"]
        pattern = (f"OpenCV ChArUco `{record['dictionary']}`, {sx} x {sy} squares "
                   f"({(sx - 1) * (sy - 1)} corners) of {_mm(record['square_size'])}, markers "
                   f"{_mm(record['marker_size'])}")
        size = (sx * record["square_size"] + 2 * record["border"],
                sy * record["square_size"] + 2 * record["border"])
    else:
        return f"`{record.get('id')}`, {kind}"
    return f"`{record['id']}`, {pattern}, printed {size[0]:.3g} x {size[1]:.3g} m"


def _response_text(response: dict[str, Any]) -> str:
    curve = response["curve"] + (f" {_number(response['gamma'])}" if response["curve"] ==
                                 "gamma" else "")
    text = f"{curve}, exposure {_number(response['exposure'])}"
    noise = response.get("noise")
    if noise:
        text += (f", sensor noise (full well {_number(noise['full_well'])} e-, read noise "
                 f"{_number(noise['read_noise'])} e-)")
    return text + ", seeded per frame"


def _software_text(software: dict[str, str]) -> str:
    names = (("omnisynth", "omnisynth"), ("omnisynth_format", "dataset format"),
             ("mitsuba", "Mitsuba"), ("drjit", "Dr.Jit"), ("python", "Python"),
             ("numpy", "NumPy"), ("opencv", "OpenCV"))
    known = [f"{label} {software[key]}" for key, label in names if key in software]
    others = [f"{key} {value}" for key, value in sorted(software.items())
              if key not in dict(names)]
    return ", ".join(known + others)


def _number(value: float) -> str:
    return format(float(value), ".10g")


def _mm(metres: float) -> str:
    return f"{format(metres * 1000, '.6g')} mm"


def _cell(text: str) -> str:
    """Text for one markdown table cell (a ``|`` would end it, a line break the row)."""
    return " ".join(text.split()).replace("|", "\\|")


# ---------------------------------------------------------------------------------------------
# contact_sheet.png
# ---------------------------------------------------------------------------------------------


def sampled_frames(count: int, limit: int = SHEET_MAX_FRAMES) -> list[int]:
    """The frame indices the sheet shows: all of them, or ``limit`` evenly spread from the
    first to the last."""
    if count <= limit:
        return list(range(count))
    return [round(k * (count - 1) / (limit - 1)) for k in range(limit)]


def sheet_layout(count: int, width: int, height: int) -> tuple[int, int, int, int]:
    """(columns, rows, thumbnail width, thumbnail height) for ``count`` frames of
    ``width`` x ``height``: a near-square grid at most SHEET_MAX_WIDTH wide."""
    cols = max(1, math.ceil(math.sqrt(count)))
    rows = max(1, math.ceil(count / cols))
    thumb_w = max(1, min(width, (SHEET_MAX_WIDTH - SHEET_GAP * (cols + 1)) // cols))
    thumb_h = max(1, round(thumb_w * height / width))
    return cols, rows, thumb_w, thumb_h


def label_image(text: str, width: int) -> np.ndarray:
    """The label strip under a thumbnail (LABEL_HEIGHT x width, RGB): ``text`` in black on
    white, centred (cut at the strip's edges when it is wider)."""
    strip = np.full((LABEL_HEIGHT, width, 3), 255, dtype=np.uint8)
    font, scale, thickness = cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1
    (w, h), _ = cv2.getTextSize(text, font, scale, thickness)
    x = max(2, (width - w) // 2)
    y = (LABEL_HEIGHT + h) // 2
    cv2.putText(strip, text, (x, y), font, scale, (0, 0, 0), thickness, cv2.LINE_AA)
    return strip


def contact_sheet(root: Path, dataset: dict[str, Any]) -> bytes:
    """The PNG bytes of the contact sheet of the dataset in ``root`` (its frames' images)."""
    from PIL import Image, PngImagePlugin

    frames = dataset["frames"]
    camera = dataset["camera"]
    chosen = [frames[k] for k in sampled_frames(len(frames))]
    cols, rows, thumb_w, thumb_h = sheet_layout(len(chosen), camera["width"], camera["height"])
    cell_h = thumb_h + LABEL_HEIGHT
    sheet = np.empty((SHEET_GAP + rows * (cell_h + SHEET_GAP),
                      SHEET_GAP + cols * (thumb_w + SHEET_GAP), 3), dtype=np.uint8)
    sheet[:] = SHEET_BACKGROUND
    layout = []
    for k, frame in enumerate(chosen):
        x = SHEET_GAP + (k % cols) * (thumb_w + SHEET_GAP)
        y = SHEET_GAP + (k // cols) * (cell_h + SHEET_GAP)
        bgr = cv2.imread(str(root / frame["image"]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise OSError(f"{root / frame['image']}: cannot be read for the contact sheet")
        thumb = cv2.resize(bgr, (thumb_w, thumb_h), interpolation=cv2.INTER_AREA)
        sheet[y:y + thumb_h, x:x + thumb_w] = thumb[:, :, ::-1]
        label = f"{frame['camera']}/{frame['id']}" if frame.get("camera") else frame["id"]
        sheet[y + thumb_h:y + cell_h, x:x + thumb_w] = label_image(label, thumb_w)
        layout.append({"id": label, "x": x, "y": y, "width": thumb_w, "height": thumb_h})
    info = PngImagePlugin.PngInfo()
    info.add_text("Title", f"{dataset['name']}: {len(chosen)} of {len(frames)} frames")
    info.add_text("Software", "omnisynth")
    info.add_text(SHEET_KEY, json.dumps({"frames": layout, "label_height": LABEL_HEIGHT,
                                         "of": len(frames)}, separators=(",", ":")))
    buffer = io.BytesIO()
    Image.fromarray(sheet, "RGB").save(buffer, "PNG", pnginfo=info, compress_level=9)
    return buffer.getvalue()


def card_files(root: Path, dataset: dict[str, Any], spec_file: str | None = None
               ) -> dict[str, bytes]:
    """The card's files (name -> bytes) of the dataset written to ``root``."""
    return {CARD_README: card_text(dataset, spec_file).encode(),
            CARD_CONTACT_SHEET: contact_sheet(root, dataset)}


def is_card_file(path: Path) -> bool:
    """True when ``path`` is a card file this writer made (README_MARKER first, or the
    contact sheet's text chunk near the start): such a file may be replaced."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return False
    if path.name == CARD_CONTACT_SHEET:
        return head.startswith(b"\x89PNG\r\n\x1a\n") and SHEET_KEY.encode() in head
    return head.startswith(README_MARKER.encode())
