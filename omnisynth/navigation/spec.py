"""The navigation spec: a dataset spec (scene, camera, posters) plus the robot, the route
and the controller (tables ``[robot]``, ``[route]``, ``[navigation]``); see
``scenes/navigation.toml``. Every value is checked on load; errors name the field and range."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from omnisynth.navigation.robot import RobotPose, Segment, camera_pose, path_length, path_pose
from omnisynth.render.spec import parse_spec, read_toml
from omnisynth.render.spec_fields import (
    SpecError,
    integer_field,
    number_field,
    take_table,
    vector_field,
)
from omnisynth.render.spec_types import DatasetSpec, ListedViews, LookAt

MAX_TEACH_VIEWS = 10000
"""Most views a teach drive may render (path length / teach_step): a memory of 10,000 frames
takes hours here; more is a typo in teach_step or a segment length."""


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
    """Read and validate a navigation spec (see the module docstring)."""
    data = read_toml(path)
    if "views" in data:
        raise SpecError("views: not part of a navigation spec (the key images along [route] "
                        "are its views)")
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
    keys_name = "--keys" if keys is not None else "route.keys"  # the flag overrides the spec
    n_keys = integer_field(keys if keys is not None else route["keys"], keys_name, 2, 1000)
    if (n_keys - 1) * spacing > path_length(segments) + 1e-9:
        raise SpecError(f"{keys_name}: {n_keys} key images {spacing} m apart need "
                        f"{(n_keys - 1) * spacing:g} m of path; the segments give "
                        f"{path_length(segments):g} m")
    lateral, heading = vector_field(nav["start_offset"], "navigation.start_offset", 2)
    size = nav["step_resolution"]
    if not isinstance(size, list) or len(size) != 2:
        raise SpecError(f"navigation.step_resolution: must be [width, height] (two integers in "
                        f"[8, 8192]), got {size!r}")
    w, h = (integer_field(v, f"navigation.step_resolution[{i}]", 8, 8192)
            for i, v in enumerate(size))
    start = RobotPose(float(sx), float(sz), math.radians(sphi))
    teach_step = number_field(route["teach_step"], "route.teach_step", 0.0, 100.0, lo_open=True)
    if path_length(segments) / teach_step > MAX_TEACH_VIEWS:
        raise SpecError(f"route.teach_step: {teach_step:g} m over a {path_length(segments):g} m "
                        f"path makes more than {MAX_TEACH_VIEWS} teach views; take a longer step")
    spec = NavigationSpec(
        dataset=parse_spec({**data, "views": {"mode": "list", "frames": [
            {"origin": [0, -1, 0], "target": [0, -1, 1], "up": [0, -1, 0]}]}}),
        camera_height=height, start=start, segments=tuple(segments), key_spacing=spacing,
        keys=n_keys,
        teach_step=teach_step,
        offset_lateral=float(lateral), offset_heading_deg=float(heading),
        speed=number_field(nav["speed"], "navigation.speed", 0.0, 10.0, lo_open=True),
        dt=number_field(nav["dt"], "navigation.dt", 0.0, 10.0, lo_open=True),
        kp=number_field(nav["kp"], "navigation.kp", 0.0),
        kd=number_field(nav["kd"], "navigation.kd", 0.0),
        point_noise_px=number_field(nav["point_noise_px"], "navigation.point_noise_px", 0.0),
        min_points=integer_field(nav["min_points"], "navigation.min_points", 8),
        step_resolution=(w, h), step_spp=integer_field(nav["step_spp"], "navigation.step_spp", 1,
                                                          65536))
    # The memory's embedded spec lists the teach views themselves, so that the dataset it
    # becomes reparses to the same frames (omnisynth verify) and its run key covers the route.
    # They are rounded to 1e-9 m first, and the views are the rounded ones: the same numbers
    # on every machine, whatever its last bits of sin and cos.
    frames = [{key: np.round(value, 9).tolist() for key, value in (
        ("origin", v.origin), ("target", v.target), ("up", v.up))}
        for v in (_look_at_of(camera_pose(path_pose(start, segments, s), height))
                  for s in spec.teach_arc_lengths())]
    views = ListedViews(frames=tuple(
        LookAt(origin=np.array(f["origin"]), target=np.array(f["target"]),
               up=np.array(f["up"])) for f in frames))
    source = {**data, "views": {"mode": "list", "frames": frames}}
    return dataclasses.replace(spec, dataset=dataclasses.replace(
        spec.dataset, views=views, source=source))


def _look_at_of(t_world_cam: np.ndarray) -> LookAt:
    origin = t_world_cam[:3, 3]
    return LookAt(origin=origin, target=origin + t_world_cam[:3, 2], up=-t_world_cam[:3, 1])


