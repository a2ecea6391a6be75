"""Spec -> Mitsuba scene dictionaries, frame poses and per-frame target ground truth.

Mitsuba is imported only inside the functions that build Mitsuba objects, so the ground-truth
side of this module works without it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from omnisynth.core.geometry import invert, rotation_about, transform_points, unit
from omnisynth.render.cameras import CameraModelBase
from omnisynth.render.mitsuba_file import scene_file_objects
from omnisynth.render.poses import look_at, mitsuba_to_world, random_views
from omnisynth.render.spec_fields import LoopProgress, SpecError
from omnisynth.render.spec_types import (
    AroundTargetViews,
    DatasetSpec,
    Motion,
    MotionViews,
    PlacedTarget,
    Room,
    TrajectoryViews,
)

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
    points = transform_points(t_cam_target, obj)
    uv, valid = camera.project(points)
    facing = invert(t_cam_target)[:3, 3] @ placed.board.face_normal() > 0.0  # printed side
    valid = valid & camera.in_image(uv, margin_px) & facing
    rays, lifted = camera.unproject(np.where(valid[:, None], uv, 0.0))
    with np.errstate(invalid="ignore"):
        agree = np.einsum("ij,ij->i", rays, unit(points)) >= np.cos(LIFT_AGREEMENT_RAD)
    valid = valid & lifted & agree
    return TargetTruth(id=placed.board.id, T_cam_target=t_cam_target, object_points=obj,
                       corners_px=uv, corners_valid=valid)


def motion_transform(motion: Motion) -> np.ndarray:
    """T_cam1_cam2 of a motion: rotation about its axis (Rodrigues), centre at distance*dir."""
    out = np.eye(4)
    out[:3, :3] = rotation_about(motion.rotation_axis, np.radians(motion.rotation_deg))
    out[:3, 3] = motion.distance * motion.direction
    return out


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


def build_frames(spec: DatasetSpec) -> list[Frame]:
    """Poses and target truth of every frame; a target that no frame sees is an error."""
    frames = []
    stamps = spec.views.timestamps_ns if isinstance(spec.views, TrajectoryViews) else None
    poses = frame_poses(spec)
    members = spec.frame_cameras
    with LoopProgress("truth", "computing the frames' truth", len(poses) * len(members),
                      "frame") as progress:
        for index, t_world_rig in enumerate(poses):
            for ordinal, member in enumerate(members):
                t_world_cam = t_world_rig @ member.T_rig_cam if member.name else t_world_rig
                t_cam_world = invert(t_world_cam)
                truths = tuple(target_truth(member.camera, p, t_cam_world)
                               for p in spec.targets)
                frames.append(Frame(index=index, T_world_cam=t_world_cam, targets=truths,
                                    timestamp_ns=None if stamps is None else stamps[index],
                                    camera=member.name, T_world_rig=t_world_rig,
                                    camera_model=member.camera, ordinal=ordinal,
                                    rig_size=len(members)))
                progress.update(len(frames))
    for k, placed in enumerate(spec.targets):
        if not any(f.targets[k].corners_valid.any() for f in frames):
            raise SpecError(f"targets[{k}] '{placed.board.id}': no view sees any of its corners "
                            "(move the target or the views)")
    return frames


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
    return {"type": "rectangle", "to_world": _transform(to_world),
            "bsdf": {"type": "diffuse",
                     "reflectance": _bitmap_texture(placed.board.texture(), nearest=True)}}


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
    if spec.scene.room is not None:
        scene.update(room_shapes(spec.scene.room))
    for placed in spec.targets:
        scene[f"target_{placed.board.id}"] = target_shape(placed)
    return scene


def film_dict(camera: CameraModelBase, pixel_format: str = "rgb") -> dict:
    return {"type": "hdrfilm", "width": camera.width, "height": camera.height,
            "rfilter": {"type": "box"}, "pixel_format": pixel_format}


def omnidir_sensor_dict(camera: CameraModelBase, T_world_cam: np.ndarray,
                        sampler: dict) -> dict:
    """The ``omnidir`` plugin for a camera of any registry model at T_world_cam (OpenCV
    frame): ``render.sensor.plugin_properties`` (model and parameters) with film, pose and
    sampler."""
    from omnisynth.render.sensor import plugin_properties

    d = plugin_properties(camera)
    d.update({"to_world": _transform(mitsuba_to_world(T_world_cam)),
              "film": film_dict(camera), "sampler": sampler})
    return d


def centre_sampler() -> dict:
    """One sample exactly at each pixel's centre (stratified, 1 spp, no jitter)."""
    return {"type": "stratified", "sample_count": 1, "jitter": False}
