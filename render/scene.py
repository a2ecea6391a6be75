"""Spec -> Mitsuba scene dictionaries, frame poses and per-frame target ground truth.

Mitsuba is imported only inside the functions that build Mitsuba objects, so the ground-truth
side of this module works without it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from omnisynth.core.geometry import invert, rotation_about, transform_points, unit
from omnisynth.render.cameras import CameraModelBase
from omnisynth.render.furniture import furnished_room, weight_emitters
from omnisynth.render.lens import Lens
from omnisynth.render.mitsuba_file import scene_file_objects
from omnisynth.render.occlusion import blocked_by_box_walls, blocked_by_spheres, blocked_segments
from omnisynth.render.poses import look_at, mitsuba_to_world, random_views
from omnisynth.render.spec_fields import LoopProgress, SpecError
from omnisynth.render.spec_types import (
    AroundTargetViews,
    CameraTiming,
    DatasetSpec,
    Motion,
    MotionViews,
    PlacedTarget,
    RigCamera,
    Room,
    TrajectoryViews,
)
from omnisynth.render.targets.deformation import deformed_points, mesh_shape

LIFT_AGREEMENT_RAD = 1e-4
"""Largest angle between a corner's ray and the lift of its pixel for the corner to count as
seen. The lift stops at a residual of RESIDUAL_TOLERANCE_PX = 1e-3 px; at the paper's camera
(about 220 px per radian near the axis, fewer towards the edge) that is a few 1e-6 rad, while a
fold's other ray lies far away (degrees), so 1e-4 rad separates them with margin."""


@dataclass(frozen=True)
class TargetTruth:
    """What one frame sees of one target (OpenCV pixel convention)."""

    id: str
    T_cam_target: np.ndarray
    object_points: np.ndarray  # (N, 3) metres, target frame; row k = the tool's corner id k
    corners_px: np.ndarray  # (N, 2) analytic projections (NaN where invalid)
    corners_valid: np.ndarray  # (N,) inside the image, valid region, face towards the camera
    corner_times_ns: np.ndarray | None = None
    """Rolling shutter only: each corner's time (N,) in ns after the frame's t_frame (row 0's
    time): v line_delay, v its row (the fixed point of :func:`rolling_target_truth`); NaN
    where invalid. None for a global shutter (every corner at t_frame)."""
    corners_hidden: np.ndarray | None = None
    """(N,) corners the image would show (in it, printed side, the lift agreeing) that another
    object hides (render/occlusion.py; not in corners_valid); None where no scene object was
    tested (a scene holding nothing but this one target)."""


@dataclass(frozen=True)
class Frame:
    """One image to render: pose ``index`` of the spec seen by one camera. A one-camera spec's
    frame has ``camera`` "" and T_world_rig = T_world_cam; a rig's has the camera's name and
    T_world_cam = T_world_rig T_rig_cam."""

    index: int
    T_world_cam: np.ndarray
    targets: tuple[TargetTruth, ...]
    timestamp_ns: int | None = None  # a sequence's frames only (views.mode = "trajectory")
    camera: str = ""
    T_world_rig: np.ndarray | None = None
    camera_model: CameraModelBase | None = None  # the camera that renders it (None: the spec's)
    ordinal: int = 0  # the camera's place in the rig (0 for one camera)
    rig_size: int = 1  # how many cameras see each pose
    timing: CameraTiming = field(default_factory=CameraTiming)  # its camera's clock, shutter
    time_ns: int | None = None
    """t_frame: the IMU/world time of row 0's mid-exposure (timestamp_ns + time_offset) where
    the timing is not the default; T_world_cam is the pose then. None otherwise."""
    lens: Lens = field(default_factory=Lens)  # its camera's lens (render/lens.py)

    @property
    def stream(self) -> int:
        """The frame's random stream number (its render's seed and its PNG's noise): the pose's
        index for one camera, index * rig_size + ordinal for a rig's camera (distinct per
        image: two cameras of a rig never share a sample pattern or a noise draw)."""
        return frame_stream(self.index, self.ordinal, self.rig_size)

    @property
    def id(self) -> str:
        """The pose's id, ``NNNN`` (the same for every camera of a rig)."""
        return f"{self.index:04d}"

    @property
    def folder(self) -> str:
        """The folder its files are under, with a trailing slash: ``cam0/`` (a rig's camera)
        or "" (one camera: ``images/``, ``exr/``, ``frames/`` at the top)."""
        return f"{self.camera}/" if self.camera else ""

    @property
    def key(self) -> str:
        """Unique within a dataset: ``cam0/0000`` for a rig's frame, ``0000`` otherwise."""
        return self.folder + self.id

    @property
    def T_cam_world(self) -> np.ndarray:
        return invert(self.T_world_cam)


def frame_stream(index: int, ordinal: int, rig_size: int) -> int:
    """See :attr:`Frame.stream` (the verifier computes it from dataset.json the same way)."""
    return index * rig_size + ordinal


def corners_seen(camera: CameraModelBase, points: np.ndarray, uv: np.ndarray,
                 candidates: np.ndarray, margin_px: float) -> np.ndarray:
    """Which corners (camera-frame ``points``, projected to ``uv``) the image shows: the
    ``candidates`` (projected validly, printed side towards the camera) that lie at least
    ``margin_px`` inside the image and whose pixel lifts to the corner's own ray within
    LIFT_AGREEMENT_RAD (:func:`target_truth`'s rule, shared by the rolling shutter's truth)."""
    valid = candidates & camera.in_image(uv, margin_px)
    rays, lifted = camera.unproject(np.where(valid[:, None], uv, 0.0))
    with np.errstate(invalid="ignore"):
        agree = np.einsum("ij,ij->i", rays, unit(points)) >= np.cos(LIFT_AGREEMENT_RAD)
    return valid & lifted & agree


def target_truth(camera: CameraModelBase, placed: PlacedTarget, T_cam_world: np.ndarray,
                 margin_px: float = 0.0) -> TargetTruth:
    """Project a target's corners into a camera at T_cam_world.

    Row k of the truth is the corner the target's tool numbers k (``object_points()``; the
    target modules say which tool and frame: OpenCV's for checkerboards and ChArUco boards,
    Kalibr's for the AprilGrid, whose printed face looks towards its +z).

    A corner is valid where it projects validly, at least ``margin_px`` inside the image, the
    camera is on the printed side of the board, and the pixel shows the corner: the lift
    of its pixel (the ray the sensor traces there) is the corner's own ray, to within
    LIFT_AGREEMENT_RAD. That last rule drops corners the projection places on a pixel the
    valid region does not include, and corners on a fold of the distortion, where the pixel's
    ray is another one.
    """
    t_cam_target = T_cam_world @ placed.T_world_target
    obj = placed.board.object_points()
    points = transform_points(t_cam_target, deformed_points(placed))  # obj: the ideal board
    uv, valid = camera.project(points)
    facing = invert(t_cam_target)[:3, 3] @ placed.board.face_normal() > 0.0  # printed side
    valid = corners_seen(camera, points, uv, valid & facing, margin_px)
    return TargetTruth(id=placed.board.id, T_cam_target=t_cam_target, object_points=obj,
                       corners_px=uv, corners_valid=valid)


RS_MAX_ITERATIONS = 20
RS_TOLERANCE_PX = 1e-7
"""The rolling-shutter fixed point v = project(T_cam_world(t_frame + v line_delay) X).v stops
when an iteration moves every corner by less than this (px). It contracts by about |dv/dt|
line_delay a step (1000 px/s x 30 us = 0.03), so 4 to 6 iterations reach it."""
POSE_TABLE_STEP_NS = 100_000
"""Longest step of a frame's pose table (ns) for an exposure (:func:`pose_table`); a rolling
shutter's step is its line delay (<= 100 us). tests/render/test_scene.py measures the table's
interpolation error against the spline: below 1e-6 px at 1.5 m/s and 3 rad/s."""


def timing_ns(timing: CameraTiming) -> tuple[int, int, int]:
    """(time_offset, exposure, line_delay) in integer ns (exposure even, line delay 0 for a
    global shutter)."""
    return (round(timing.time_offset * 1e9), round(timing.exposure * 1e9),
            round(timing.line_delay * 1e9) if timing.rolling else 0)


def pose_table_times(timing: CameraTiming, height: int, stamp_ns: int) -> tuple[int, int, int]:
    """(first time, step, count) in ns of a frame's pose table: samples t_k = first + k step,
    k < count (>= 2), covering every row's exposure, [t_frame - exposure/2, t_frame + (height -
    1) line_delay + exposure/2], t_frame = stamp + time_offset. A rolling shutter's step is its
    line delay, so row r's mid-exposure is sample r + exposure / (2 step) (exactly sample r
    for an instant); an exposure alone is cut into ceil(exposure / POSE_TABLE_STEP_NS) steps."""
    offset, exposure, delay = timing_ns(timing)
    first = stamp_ns + offset - exposure // 2
    span = (height - 1) * delay + exposure
    if delay:
        step = delay
    elif exposure:
        step = -(-exposure // -(-exposure // POSE_TABLE_STEP_NS))
    else:
        step = 1
    return first, step, max(2, -(-span // step) + 1)


def exposure_window(timing: CameraTiming, height: int, stamp_ns: int) -> tuple[int, int]:
    """[first, last] ns the frame's pose table spans (:func:`pose_table_times`)."""
    first, step, count = pose_table_times(timing, height, stamp_ns)
    return first, first + (count - 1) * step


@dataclass(frozen=True)
class PoseTable:
    """A frame's camera poses T_world_cam (OpenCV frame) at t_k = first_ns + k step_ns, for
    the sensor (render/sensor.py: set_pose_table): ``positions`` (K, 3) m, ``quaternions``
    (K, 4) (w, x, y, z) of R_world_cam, consecutive ones in one hemisphere; ``row_step`` =
    line_delay / step and ``exposure_steps`` = exposure / step: a ray of row r and time sample
    s in [0, 1] is at table coordinate r row_step + s exposure_steps."""

    first_ns: int
    step_ns: int
    positions: np.ndarray
    quaternions: np.ndarray
    row_step: float
    exposure_steps: float


def camera_poses(spline: object, T_rig_cam: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
    """T_world_cam (M, 4, 4) = spline(t) T_rig_cam at integer times (ns), t clipped to the
    spline's [start_ns, end_ns]: the spline spans the first to the last frame, so the last
    frame's later rows and the exposures' outer halves at either end see the camera held at
    the trajectory's end pose (the renderer and the truth alike)."""
    t = np.clip(np.asarray(t_ns, dtype=np.int64), spline.start_ns,  # type: ignore[attr-defined]
                spline.end_ns)  # type: ignore[attr-defined]
    return spline.poses(t) @ T_rig_cam  # type: ignore[attr-defined]


def rotation_quaternions(rotations: np.ndarray) -> np.ndarray:
    """(M, 3, 3) rotations -> (M, 4) unit quaternions (w, x, y, z), each in the hemisphere of
    the one before (so a linear blend of neighbours takes the short way)."""
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rotations).as_quat()[:, [3, 0, 1, 2]]
    for k in range(1, len(q)):
        if q[k] @ q[k - 1] < 0:
            q[k] = -q[k]
    return q


def pose_table(spline: object, T_rig_cam: np.ndarray, timing: CameraTiming, height: int,
               stamp_ns: int) -> PoseTable:
    """The frame's :class:`PoseTable` from the trajectory's spline (T_world_rig)."""
    first, step, count = pose_table_times(timing, height, stamp_ns)
    poses = camera_poses(spline, T_rig_cam, first + step * np.arange(count, dtype=np.int64))
    _, exposure, delay = timing_ns(timing)
    return PoseTable(first_ns=first, step_ns=step, positions=poses[:, :3, 3].copy(),
                     quaternions=rotation_quaternions(poses[:, :3, :3]),
                     row_step=delay / step, exposure_steps=exposure / step)


def table_poses(table: PoseTable, coordinate: np.ndarray) -> np.ndarray:
    """The sensor's interpolation in float64: T_world_cam (M, 4, 4) at table coordinates
    (M,): k = clip(floor(c), 0, K - 2), w = c - k, position (1 - w) p_k + w p_k+1, rotation
    the normalised (1 - w) q_k + w q_k+1 (nlerp)."""
    from scipy.spatial.transform import Rotation

    c = np.asarray(coordinate, dtype=np.float64)
    k = np.clip(np.floor(c).astype(np.int64), 0, len(table.positions) - 2)
    w = (c - k)[:, None]
    q = (1 - w) * table.quaternions[k] + w * table.quaternions[k + 1]
    out = np.zeros((len(c), 4, 4))
    out[:, :3, :3] = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    out[:, :3, 3] = (1 - w) * table.positions[k] + w * table.positions[k + 1]
    out[:, 3, 3] = 1.0
    return out


def rolling_target_truth(camera: CameraModelBase, placed: PlacedTarget, spline: object,
                         T_rig_cam: np.ndarray, t_frame_ns: int, line_delay_ns: int,
                         margin_px: float = 0.0) -> TargetTruth:
    """A target's corners seen by a rolling shutter: corner X is where it is seen at its own
    row's time, the fixed point v = project(T_cam_world(t_frame + v line_delay) X).v
    (continuous v, Kalibr's RollingShutter: the keypoint's row times the line delay; at a
    pixel centre, integer v, it is the time the sensor renders that row at), iterated from
    the global projection until it moves no corner by RS_TOLERANCE_PX. Poses at t rounded to
    the ns (0.5 ns x 1000 px/s = 5e-7 px). Validity as :func:`target_truth`'s, at each corner's
    own pose; ``T_cam_target`` is row 0's (t_frame); ``corner_times_ns`` v line_delay."""
    obj = placed.board.object_points()
    world = transform_points(placed.T_world_target, deformed_points(placed))
    n = len(obj)
    v = np.zeros(n)
    for _ in range(RS_MAX_ITERATIONS):
        t = t_frame_ns + np.round(np.nan_to_num(v, nan=0.0) * line_delay_ns).astype(np.int64)
        t_cam_world = np.linalg.inv(camera_poses(spline, T_rig_cam, t))
        points = np.einsum("nij,nj->ni", t_cam_world[:, :3, :3], world) + t_cam_world[:, :3, 3]
        uv, ok = camera.project(points)
        v_new = np.where(ok, uv[:, 1], np.nan)
        v_new = np.clip(v_new, 0.0, camera.height - 1.0)  # rows exist from 0 to H - 1
        moved = np.abs(np.nan_to_num(v_new - v, nan=0.0))
        v = v_new
        if moved.max(initial=0.0) < RS_TOLERANCE_PX:
            break
    t_cam_target0 = np.linalg.inv(camera_poses(spline, T_rig_cam, np.array([t_frame_ns]))[0]) \
        @ placed.T_world_target
    t_cam_target = t_cam_world @ placed.T_world_target
    eye = np.linalg.inv(t_cam_target)[:, :3, 3]
    facing = eye @ placed.board.face_normal() > 0.0
    valid = corners_seen(camera, points, uv, ok & facing, margin_px)
    return TargetTruth(id=placed.board.id, T_cam_target=t_cam_target0, object_points=obj,
                       corners_px=uv, corners_valid=valid,
                       corner_times_ns=np.where(valid, v * line_delay_ns, np.nan))


def motion_transform(motion: Motion) -> np.ndarray:
    """T_cam1_cam2 of a motion: rotation about its axis (Rodrigues), centre at distance*dir."""
    out = np.eye(4)
    out[:3, :3] = rotation_about(motion.rotation_axis, np.radians(motion.rotation_deg))
    out[:3, 3] = motion.distance * motion.direction
    return out


def _frame(spec: DatasetSpec, index: int, t_world_rig: np.ndarray, member: RigCamera,
           ordinal: int, stamps: tuple[int, ...] | None) -> Frame:
    """A frame of a camera with the default timing: every pixel at the pose's instant."""
    t_world_cam = t_world_rig @ member.T_rig_cam if member.name else t_world_rig
    t_cam_world = invert(t_world_cam)
    truths = tuple(target_truth(member.camera, p, t_cam_world) for p in spec.targets)
    return Frame(index=index, T_world_cam=t_world_cam, targets=truths,
                 timestamp_ns=None if stamps is None else stamps[index], camera=member.name,
                 T_world_rig=t_world_rig, camera_model=member.camera, ordinal=ordinal,
                 rig_size=len(spec.frame_cameras), lens=member.lens)


def _timed_frame(spec: DatasetSpec, index: int, member: RigCamera, ordinal: int,
                 stamps: tuple[int, ...] | None) -> Frame:
    """A frame of a camera with a time offset, an exposure or a rolling shutter (its spec was
    checked: a bspline trajectory covering its exposure). T_world_cam is the pose at t_frame
    (row 0's mid-exposure); a global shutter's truth is that pose's projection (motion blur:
    the mid-exposure pose), a rolling shutter's :func:`rolling_target_truth`."""
    assert stamps is not None
    spline = spec.views.spline  # type: ignore[union-attr]
    offset, _, delay = timing_ns(member.timing)
    t_frame = int(stamps[index]) + offset
    t_world_rig = camera_poses(spline, np.eye(4), np.array([t_frame]))[0]
    t_world_cam = t_world_rig @ member.T_rig_cam
    if member.timing.rolling:
        truths = tuple(rolling_target_truth(member.camera, p, spline, member.T_rig_cam, t_frame,
                                            delay) for p in spec.targets)
    else:
        truths = tuple(target_truth(member.camera, p, invert(t_world_cam))
                       for p in spec.targets)
    return Frame(index=index, T_world_cam=t_world_cam, targets=truths,
                 timestamp_ns=int(stamps[index]), camera=member.name, T_world_rig=t_world_rig,
                 camera_model=member.camera, ordinal=ordinal, rig_size=len(spec.frame_cameras),
                 timing=member.timing, time_ns=t_frame, lens=member.lens)


def frame_poses(spec: DatasetSpec) -> list[np.ndarray]:
    """T_world_cam of every pose of a one-camera spec, T_world_rig of a rig's (seeded, so the
    same spec gives the same poses). A rig's random views are drawn for its first camera."""
    views = spec.views
    if isinstance(views, AroundTargetViews):
        placed = next(t for t in spec.targets if t.board.id == views.target)
        rng = np.random.default_rng(spec.seed)
        cam_rig = invert(spec.frame_cameras[0].T_rig_cam)
        return [placed.T_world_target @ invert(p) @ cam_rig
                for p in random_views(spec.camera, placed, views, rng)]
    if isinstance(views, MotionViews):
        base = look_at(views.base)
        return [base] + [base @ motion_transform(m) for m in views.motions]
    if isinstance(views, TrajectoryViews):
        return list(views.poses)
    return [look_at(v) for v in views.frames]


def motion_records(spec: DatasetSpec) -> list[dict]:
    """The ``motions`` entries of dataset.json: frame pairs and their true displacement."""
    if not isinstance(spec.views, MotionViews):
        return []
    return [{"name": m.name, "first": f"{0:04d}", "second": f"{k:04d}",
             "T_cam1_cam2": motion_transform(m).tolist(),
             "translation_direction": (m.direction if m.distance > 0 else np.zeros(3)).tolist(),
             "translation_m": m.distance,
             "rotation_axis": m.rotation_axis.tolist(), "rotation_deg": m.rotation_deg,
             "convention": "camera 2 in camera 1's frame: X_cam1 = R X_cam2 + t"}
            for k, m in enumerate(spec.views.motions, start=1)]


def build_frames(spec: DatasetSpec, occlusion: bool = True) -> list[Frame]:
    """Poses and target truth of every frame; a target that no frame sees is an error.
    ``occlusion`` False leaves out :func:`hide_occluded` (verify, where a moved dataset's
    Mitsuba scene file cannot be loaded)."""
    frames = []
    stamps = spec.views.timestamps_ns if isinstance(spec.views, TrajectoryViews) else None
    poses = frame_poses(spec)
    members = spec.frame_cameras
    with LoopProgress("truth", "computing the frames' truth", len(poses) * len(members),
                      "frame") as progress:
        for index, t_world_rig in enumerate(poses):
            for ordinal, member in enumerate(members):
                if member.timing.trivial:
                    frames.append(_frame(spec, index, t_world_rig, member, ordinal, stamps))
                else:
                    frames.append(_timed_frame(spec, index, member, ordinal, stamps))
                progress.update(len(frames))
    if occlusion:
        frames = hide_occluded(spec, frames)
    for k, placed in enumerate(spec.targets):
        if not any(f.targets[k].corners_valid.any() for f in frames):
            raise SpecError(f"targets[{k}] '{placed.board.id}': no view sees any of its corners "
                            "(move the target or the views)")
    return frames


def hide_occluded(spec: DatasetSpec, frames: list[Frame]) -> list[Frame]:
    """The frames with each seen corner that another scene object hides moved from
    corners_valid to corners_hidden: one segment per corner from the camera centre (at the
    corner's time for a rolling shutter) to the corner, tested against :func:`scene_dict`
    (render/occlusion.py): Mitsuba's ray test for a furnished room, a Mitsuba scene file or
    other targets; the closed forms of spheres and a box's walls where the scene's other
    objects are only sphere lights and a box room (so verify needs no Mitsuba there). A scene
    of one target and nothing else keeps its frames."""
    if not (spec.scene.room or spec.scene.lights or spec.scene.mitsuba or len(spec.targets) > 1):
        return frames
    corners_world = [transform_points(p.T_world_target, deformed_points(p)) for p in spec.targets]
    origins, ends, rows = [], [], []
    for f, frame in enumerate(frames):
        for k, truth in enumerate(frame.targets):
            idx = np.flatnonzero(truth.corners_valid)
            centre = np.broadcast_to(frame.T_world_cam[:3, 3], (len(idx), 3))
            if truth.corner_times_ns is not None:  # rolling shutter: each corner's own pose
                member = next(m for m in spec.frame_cameras if m.name == frame.camera)
                t = frame.time_ns + np.round(truth.corner_times_ns[idx]).astype(np.int64)
                centre = camera_poses(spec.views.spline,  # type: ignore[union-attr]
                                      member.T_rig_cam, t)[:, :3, 3]
            origins.append(centre)
            ends.append(corners_world[k][idx])
            rows += [(f, k, i) for i in idx]
    if not rows:  # no corner seen in any frame: none to hide
        return frames
    origins, ends = np.concatenate(origins), np.concatenate(ends)
    room = spec.scene.room
    if spec.scene.mitsuba is None and len(spec.targets) == 1 and (room is None
                                                                 or room.style == "box"):
        # sphere lights and a box room's walls alone: their closed forms (no Mitsuba)
        blocked = blocked_by_spheres(origins, ends,
                                     np.array([lt.position for lt in spec.scene.lights]),
                                     np.array([lt.radius for lt in spec.scene.lights]))
        if room is not None:
            blocked |= blocked_by_box_walls(origins, ends, np.array(room.center),
                                            np.array(room.size))
    else:
        blocked = blocked_segments(lambda: scene_dict(spec), origins, ends)
    hidden = {(f, k): np.zeros(len(t.corners_valid), bool)
              for f, fr in enumerate(frames) for k, t in enumerate(fr.targets)}
    for (f, k, i), b in zip(rows, blocked, strict=True):
        hidden[(f, k)][i] = b
    return [dataclasses.replace(fr, targets=tuple(
        dataclasses.replace(t, corners_valid=t.corners_valid & ~hidden[(f, k)],
                            corners_hidden=hidden[(f, k)])
        for k, t in enumerate(fr.targets))) for f, fr in enumerate(frames)]


# ---------------------------------------------------------------------------------------------
# Mitsuba dictionaries
# ---------------------------------------------------------------------------------------------


def _transform(matrix: np.ndarray):
    import mitsuba as mi

    return mi.ScalarTransform4f(np.asarray(matrix, dtype=np.float64).tolist())


def _bitmap_texture(image: np.ndarray, nearest: bool) -> dict:
    import mitsuba as mi

    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image, np.float32)),
            "raw": True, "filter_type": "nearest" if nearest else "bilinear",
            "wrap_mode": "clamp"}


def room_texture(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """A seeded RGB wall pattern: coloured rectangles over smooth value noise (albedo)."""
    coarse = rng.uniform(0.25, 0.7, size=(9, 9, 3))
    idx = np.linspace(0, 8, size)
    i0 = np.floor(idx).astype(int).clip(0, 7)
    f = (idx - i0)[:, None]
    rows = coarse[i0] * (1 - f[..., None]) + coarse[i0 + 1] * f[..., None]
    img = rows[:, i0] * (1 - f[None, :, :]) + rows[:, i0 + 1] * f[None, :, :]
    for _ in range(40):
        h, w = rng.integers(8, 64, size=2)
        r, c = rng.integers(0, size - h), rng.integers(0, size - w)
        img[r:r + h, c:c + w] = rng.uniform(0.05, 0.9, size=3)
    return img.astype(np.float32)


def _wall(center: np.ndarray, u_axis: np.ndarray, v_axis: np.ndarray, half_u: float,
          half_v: float, texture: np.ndarray) -> dict:
    normal = np.cross(u_axis, v_axis)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = u_axis * half_u, v_axis * half_v, normal, center
    return {"type": "rectangle", "to_world": _transform(m),
            "bsdf": {"type": "diffuse", "reflectance": _bitmap_texture(texture, nearest=False)}}


def room_shapes(room: Room) -> dict[str, dict]:
    """Six inward-facing textured walls of an axis-aligned box."""
    rng = np.random.default_rng(room.texture_seed)
    c = np.asarray(room.center, dtype=float)
    hx, hy, hz = (s / 2 for s in room.size)
    ex, ey, ez = np.eye(3)
    # (centre offset, u axis, v axis, half extents) with u x v pointing into the room
    faces = {
        "wall_px": (c + hx * ex, ez, ey, hz, hy),
        "wall_nx": (c - hx * ex, ey, ez, hy, hz),
        "wall_py": (c + hy * ey, ex, ez, hx, hz),
        "wall_ny": (c - hy * ey, ez, ex, hz, hx),
        "wall_pz": (c + hz * ez, ey, ex, hy, hx),
        "wall_nz": (c - hz * ez, ex, ey, hx, hy),
    }
    shapes = {}
    for name, (centre, u, v, hu, hv) in faces.items():
        if np.dot(np.cross(u, v), c - centre) <= 0:
            u = -u
        shapes[name] = _wall(centre, u, v, hu, hv, room_texture(rng))
    return shapes


def target_shape(placed: PlacedTarget) -> dict:
    """A target's printed sheet as a textured one-sided rectangle (nearest filtering: every
    edge of the pattern on a texel boundary, so exact)."""
    to_world = placed.T_world_target @ placed.board.local_to_target()
    bsdf = {"type": "diffuse",
            "reflectance": _bitmap_texture(placed.board.texture(), nearest=True)}
    if placed.deformation is not None and placed.deformation.active:  # a mesh, same texture
        return mesh_shape(placed, bsdf)
    return {"type": "rectangle", "to_world": _transform(to_world), "bsdf": bsdf}


def scene_dict(spec: DatasetSpec, integrator: dict | None = None) -> dict:
    """The spec's scene (no sensor): a Mitsuba scene file's shapes and emitters
    (render/mitsuba_file.py), environment, lights, room walls and targets."""
    scene: dict = {"type": "scene",
                   "integrator": integrator or {"type": "path", "max_depth": spec.render.max_depth}}
    if spec.scene.mitsuba is not None:
        scene.update(scene_file_objects(spec))
    if spec.scene.environment > 0:
        scene["environment"] = {"type": "constant",
                                "radiance": {"type": "rgb", "value": spec.scene.environment}}
    for k, light in enumerate(spec.scene.lights):
        scene[f"light_{k}"] = {
            "type": "sphere", "center": list(light.position), "radius": light.radius,
            "emitter": {"type": "area", "radiance": {"type": "rgb", "value": light.radiance}}}
    if spec.scene.room is not None and spec.scene.room.style == "furnished":
        scene.update(furnished_room(spec.scene.room, spec.targets, spec.scene.environment))
        weight_emitters(scene, np.mean([p.T_world_target[:3, 3] for p in spec.targets], axis=0),
                        spec.scene.room)
    elif spec.scene.room is not None:
        scene.update(room_shapes(spec.scene.room))
    for placed in spec.targets:
        scene[f"target_{placed.board.id}"] = target_shape(placed)
    return scene


def film_dict(camera: CameraModelBase, pixel_format: str = "rgb") -> dict:
    return {"type": "hdrfilm", "width": camera.width, "height": camera.height,
            "rfilter": {"type": "box"}, "pixel_format": pixel_format}


def omnidir_sensor_dict(camera: CameraModelBase, T_world_cam: np.ndarray,
                        sampler: dict, exposure: bool = False, lens: Lens | None = None
                        ) -> dict:
    """The ``omnidir`` plugin for a camera of any registry model at T_world_cam (OpenCV
    frame): ``render.sensor.plugin_properties`` (model and parameters) with film, pose and
    sampler; ``exposure``: shutter_open 0 and shutter_close 1, so the integrator draws each
    sample's time uniformly in [0, 1) (the pose table's exposure coordinate); ``lens``: the
    camera's render.lens.Lens (None or the default: no lens entries)."""
    from omnisynth.render.sensor import plugin_properties

    d = plugin_properties(camera, lens)
    d.update({"to_world": _transform(mitsuba_to_world(T_world_cam)),
              "film": film_dict(camera), "sampler": sampler})
    if exposure:
        d.update({"shutter_open": 0.0, "shutter_close": 1.0})
    return d


def frame_pose_table(spec: DatasetSpec, frame: Frame) -> PoseTable | None:
    """The frame's pose table; None for a global shutter without exposure (a time offset
    alone moves the frame's one pose, T_world_cam at t_frame: the sensor's to_world)."""
    if (not frame.timing.rolling and frame.timing.exposure == 0) or frame.timestamp_ns is None:
        return None
    member = next(m for m in spec.frame_cameras if m.name == frame.camera)
    return pose_table(spec.views.spline, member.T_rig_cam,  # type: ignore[union-attr]
                      frame.timing, member.camera.height, frame.timestamp_ns)


def centre_sampler() -> dict:
    """One sample exactly at each pixel's centre (stratified, 1 spp, no jitter)."""
    return {"type": "stratified", "sample_count": 1, "jitter": False}
