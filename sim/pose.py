"""The vehicle's pose in the field frame (x east, y north, yaw from +x), as the simulator takes it."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """The vehicle's pose in the field frame: origin (ground under the rear axle) and yaw from +x."""

    x_m: float
    y_m: float
    yaw_rad: float


def as_pose(pose) -> Pose:
    """Pose from a Pose, anything with x_m/y_m/yaw_rad (VehicleState), or an (x, y, yaw) tuple."""
    if isinstance(pose, Pose):
        return pose
    if hasattr(pose, "x_m"):
        return Pose(float(pose.x_m), float(pose.y_m), float(pose.yaw_rad))
    x, y, yaw = pose
    return Pose(float(x), float(y), float(yaw))


def T_field_vehicle(pose) -> np.ndarray:
    p = as_pose(pose)
    c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = p.x_m, p.y_m
    return T
