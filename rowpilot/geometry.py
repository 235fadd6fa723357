"""Frame conversions shared by nodes and tools (numpy only)."""
from __future__ import annotations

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
