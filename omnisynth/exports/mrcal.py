"""mrcal's input for ``mrcal-calibrate-cameras``: the images and a ``corners.vnl`` of their
chessboard corners (detected with OpenCV's classic detector, or the exact truth).

``corners.vnl`` (dkogan/mrcal ``doc/recipes.org``, "Using a non-mrgingham corner detector";
``doc/how-to-calibrate.org``): a vnlog with the header ``# filename x y level``; every image
with a detection contributes exactly W x H rows in the board's grid order (the first row of
corners point by point, then the next: index = i * W + j, which is our object-point order);
``level`` 0 is a corner at full resolution and ``-`` a corner to skip; an image without a
detection is one row ``FILENAME - - -``. Pixel coordinates are OpenCV's, which mrcal's OPENCV
lens models share (their cx, cy are OpenCV's). mrcal's boards are chessboards, so only a
dataset with one checkerboard target can be exported.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from omnisynth.exports.tools import _single_target
from omnisynth.validate.calibrators.mrcal import SPLINED_LENSMODEL
from omnisynth.validate.dataset.load import Dataset, check_frame_id, dataset_file
from omnisynth.validate.detection.observe import observe
from omnisynth.validate.errors import ValidationError


def corner_rows(dataset: Dataset, truth: bool) -> dict[str, np.ndarray | None]:
    """Frame id -> (W*H, 3) rows (x, y, level; NaN level to skip), None where no board was
    found; from the classic detector or, with ``truth``, the exact corners."""

    rows: dict[str, np.ndarray | None] = {
        check_frame_id(f["id"], f"frames[{k}].id", dataset.root): None
        for k, f in enumerate(dataset.raw["frames"])}
    if truth:
        for tv in dataset.views:
            level = np.where(tv.corners_valid, 0.0, np.nan)
            rows[tv.frame_id] = np.column_stack([tv.corners_px, level])
        return rows
    views, _ = observe(dataset, "classic", detectors=())
    for view in views:
        frame_id = view.id.split("/")[0]
        rows[frame_id] = np.column_stack([view.image_points, np.zeros(len(view.image_points))])
    return rows


def vnl_lines(rows: dict[str, np.ndarray | None], names: dict[str, str]) -> list[str]:
    """corners.vnl's lines (see the module docstring)."""
    lines = ["# filename x y level"]
    for frame_id, table in rows.items():
        name = names[frame_id]
        if table is None or np.isnan(table[:, 2]).all():
            lines.append(f"{name} - - -")
            continue
        for x, y, level in table.tolist():
            lines.append(f"{name} - - -" if np.isnan(level) else f"{name} {x!r} {y!r} 0")
    return lines


def export(dataset: Dataset, out: Path, clock: object, truth: bool = False,
           named: Path | None = None) -> dict:
    """Copy the images, write corners.vnl and README.txt (``named``: the folder's final path;
    the README's commands run in it). A rig is refused (its cameras' images share frame ids:
    copied into one images/ folder, each camera's would replace the one before)."""
    if dataset.is_rig:
        names = ", ".join(m.name for m in dataset.rig or ())
        raise ValidationError(f"DATASET {dataset.root}: a rig ({names}); the mrcal export "
                              "takes a one-camera dataset (euroc, rosbag, kalibr and basalt "
                              "export every camera of a rig)")
    target = _single_target(dataset, "mrcal", ("checkerboard",))
    (out / "images").mkdir()
    names = {}
    for k, frame in enumerate(dataset.raw["frames"]):
        # the file is named after the frame id: one file name, checked here again (--no-verify
        # skips verify, whose ids could otherwise be ../../outside)
        frame_id = check_frame_id(frame["id"], f"frames[{k}].id", dataset.root)
        name = f"images/{frame_id}.png"
        copy = out / name
        if copy.parent != out / "images":
            raise ValidationError(f"frames[{k}].id: {frame_id!r} names no file in images/")
        shutil.copyfile(dataset_file(dataset.root, frame["image"], f"frames[{k}].image"), copy)
        names[frame_id] = name
    rows = corner_rows(dataset, truth)
    (out / "corners.vnl").write_text("\n".join(vnl_lines(rows, names)) + "\n")
    cols, rows_n = target["inner_corners"]
    cam = dataset.camera
    focal = cam.fu / (1.0 + cam.xi)  # the slope of the unified model at the centre, px/rad
    (out / "README.txt").write_text(f"""omnisynth export of {dataset.root} for mrcal.

images/NNNN.png   the dataset's images
corners.vnl       their chessboard corners ({'exact truth' if truth else 'detected'}),
                  {cols} x {rows_n} per image in grid order, '-' where a corner is skipped

In {named or out} (mrcal runs in Debian's python3: apt install mrcal), as
omnisynth's mrcal-splined calibrator runs it:
    mrcal-calibrate-cameras --corners-cache corners.vnl \\
        --lensmodel {SPLINED_LENSMODEL} \\
        --focal {focal:.1f} --object-spacing {target['square_size']!r} \\
        --object-width-n {cols} --object-height-n {rows_n} 'images/*.png'
(--focal: fu / (1 + xi) of the true camera, its slope at the centre in pixels per radian.)
A result omnisynth reads today is a LENSMODEL_OPENCV8 one (omnisynth camera show FILE):
    omnisynth validate {dataset.root} --result camera-0.cameramodel
""")
    found = sum(r is not None for r in rows.values())
    return {"frames": len(rows), "with_corners": found}
