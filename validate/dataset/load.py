"""Read an omnisynth dataset folder (dataset.json and its images) without Mitsuba or the spec.

What dataset.json says is untrusted even where ``--no-verify`` skips the integrity check: the
file is read bounded, and the names it gives are file names inside the folder
(:func:`dataset_file`, :func:`check_frame_id`), so no command reads or writes outside the
dataset (or its own output folder) whatever the file says."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from omnisynth.core.files import UnreadableFileError, load_json_capped
from omnisynth.core.reporting import shown
from omnisynth.render.cameras import CameraParameterError, UnifiedCamera
from omnisynth.render.dataset_folder import MAX_DATASET_JSON_BYTES
from omnisynth.render.targets import Checkerboard, Target, target_from_record
from omnisynth.validate.dataset.problems import DATASET_JSON, inside_folder, kind_of, safe_name
from omnisynth.validate.errors import ValidationError


@dataclass(frozen=True)
class TargetView:
    """One target in one frame, as the ground truth states it.

    Row k of ``object_points``, ``corners_px`` and ``corners_valid`` is the corner whose id
    (as the target's tool numbers it: OpenCV for checkerboards and ChArUco, Kalibr for the
    AprilGrid) is ``corner_ids[k]``; the writer lists corners by id, so corner_ids is 0..N-1
    unless the frame's entry gives ``corner_ids``.
    """

    frame_id: str
    target_id: str
    image: Path
    inner_corners: tuple[int, int] | None  # checkerboards only
    object_points: np.ndarray  # (N, 3) metres
    corners_px: np.ndarray  # (N, 2), NaN where not visible
    corners_valid: np.ndarray  # (N,)
    T_cam_target: np.ndarray
    target: Target | None = None  # the board, rebuilt from dataset.json's targets entry
    corner_ids: np.ndarray | None = None  # (N,) int; None: 0..N-1

    @property
    def view_id(self) -> str:
        return f"{self.frame_id}/{self.target_id}"

    @property
    def target_type(self) -> str:
        return self.target.TYPE if self.target is not None else "checkerboard"

    @property
    def ids(self) -> np.ndarray:
        """The tool's id of each listed corner (N,)."""
        if self.corner_ids is not None:
            return self.corner_ids
        return np.arange(len(self.object_points))


@dataclass(frozen=True)
class Dataset:
    root: Path
    name: str
    camera: UnifiedCamera
    views: list[TargetView]
    raw: dict


def _cut(text: str, limit: int = 120) -> str:
    """An exception's text on one line and at most ``limit`` characters (numpy and Python
    quote the value they could not convert, which comes from the file)."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[:limit - 3] + "..."


def dataset_file(root: Path, name: Any, field: str, real_root: Path | None = None) -> Path:
    """``root / name`` for a file name dataset.json gives (``field``: where, for the error):
    a relative POSIX path inside the folder (:func:`~omnisynth.validate.dataset.problems.
    inside_folder`: no ``..``, not absolute, no NUL) whose resolved path, symbolic links
    followed, stays inside the resolved ``root`` (``real_root``: that, when the caller has it).
    Else ValidationError naming dataset.json and the field. A dataset's names are checked so
    even with ``--no-verify``: no command reads outside the dataset it was given."""
    where = f"{root / DATASET_JSON}: {field}"
    if not inside_folder(name):
        if isinstance(name, str) and "\0" in name:
            raise ValidationError(f"{where}: {shown(name)} holds a NUL character")
        raise ValidationError(f"{where}: {shown(name)} is not a relative path inside the "
                              "dataset")
    path = root / name
    real_root = real_root or root.resolve()
    try:
        real = path.resolve()
    except (OSError, RuntimeError) as err:  # a loop of links
        raise ValidationError(f"{where}: {shown(name)} cannot be resolved ({_cut(err)})"
                              ) from None
    if not real.is_relative_to(real_root):
        raise ValidationError(f"{where}: {shown(name)} leads outside the dataset (through a "
                              "symbolic link)")
    return path


def check_frame_id(value: Any, field: str, root: Path) -> str:
    """A frame id as a file name may hold it (the exports name files after it: ``<id>.png``):
    a string that :func:`~omnisynth.validate.dataset.problems.safe_name` accepts."""
    frame_id = str(value) if isinstance(value, int) and not isinstance(value, bool) else value
    if not safe_name(frame_id):
        raise ValidationError(f"{root / DATASET_JSON}: {field}: {shown(value)} is not a frame "
                              "id (one file name: no '/', '\\', NUL, '.' or '..')")
    return frame_id


def load_dataset(root: str | Path) -> Dataset:
    """Parse ``root/dataset.json``; a missing or malformed file is a clear ValidationError.

    dataset.json is read bounded (:func:`omnisynth.core.files.load_json_capped`: a regular
    file of at most :data:`~omnisynth.render.dataset_folder.MAX_DATASET_JSON_BYTES`, the
    writer's own cap, nested at most 64 deep); frame ids and image names are checked as file
    names inside the folder (:func:`check_frame_id`, :func:`dataset_file`)."""
    root = Path(root)
    path = root / DATASET_JSON
    if not path.exists() and not path.is_symlink():
        hint = (" (its frames/ folder exists: the render did not finish; run the same "
                "omnisynth render command again to resume)") if (root / "frames").is_dir() else ""
        raise ValidationError(f"{path}: not found{hint}")
    try:
        raw = load_json_capped(path, MAX_DATASET_JSON_BYTES)
    except UnreadableFileError as err:
        raise ValidationError(f"{path}: not readable JSON ({err})") from None
    if not isinstance(raw, dict):
        raise ValidationError(f"{path}: not an omnisynth dataset (expected a JSON object, got "
                              f"{kind_of(raw)})")
    real_root = root.resolve()
    try:
        cam = raw["camera"]
        camera = UnifiedCamera.from_opencv(cam["K"], cam["D"], cam["xi"], cam["width"],
                                           cam["height"])
        boards = {t["id"]: target_from_record(t) for t in raw["targets"]}
        views = []
        for k, frame in enumerate(raw["frames"]):
            frame_id = check_frame_id(frame["id"], f"frames[{k}].id", root)
            image = dataset_file(root, frame["image"], f"frames[{k}].image", real_root)
            for t in frame["targets"]:
                board = boards[t["id"]]
                corners = np.array([[np.nan, np.nan] if c[0] is None else c
                                    for c in t["corners_px"]], dtype=float)
                ids = t.get("corner_ids")
                views.append(TargetView(
                    frame_id=frame_id, target_id=t["id"], image=image,
                    inner_corners=board.inner_corners if isinstance(board, Checkerboard)
                    else None,
                    object_points=np.asarray(t["object_points"], dtype=float),
                    corners_px=corners, corners_valid=np.asarray(t["corners_valid"], bool),
                    T_cam_target=np.asarray(t["T_cam_target"], dtype=float), target=board,
                    corner_ids=None if ids is None else np.asarray(ids, dtype=int)))
    except ValidationError:  # a name or an id, said by the checks above
        raise
    except (KeyError, TypeError, IndexError, ValueError, CameraParameterError) as err:
        raise ValidationError(f"{path}: not an omnisynth dataset ({type(err).__name__}: "
                              f"{_cut(err)})") from None
    return Dataset(root=root, name=str(raw.get("name", root.name)), camera=camera, views=views,
                   raw=raw)
