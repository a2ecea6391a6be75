"""Read an omnisynth dataset folder (dataset.json and its images) without Mitsuba or the spec."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnisynth.render.cameras import CameraParameterError, UnifiedCamera
from omnisynth.render.targets import Checkerboard, Target, target_from_record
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


def load_dataset(root: str | Path) -> Dataset:
    """Parse ``root/dataset.json``; a missing or malformed file is a clear ValidationError."""
    root = Path(root)
    path = root / "dataset.json"
    if not path.is_file():
        hint = (" (its frames/ folder exists: the render did not finish; run the same "
                "omnisynth render command again to resume)") if (root / "frames").is_dir() else ""
        raise ValidationError(f"{path}: not found{hint}")
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValidationError(f"{path}: not readable JSON ({err})") from None
    try:
        cam = raw["camera"]
        camera = UnifiedCamera.from_opencv(cam["K"], cam["D"], cam["xi"], cam["width"],
                                           cam["height"])
        boards = {t["id"]: target_from_record(t) for t in raw["targets"]}
        views = []
        for frame in raw["frames"]:
            for t in frame["targets"]:
                board = boards[t["id"]]
                corners = np.array([[np.nan, np.nan] if c[0] is None else c
                                    for c in t["corners_px"]], dtype=float)
                ids = t.get("corner_ids")
                views.append(TargetView(
                    frame_id=str(frame["id"]), target_id=t["id"], image=root / frame["image"],
                    inner_corners=board.inner_corners if isinstance(board, Checkerboard)
                    else None,
                    object_points=np.asarray(t["object_points"], dtype=float),
                    corners_px=corners, corners_valid=np.asarray(t["corners_valid"], bool),
                    T_cam_target=np.asarray(t["T_cam_target"], dtype=float), target=board,
                    corner_ids=None if ids is None else np.asarray(ids, dtype=int)))
    except (KeyError, TypeError, IndexError, ValueError, CameraParameterError) as err:
        raise ValidationError(f"{path}: not an omnisynth dataset ({type(err).__name__}: {err})"
                              ) from None
    return Dataset(root=root, name=str(raw.get("name", root.name)), camera=camera, views=views,
                   raw=raw)
