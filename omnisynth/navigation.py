"""Teach and repeat along a visual route (Courbon et al. 2007, Section V), in simulation.

Learning: the teach path (render.route segments) is driven and a view rendered every
``teach_step`` metres; a key image is kept every ``key_spacing`` metres of it (the rule). The
views are written as an omnisynth dataset (``memory/``, with their poses and the posters'
corners); dataset.json's ``key_images`` lists the frames kept as key images.

Navigation: the robot starts off the route (a lateral offset and a heading error from the first
key image) and drives at constant speed V towards key image 2, 3, ... At every control step:

1. the current fisheye view is rendered (at ``step_resolution``; it is kept for the video);
2. the posters' corners in the current view are matched to those of the key image by poster
   and corner index (the tracker: analytic corners of the current pose plus Gaussian noise of
   ``point_noise_px``, the same model for the key image's corners, see the note below);
3. both sets are lifted to the sphere with the calibration (the truth or a file), the corners
   on the plane holding most of them are kept (posters on the floor, or on one wall), and the
   homography between them is estimated and decomposed (validate.motion); that plane's normal
   and distance from the key camera are known from the learning step (:func:`poster_planes`),
   so the decomposition's t / d gives the current camera's centre c in the key frame;
4. lateral error y = c_x (positive to the right of the key's line), angular error
   theta = heading of the current camera relative to the key's, from R;
5. control law (the paper's): omega = -V cos^3(theta) Kp y - |V cos^3(theta)| Kd tan(theta);
   the unicycle moves exactly (render.route.step_unicycle) for dt seconds.

Switching rule: the next key image is taken when the estimated longitudinal position of the
robot in the current key's frame reaches -V dt / 2 (the key is reached within half a step).
The true y and theta at that moment are the per-key errors.

If fewer than ``min_points`` corners of the key image are matched, the run stops with a clear
message and keeps the trajectory so far; it never continues on a wrong estimate.

Note on the tracker: by default the corners are the exact projections of the posters' known
corners plus noise (:class:`Tracker`), not OpenCV detections: seen by a level camera 0.4 m above
the floor, a poster 1-2 m ahead is squeezed to a few pixels vertically, and OpenCV finds only
the nearest one, so a key image and the views approaching it share no detected poster.
:class:`DetectingTracker` (``--tracker detected``) runs the detector on every rendered full-size
view; ``scenes/navigation_wall.toml`` (posters on a side wall, the lens on a 1280x960 sensor)
is the scene it follows. With the floor posters it stops at once with "key image 2 lost". The
images are always rendered, for the record and the video.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from render.camera import UnifiedCamera
from render.poses import invert, transform_points
from render.route import (
    RobotPose,
    Segment,
    camera_pose,
    path_length,
    path_pose,
    relative_errors,
    step_unicycle,
)
from render.spec import (
    DatasetSpec,
    ListedViews,
    LookAt,
    SpecError,
    integer_field,
    number_field,
    parse_spec,
    take_table,
    vector_field,
)
from validate.motion import estimate_motion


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


@dataclass(frozen=True)
class NavigationSpec:
    dataset: DatasetSpec  # the scene, camera and posters; views = the key images
    camera_height: float
    start: RobotPose
    segments: tuple[Segment, ...]
    key_spacing: float
    keys: int
    teach_step: float  # metres between rendered views of the teach path
    offset_lateral: float
    offset_heading_deg: float
    speed: float
    dt: float
    kp: float
    kd: float
    point_noise_px: float
    min_points: int
    step_resolution: tuple[int, int]
    step_spp: int

    def key_poses(self) -> list[RobotPose]:
        """Key image k at arc length k * key_spacing of the teach path (the learning rule)."""
        return [path_pose(self.start, list(self.segments), k * self.key_spacing)
                for k in range(self.keys)]

    def teach_arc_lengths(self) -> list[float]:
        """Where the teach drive renders a view: every teach_step metres, and at every key."""
        end = (self.keys - 1) * self.key_spacing
        steps = np.arange(0.0, end + 1e-9, self.teach_step).tolist()
        keys = [k * self.key_spacing for k in range(self.keys)]
        return sorted({round(s, 9) for s in steps + keys})

    def key_frame_ids(self) -> list[str]:
        arcs = self.teach_arc_lengths()
        return [f"{arcs.index(round(k * self.key_spacing, 9)):04d}" for k in range(self.keys)]


def load_navigation_spec(path: str | Path, keys: int | None = None) -> NavigationSpec:
    try:
        data = tomllib.loads(Path(path).read_text())
    except OSError as err:
        raise SpecError(f"spec {path}: cannot read ({err.strerror})") from None
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"spec {path}: not valid TOML ({err})") from None
    data = dict(data)
    robot = take_table(data.pop("robot", None), "robot", {"camera_height": ...})
    route = take_table(data.pop("route", None), "route", {
        "start": [0, 0, 0], "segments": ..., "key_spacing": ..., "keys": ..., "teach_step": 0.25})
    nav = take_table(data.pop("navigation", None), "navigation", {
        "start_offset": [0.3, 15.0], "speed": 0.1, "dt": 0.2, "kp": 36.0, "kd": 12.0,
        "point_noise_px": 0.2, "min_points": 12, "step_resolution": [320, 240],
        "step_spp": 4})
    height = number_field(robot["camera_height"], "robot.camera_height", 0.0, 10.0, lo_open=True)
    sx, sz, sphi = vector_field(route["start"], "route.start", 3)
    if not isinstance(route["segments"], list) or not route["segments"]:
        raise SpecError("route.segments: must be a non-empty list of [length m, turn deg]")
    segments = []
    for k, seg in enumerate(route["segments"]):
        length, turn = vector_field(seg, f"route.segments[{k}]", 2)
        if length <= 0:
            raise SpecError(f"route.segments[{k}]: length must be > 0 metres, got {length}")
        segments.append(Segment(float(length), float(turn)))
    spacing = number_field(route["key_spacing"], "route.key_spacing", 0.0, 100.0, lo_open=True)
    n_keys = integer_field(keys if keys is not None else route["keys"], "route.keys", 2, 1000)
    if (n_keys - 1) * spacing > path_length(segments) + 1e-9:
        raise SpecError(f"route.keys: {n_keys} key images {spacing} m apart need "
                        f"{(n_keys - 1) * spacing:g} m of path; the segments give "
                        f"{path_length(segments):g} m")
    lateral, heading = vector_field(nav["start_offset"], "navigation.start_offset", 2)
    w, h = (integer_field(v, "navigation.step_resolution", 8, 8192) for v in nav["step_resolution"])
    start = RobotPose(float(sx), float(sz), math.radians(sphi))
    spec = NavigationSpec(
        dataset=parse_spec({**data, "views": {"mode": "list", "frames": [
            {"origin": [0, -1, 0], "target": [0, -1, 1], "up": [0, -1, 0]}]}}),
        camera_height=height, start=start, segments=tuple(segments), key_spacing=spacing,
        keys=n_keys,
        teach_step=number_field(route["teach_step"], "route.teach_step", 0.0, 100.0,
                                lo_open=True),
        offset_lateral=float(lateral), offset_heading_deg=float(heading),
        speed=number_field(nav["speed"], "navigation.speed", 0.0, 10.0, lo_open=True),
        dt=number_field(nav["dt"], "navigation.dt", 0.0, 10.0, lo_open=True),
        kp=number_field(nav["kp"], "navigation.kp", 0.0),
        kd=number_field(nav["kd"], "navigation.kd", 0.0),
        point_noise_px=number_field(nav["point_noise_px"], "navigation.point_noise_px", 0.0),
        min_points=integer_field(nav["min_points"], "navigation.min_points", 8),
        step_resolution=(w, h), step_spp=integer_field(nav["step_spp"], "navigation.step_spp", 1))
    views = ListedViews(frames=tuple(
        _look_at_of(camera_pose(path_pose(start, segments, s), height))
        for s in spec.teach_arc_lengths()))
    return dataclasses.replace(spec, dataset=dataclasses.replace(spec.dataset, views=views))


def _look_at_of(t_world_cam: np.ndarray) -> LookAt:
    origin = t_world_cam[:3, 3]
    return LookAt(origin=origin, target=origin + t_world_cam[:3, 2], up=-t_world_cam[:3, 1])


# ---------------------------------------------------------------------------------------------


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


class Tracker:
    """Corners of the posters as a tracker gives them: exact projections plus noise."""

    def __init__(self, spec: NavigationSpec, rng: np.random.Generator):
        self.camera = spec.dataset.camera
        self.targets = spec.dataset.targets
        self.noise = spec.point_noise_px
        self.rng = rng

    def corners(self, t_world_cam: np.ndarray, gray: np.ndarray | None = None
                ) -> dict[tuple[str, int], np.ndarray]:
        t_cam_world = invert(t_world_cam)
        out = {}
        for placed in self.targets:
            t_cam_target = t_cam_world @ placed.T_world_target
            obj = placed.board.object_points()
            uv, valid = self.camera.project(transform_points(t_cam_target, obj))
            valid &= self.camera.in_image(uv, margin=2.0) & (invert(t_cam_target)[2, 3] < 0)
            noisy = uv + self.rng.normal(0.0, self.noise, uv.shape)
            out.update({(placed.board.id, k): noisy[k] for k in np.flatnonzero(valid)})
        return out


class DetectingTracker:
    """Corners found by OpenCV in rendered views (validate.detect, classic detector with our
    rectified refinement), one poster at a time in a window around where it projects; the
    grid's order is resolved against that projection, as everywhere in omnisynth. A poster whose
    squares are not all inside the image, or span fewer than ``min_size_px``, is not tried."""

    def __init__(self, spec: NavigationSpec, render_gray: Callable[[np.ndarray], np.ndarray],
                 min_size_px: float = 40.0, margin_px: int = 6):
        self.camera = spec.dataset.camera
        self.targets = spec.dataset.targets
        self.render_gray = render_gray
        self.min_size = min_size_px
        self.margin = margin_px

    def corners(self, t_world_cam: np.ndarray, gray: np.ndarray | None = None
                ) -> dict[tuple[str, int], np.ndarray]:
        from render.poses import checker_outline
        from validate.detect import find_corners, order_against_truth

        gray = self.render_gray(t_world_cam) if gray is None else gray
        t_cam_world = invert(t_world_cam)
        out = {}
        for placed in self.targets:
            board = placed.board
            t_cam_target = t_cam_world @ placed.T_world_target
            if invert(t_cam_target)[2, 3] >= 0:
                continue
            outline, ok = self.camera.project(transform_points(t_cam_target,
                                                               checker_outline(board)))
            if not (ok.all() and self.camera.in_image(outline, 3.0).all()):
                continue
            lo, hi = outline.min(axis=0), outline.max(axis=0)
            if min(hi - lo) < 0.25 * self.min_size or max(hi - lo) < self.min_size:
                continue
            x0, y0 = (int(max(v - self.margin, 0)) for v in lo)
            x1 = int(min(hi[0] + self.margin, gray.shape[1] - 1))
            y1 = int(min(hi[1] + self.margin, gray.shape[0] - 1))
            cols, rows = board.inner_corners
            found = find_corners(np.ascontiguousarray(gray[y0:y1 + 1, x0:x1 + 1]), cols, rows,
                                 "classic", drop_inconsistent=True)
            if found is None:
                continue
            predicted, _ = self.camera.project(transform_points(t_cam_target,
                                                                board.object_points()))
            ordered = order_against_truth(found + np.array([x0, y0]), predicted, cols, rows)
            out.update({(board.id, k): ordered[k] for k in range(len(ordered))
                        if np.isfinite(ordered[k]).all()})
        return out


def navigate(spec: NavigationSpec, calibration: UnifiedCamera,
             render_view: Callable[[np.ndarray], np.ndarray] | None = None,
             progress: Callable[[StepRecord], None] | None = None,
             video_every: int = 5, tracker: Tracker | DetectingTracker | None = None,
             key_images: list[np.ndarray] | None = None) -> NavigationResult:
    """Run the navigation step (see the module docstring); returns the whole record.

    ``tracker``: where the corners come from (default: :class:`Tracker`, simulated);
    ``key_images``: the memory's key images (gray), for a :class:`DetectingTracker`.
    """
    rng = np.random.default_rng(spec.dataset.seed)
    tracker = tracker or Tracker(spec, rng)
    keys = spec.key_poses()
    if key_images is not None and isinstance(tracker, DetectingTracker):
        key_points = [tracker.corners(camera_pose(k, spec.camera_height), gray=g)
                      for k, g in zip(keys, key_images, strict=True)]
    else:
        key_points = [tracker.corners(camera_pose(k, spec.camera_height)) for k in keys]
    key_planes = [poster_planes(spec, camera_pose(k, spec.camera_height)) for k in keys]
    first = keys[0]
    phi = first.phi + math.radians(spec.offset_heading_deg)
    pose = RobotPose(first.x + spec.offset_lateral * math.cos(first.phi),
                     first.z - spec.offset_lateral * math.sin(first.phi), phi)
    result = NavigationResult()
    target, t = 1, 0.0
    travel = (spec.keys - 1) * spec.key_spacing + abs(spec.offset_lateral) + 1.0
    max_steps = int(math.ceil(3.0 * travel / (spec.speed * spec.dt)))
    v = spec.speed
    for step in range(max_steps):
        t_world_cam = camera_pose(pose, spec.camera_height)
        current = tracker.corners(t_world_cam)
        common = sorted(set(current) & set(key_points[target]))
        if common:
            common, plane_normal, plane_distance = _dominant_plane(common, key_planes[target])
        if len(common) < spec.min_points:
            result.status = "lost"
            result.message = (f"key image {target + 1} lost at t = {t:.1f} s: only {len(common)} "
                              f"of its corners matched (navigation.min_points = "
                              f"{spec.min_points}); stopped, trajectory kept")
            break
        uv_key = np.array([key_points[target][c] for c in common])
        uv_cur = np.array([current[c] for c in common])
        x_key, ok_key = calibration.lift(uv_key)
        x_cur, ok_cur = calibration.lift(uv_cur)
        ok = ok_key & ok_cur
        if ok.sum() < spec.min_points:
            result.status = "lost"
            result.message = (f"key image {target + 1} lost at t = {t:.1f} s: the calibration "
                              f"lifts only {int(ok.sum())} matched corners")
            break
        est = estimate_motion(x_key[ok], x_cur[ok], normal_prior=plane_normal)
        centre = est.centre_over_distance * plane_distance  # d from the learning step
        est_y, est_long = float(centre[0]), float(centre[2])
        est_theta = math.atan2(est.rotation[0, 2], est.rotation[2, 2])
        true_y, true_theta, _ = relative_errors(pose, keys[target])
        c3 = v * math.cos(est_theta) ** 3
        omega = -c3 * spec.kp * est_y - abs(c3) * spec.kd * math.tan(est_theta)
        record = StepRecord(t, target, pose, true_y, true_theta, est_y, est_theta, est_long,
                            omega, int(ok.sum()), est.pure_rotation)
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


def summary(spec: NavigationSpec, result: NavigationResult, calibration_source: str
            ) -> dict[str, Any]:
    steps = result.steps
    dy = np.array([s.est_y - s.true_y for s in steps])
    dth = np.degrees([s.est_theta - s.true_theta for s in steps])
    after_first = result.key_errors
    return {
        "status": result.status, "message": result.message, "calibration": calibration_source,
        "keys": spec.keys, "key_spacing_m": spec.key_spacing, "speed_m_s": spec.speed,
        "dt_s": spec.dt, "kp": spec.kp, "kd": spec.kd, "steps": len(steps),
        "duration_s": steps[-1].t if steps else 0.0,
        "rms_y_error_m": float(np.sqrt(np.mean(dy**2))) if steps else None,
        "rms_theta_error_deg": float(np.sqrt(np.mean(dth**2))) if steps else None,
        "key_errors": after_first,
        "max_abs_y_at_keys_m": max((abs(k["y_m"]) for k in after_first), default=None),
        "max_abs_theta_at_keys_deg": max((abs(k["theta_deg"]) for k in after_first),
                                         default=None),
        "trajectory": [{"t": s.t, "x": s.pose.x, "z": s.pose.z, "phi_deg": math.degrees(
            s.pose.phi), "key": s.key + 1, "true_y": s.true_y, "true_theta_deg": math.degrees(
            s.true_theta), "est_y": s.est_y, "est_theta_deg": math.degrees(s.est_theta),
            "omega": s.omega, "points": s.points, "pure_rotation": s.pure_rotation}
            for s in steps],
    }


def write_outputs(out: Path, spec: NavigationSpec, result: NavigationResult,
                  report: dict[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    (out / "navigation.json").write_text(json.dumps(report, indent=1) + "\n")
    steps = result.steps
    t = [s.t for s in steps]
    teach = [path_pose(spec.start, list(spec.segments), s)
             for s in np.linspace(0, path_length(list(spec.segments)), 200)]
    keys = spec.key_poses()
    written = []

    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot([p.x for p in teach], [p.z for p in teach], "k--", label="teach path")
    ax.plot([s.pose.x for s in steps], [s.pose.z for s in steps], "b-", label="robot")
    ax.scatter([k.x for k in keys], [k.z for k in keys], c="r", zorder=3, label="key images")
    for n, k in enumerate(keys, start=1):
        ax.annotate(str(n), (k.x, k.z), textcoords="offset points", xytext=(6, -4))
    for placed in spec.dataset.targets:
        outline = transform_points(placed.T_world_target, placed.board.outline())
        ax.fill(outline[:, 0], outline[:, 2], color="0.8", zorder=0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    ax.set_title("trajectory (top view; posters in grey)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "trajectory.png", dpi=110)
    plt.close(fig)
    written.append("trajectory.png")

    fig, axes = plt.subplots(3, 1, figsize=(7, 8), sharex=True)
    axes[0].plot(t, [s.true_y for s in steps], "k", label="true y")
    axes[0].plot(t, [s.est_y for s in steps], "r--", label="estimated y")
    axes[0].set_ylabel("lateral error y (m)")
    axes[1].plot(t, np.degrees([s.true_theta for s in steps]), "k", label="true theta")
    axes[1].plot(t, np.degrees([s.est_theta for s in steps]), "r--", label="estimated theta")
    axes[1].set_ylabel("angular error theta (deg)")
    axes[2].plot(t, [s.omega for s in steps], "b")
    axes[2].set_ylabel("omega (rad/s)")
    axes[2].set_xlabel("time (s)")
    for k in result.key_errors:
        for ax in axes:
            ax.axvline(k["t"], color="0.6", lw=0.8, ls=":")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[1].legend(fontsize=8)
    axes[0].set_title("errors w.r.t. the current key image (dotted: key image reached)")
    fig.tight_layout()
    fig.savefig(out / "errors.png", dpi=110)
    plt.close(fig)
    written.append("errors.png")

    if result.frames:
        from PIL import Image

        images = [Image.fromarray(f) for f in result.frames]
        images[0].save(out / "views.gif", save_all=True, append_images=images[1:], duration=150,
                       loop=0)
        written.append("views.gif")

    lines = [f"# Navigation along a visual route: {report['status']}", "", report["message"], "",
             f"Calibration: {report['calibration']}. {spec.keys} key images every "
             f"{spec.key_spacing} m; V = {spec.speed} m/s, dt = {spec.dt} s, Kp = {spec.kp}, "
             f"Kd = {spec.kd}; start {spec.offset_lateral} m lateral, "
             f"{spec.offset_heading_deg} deg heading off the first key image.", "",
             "| key image | t (s) | true y (m) | true theta (deg) | est. y (m) | "
             "est. theta (deg) |", "|---|---|---|---|---|---|"]
    for k in result.key_errors:
        lines.append(f"| {k['key']} | {k['t']:.1f} | {k['y_m']:+.4f} | {k['theta_deg']:+.3f} | "
                     f"{k['est_y_m']:+.4f} | {k['est_theta_deg']:+.3f} |")
    if report["rms_y_error_m"] is not None:
        lines += ["", f"Estimated against true over {report['steps']} steps: RMS y difference "
                  f"{report['rms_y_error_m']:.4f} m, RMS theta difference "
                  f"{report['rms_theta_error_deg']:.3f} deg."]
    lines += ["", "Plots: " + ", ".join(f"`{w}`" for w in written), ""]
    (out / "navigation.md").write_text("\n".join(lines))
    written.append("navigation.md")
    return written
