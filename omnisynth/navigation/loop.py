"""The navigation step (see :mod:`omnisynth.navigation`): homography to the next key image,
the paper's control law, the unicycle, the switching rule."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from omnisynth.core.geometry import invert, transform_points
from omnisynth.navigation.robot import RobotPose, camera_pose, relative_errors, step_unicycle
from omnisynth.navigation.spec import NavigationSpec
from omnisynth.navigation.trackers import Corners, SimulatedTracker, Tracker
from omnisynth.render.cameras import UnifiedCamera
from omnisynth.validate.motion.homography import MotionEstimate, estimate_motion


def poster_planes(spec: NavigationSpec, t_world_key: np.ndarray
                  ) -> dict[str, tuple[np.ndarray, float]]:
    """Each poster's plane in a key camera's frame, known from the learning step: the unit
    normal n (pointing from the camera into the plane) and the distance d (metres)."""
    t_key_world = invert(t_world_key)
    planes = {}
    for placed in spec.dataset.targets:
        normal_world = placed.T_world_target[:3, 2]  # the target's z looks into its plane
        n = t_key_world[:3, :3] @ normal_world
        d = float(n @ transform_points(t_key_world, placed.T_world_target[None, :3, 3])[0])
        planes[placed.board.id] = (n, d)
    return planes


def _dominant_plane(common: list[tuple[str, int]], planes: dict[str, tuple[np.ndarray, float]]
                    ) -> tuple[list[tuple[str, int]], np.ndarray, float]:
    """The matched corners on the plane that holds most of them (posters on one wall or the
    floor share a plane), with that plane's normal and distance."""
    groups: dict[tuple, list[tuple[str, int]]] = {}
    for corner in common:
        n, d = planes[corner[0]]
        groups.setdefault((*np.round(n, 6), round(d, 6)), []).append(corner)
    key = max(groups, key=lambda k: len(groups[k]))
    n, d = planes[groups[key][0][0]]
    return groups[key], n, d


@dataclass
class StepRecord:
    t: float
    key: int
    pose: RobotPose
    true_y: float
    true_theta: float
    est_y: float
    est_theta: float
    est_longitudinal: float
    omega: float
    points: int
    pure_rotation: bool


@dataclass
class NavigationResult:
    steps: list[StepRecord] = field(default_factory=list)
    key_errors: list[dict[str, float]] = field(default_factory=list)
    status: str = "running"
    message: str = ""
    frames: list[np.ndarray] = field(default_factory=list)  # views for the video


def start_pose(spec: NavigationSpec) -> RobotPose:
    """The robot's start: the first key pose moved ``offset_lateral`` metres to its right and
    turned by ``offset_heading_deg``."""
    first = spec.key_poses()[0]
    return RobotPose(first.x + spec.offset_lateral * math.cos(first.phi),
                     first.z - spec.offset_lateral * math.sin(first.phi),
                     first.phi + math.radians(spec.offset_heading_deg))


def relative_to_key(spec: NavigationSpec, calibration: UnifiedCamera, key: Corners,
                    planes: dict[str, tuple[np.ndarray, float]], current: Corners
                    ) -> tuple[float, float, float, np.ndarray, MotionEstimate] | str:
    """The current camera relative to the key image (steps 2-4 of the module docstring):
    (lateral y in metres, heading theta in radians, longitudinal position in metres, the
    current view's matched pixels, the motion estimate), or why it cannot be had."""
    common = sorted(set(current) & set(key))
    if common:
        common, plane_normal, plane_distance = _dominant_plane(common, planes)
    if len(common) < spec.min_points:
        return (f"only {len(common)} of its corners matched (navigation.min_points = "
                f"{spec.min_points}); stopped, trajectory kept")
    uv_key = np.array([key[c] for c in common])
    uv_cur = np.array([current[c] for c in common])
    x_key, ok_key = calibration.unproject(uv_key)
    x_cur, ok_cur = calibration.unproject(uv_cur)
    ok = ok_key & ok_cur
    if ok.sum() < spec.min_points:
        return f"the calibration lifts only {int(ok.sum())} matched corners"
    est = estimate_motion(x_key[ok], x_cur[ok], normal_prior=plane_normal)
    centre = est.centre_over_distance * plane_distance  # d from the learning step
    est_theta = math.atan2(est.rotation[0, 2], est.rotation[2, 2])
    return float(centre[0]), est_theta, float(centre[2]), uv_cur[ok], est


def navigate(spec: NavigationSpec, calibration: UnifiedCamera,
             render_view: Callable[[np.ndarray], np.ndarray] | None = None,
             progress: Callable[[StepRecord], None] | None = None,
             video_every: int = 5, tracker: Tracker | None = None,
             key_images: list[np.ndarray] | None = None) -> NavigationResult:
    """Run the navigation step (see the module docstring); returns the whole record.

    ``tracker``: where the corners come from (default: :class:`SimulatedTracker`);
    ``key_images``: the memory's key images (gray), handed to the tracker for the key
    images' corners (a :class:`DetectingTracker` detects in them).
    """
    rng = np.random.default_rng(spec.dataset.seed)
    tracker = tracker or SimulatedTracker(spec, rng)
    keys = spec.key_poses()
    if key_images is not None:
        key_points = [tracker.corners(camera_pose(k, spec.camera_height), gray=g)
                      for k, g in zip(keys, key_images, strict=True)]
    else:
        key_points = [tracker.corners(camera_pose(k, spec.camera_height)) for k in keys]
    key_planes = [poster_planes(spec, camera_pose(k, spec.camera_height)) for k in keys]
    pose = start_pose(spec)
    result = NavigationResult()
    target, t = 1, 0.0
    travel = (spec.keys - 1) * spec.key_spacing + abs(spec.offset_lateral) + 1.0
    max_steps = int(math.ceil(3.0 * travel / (spec.speed * spec.dt)))
    v = spec.speed
    for step in range(max_steps):
        t_world_cam = camera_pose(pose, spec.camera_height)
        found = relative_to_key(spec, calibration, key_points[target], key_planes[target],
                                tracker.corners(t_world_cam))
        if isinstance(found, str):
            result.status = "lost"
            result.message = f"key image {target + 1} lost at t = {t:.1f} s: {found}"
            break
        est_y, est_theta, est_long, uv_cur, est = found
        true_y, true_theta, _ = relative_errors(pose, keys[target])
        c3 = v * math.cos(est_theta) ** 3
        omega = -c3 * spec.kp * est_y - abs(c3) * spec.kd * math.tan(est_theta)
        record = StepRecord(t, target, pose, true_y, true_theta, est_y, est_theta, est_long,
                            omega, len(uv_cur), est.pure_rotation)
        result.steps.append(record)
        if render_view is not None and step % video_every == 0:
            result.frames.append(_draw(render_view(t_world_cam), uv_cur, calibration.width,
                                       f"t={t:4.1f}s key {target + 1} y={est_y:+.3f}m"))
        if progress:
            progress(record)
        if est_long >= -0.5 * v * spec.dt:
            result.key_errors.append({"key": target + 1, "t": t, "y_m": true_y,
                                      "theta_deg": math.degrees(true_theta),
                                      "est_y_m": est_y, "est_theta_deg": math.degrees(est_theta)})
            target += 1
            if target == spec.keys:
                result.status = "arrived"
                result.message = f"reached the last key image ({spec.keys}) at t = {t:.1f} s"
                break
            continue  # re-plan towards the new key without moving
        pose = step_unicycle(pose, v, omega, spec.dt)
        t += spec.dt
    else:
        result.status = "timeout"
        result.message = f"stopped after {max_steps} steps without reaching the last key image"
    return result


def _draw(image: np.ndarray, uv: np.ndarray, full_width: int, label: str) -> np.ndarray:
    import cv2

    img = np.ascontiguousarray(image)
    scale = img.shape[1] / full_width
    for u, v in uv:
        cv2.circle(img, (int(round((u + 0.5) * scale - 0.5)), int(round((v + 0.5) * scale - 0.5))),
                   2, (255, 40, 40), -1)
    cv2.putText(img, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1)
    return img


