"""A cart-like robot on the floor: teach paths, the unicycle model, the camera on the robot.

World frame as everywhere in omnisynth: y points down, the floor is the plane y = 0, the robot
moves in x-z. A robot pose is (x, z, phi): phi is the heading, the direction of motion being
(sin phi, 0, cos phi), so phi grows when the robot turns towards its right (+x of its camera).
The camera sits ``height`` metres above the floor with its optical axis along the heading,
parallel to the floor (camera x right, y down, z forward).

Unicycle: x' = V sin phi, z' = V cos phi, phi' = omega; integrated exactly for omega constant
over a step (an arc of radius V / omega).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RobotPose:
    x: float
    z: float
    phi: float  # radians

    def forward(self) -> np.ndarray:
        return np.array([math.sin(self.phi), 0.0, math.cos(self.phi)])


@dataclass(frozen=True)
class Segment:
    """``length`` metres of path turning by ``turn_deg`` in all (0: straight)."""

    length: float
    turn_deg: float = 0.0


def step_unicycle(pose: RobotPose, v: float, omega: float, dt: float) -> RobotPose:
    """Exact integration of the unicycle for constant (v, omega) over dt seconds."""
    if abs(omega) < 1e-12:
        return RobotPose(pose.x + v * dt * math.sin(pose.phi), pose.z + v * dt * math.cos(pose.phi),
                         pose.phi)
    phi1 = pose.phi + omega * dt
    r = v / omega
    return RobotPose(pose.x + r * (math.cos(pose.phi) - math.cos(phi1)),
                     pose.z + r * (math.sin(phi1) - math.sin(pose.phi)), phi1)


def path_pose(start: RobotPose, segments: list[Segment], s: float) -> RobotPose:
    """The teach path's pose at arc length s (each segment at constant curvature)."""
    pose, left = start, s
    for seg in segments:
        run = min(left, seg.length)
        omega = math.radians(seg.turn_deg) / seg.length  # curvature (per metre)
        pose = step_unicycle(pose, 1.0, omega, run)
        left -= run
        if left <= 1e-12:
            break
    return pose


def path_length(segments: list[Segment]) -> float:
    return sum(seg.length for seg in segments)


def camera_pose(pose: RobotPose, height: float) -> np.ndarray:
    """T_world_cam of the robot's camera (see the module docstring)."""
    s, c = math.sin(pose.phi), math.cos(pose.phi)
    rotation = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # columns: x, y, z
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = [pose.x, -height, pose.z]
    return out


def relative_errors(pose: RobotPose, key: RobotPose) -> tuple[float, float, float]:
    """(lateral y, angular theta, longitudinal) of ``pose`` in ``key``'s frame.

    y > 0: the robot is to the right of the key's line; theta > 0: it heads to the right of
    the key's heading (radians, wrapped to (-pi, pi]); longitudinal < 0 before the key.
    """
    dx, dz = pose.x - key.x, pose.z - key.z
    s, c = math.sin(key.phi), math.cos(key.phi)
    lateral = c * dx - s * dz  # along the key camera's x axis (c, 0, -s)
    longitudinal = s * dx + c * dz
    theta = math.atan2(math.sin(pose.phi - key.phi), math.cos(pose.phi - key.phi))
    return lateral, theta, longitudinal
