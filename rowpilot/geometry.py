"""Frame conversions shared by nodes and tools (numpy only)."""
from __future__ import annotations

import math

import cv2
import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.messages.camera import CameraInfo


def project_vehicle_points(info: CameraInfo, p_vehicle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of vehicle-frame points through the calibrated camera (with its distortion).

    p_vehicle: (N, 3) metres (or (N, 2): on the ground, z = 0).
    Returns uv (N, 2) float px and in_view (N,) bool: in front of the camera and inside the image.
    """
    p = np.asarray(p_vehicle, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ShapeError(f"p_vehicle must be (N, 2) or (N, 3), found {p.shape}")
    if p.shape[1] == 2:
        p = np.column_stack([p, np.zeros(len(p))])
    T_camera_vehicle = np.linalg.inv(info.T())
    p_cam = p @ T_camera_vehicle[:3, :3].T + T_camera_vehicle[:3, 3]
    in_front = p_cam[:, 2] > 1e-3
    uv = np.full((len(p), 2), np.nan)
    if in_front.any():
        proj, _ = cv2.projectPoints(p_cam[in_front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), info.K(), info.dist())
        uv[in_front] = proj.reshape(-1, 2)
    in_view = in_front & (uv[:, 0] >= 0) & (uv[:, 0] < info.width) & (uv[:, 1] >= 0) & (uv[:, 1] < info.height)
    return uv, in_view


def mount_transform(x_m: float, y_m: float, z_m: float, pitch_down_deg: float, yaw_deg: float = 0.0,
                    roll_deg: float = 0.0) -> np.ndarray:
    """4x4 T_vehicle_camera for a camera at (x, y, z) looking pitch_down_deg below the horizontal,
    turned yaw_deg to the left of straight ahead, rolled roll_deg clockwise about its axis."""
    p, yw, r = math.radians(pitch_down_deg), math.radians(yaw_deg), math.radians(roll_deg)
    fwd = np.array([math.cos(p) * math.cos(yw), math.cos(p) * math.sin(yw), -math.sin(p)])
    right0 = np.array([math.sin(yw), -math.cos(yw), 0.0])
    down0 = np.cross(fwd, right0)
    right = math.cos(r) * right0 + math.sin(r) * down0
    down = np.cross(fwd, right)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = right, down, fwd
    T[:3, 3] = (x_m, y_m, z_m)
    return T
