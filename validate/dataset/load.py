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
from omnisynth.render.cameras import MODELS, CameraModelBase, CameraParameterError, UnifiedCamera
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
class RigMember:
    """One camera of a rig dataset as dataset.json's ``rig`` entry states it."""

    name: str
    camera: CameraModelBase
    T_rig_cam: np.ndarray


@dataclass(frozen=True)
class Dataset:
    """A dataset's truth as one camera sees it: ``camera`` and its ``views``. For a rig,
    ``camera_name`` says which of ``rig``'s cameras that is (the first unless asked);
    :func:`load_dataset` with ``camera=`` gives another's."""

    root: Path
    name: str
    camera: CameraModelBase
    views: list[TargetView]
    raw: dict
    camera_name: str = ""
    rig: tuple[RigMember, ...] | None = None

    @property
    def is_rig(self) -> bool:
        return self.rig is not None


def camera_from_record(record: Any) -> CameraModelBase:
    """A dataset.json camera record -> its registry camera: the unified model from its OpenCV
    form (K, D, xi: what validate has always read), any other from ``model`` and
    ``parameters`` (KeyError, TypeError, CameraParameterError on a malformed record)."""
    if not isinstance(record, dict):
        raise TypeError(f"camera: expected an object, got {type(record).__name__}")
    model = record.get("model", UnifiedCamera.MODEL)
    if model == UnifiedCamera.MODEL and "K" in record:
        return UnifiedCamera.from_opencv(record["K"], record["D"], record["xi"],
                                         record["width"], record["height"])
    if model not in MODELS:
        raise CameraParameterError(f"camera.model: unknown {shown(model)}; known: "
                                   f"{', '.join(MODELS)}")
    return MODELS[model].from_dict(record["parameters"])


def rig_members(raw: dict) -> tuple[RigMember, ...] | None:
    """dataset.json's ``rig`` cameras, None for a one-camera dataset (errors as above)."""
    rig = raw.get("rig")
    if rig is None:
        return None
    members = []
    if not isinstance(rig, dict) or not isinstance(rig.get("cameras"), list):
        raise TypeError("rig: expected an object with a list of cameras")
    for k, entry in enumerate(rig["cameras"]):
        if not isinstance(entry, dict):
            raise TypeError(f"rig.cameras[{k}]: expected an object")
        name = entry["name"]
        if not isinstance(name, str) or not safe_name(name) or "/" in name:
            raise ValueError(f"rig.cameras[{k}].name: not a folder name, got {shown(name)}")
        pose = np.asarray(entry["T_rig_cam"], dtype=float)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise ValueError(f"rig.cameras[{k}].T_rig_cam: must be a finite 4x4 matrix")
        members.append(RigMember(name=name, camera=camera_from_record(entry["camera"]),
                                 T_rig_cam=pose))
    if not members or len({m.name for m in members}) != len(members):
        raise ValueError("rig.cameras: must list at least one camera, each name once")
    return tuple(members)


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


def load_dataset(root: str | Path, camera: str | None = None) -> Dataset:
    """Parse ``root/dataset.json``; a missing or malformed file is a clear ValidationError.
    For a rig, the truth of the camera called ``camera`` (default: the rig's first); a
    one-camera dataset takes no name.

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
        rig = rig_members(raw)
        if rig is None:
            if camera is not None:
                raise ValidationError(f"{root}: --camera {shown(camera)}: the dataset has one "
                                      "camera (it is not a rig)")
            chosen, model = "", camera_from_record(raw["camera"])
        else:
            names = [m.name for m in rig]
            if camera is not None and camera not in names:
                raise ValidationError(f"{root}: --camera {shown(camera)}: no such camera in "
                                      f"the rig (it has {', '.join(names)})")
            member = rig[names.index(camera)] if camera is not None else rig[0]
            chosen, model = member.name, member.camera
        boards = {t["id"]: target_from_record(t) for t in raw["targets"]}
        views = []
        for k, frame in enumerate(raw["frames"]):
            if frame.get("camera", "") != chosen:
                continue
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
    return Dataset(root=root, name=str(raw.get("name", root.name)), camera=model, views=views,
                   raw=raw, camera_name=chosen, rig=rig)
