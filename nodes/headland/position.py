"""3-D position of an image point from stereo depth and the intrinsics, camera and vehicle frames.

Ren et al., Front. Plant Sci. 16 (2025) 1673567 (seed 002), §2.3.3 eqs. (1)-(3) and §2.5.1
eqs. (16)-(20):

    Z_C = f·B / d                     (1)  depth from disparity d (px), focal f (px), baseline B (m)
    X_C = (u − c_x)·Z_C / f_x         (2)
    Y_C = (v − c_y)·Z_C / f_y         (3)

Departure: eqs. (2)-(3) are the undistorted pinhole; with distortion coefficients we first map the
pixel through cv2.undistortPoints (the same normalised coordinates, with the lens removed), so the
point is right at the image corners too. With D = 0 the two are identical (tested).
The paper's world frame (eqs. 16-20: a camera 2 m up, rotated 30° about X_W) is the special case of
`T_vehicle_camera` that `camera_to_vehicle` applies (rowpilot.geometry: the camera model every node
shares); `paper_world_from_camera` writes eq. (20) out for the test that checks the two agree.
"""
from __future__ import annotations

import math

import numpy as np

from rowpilot import geometry
from rowpilot.errors import ShapeError


def depth_from_disparity(d_px: np.ndarray, f_px: float, baseline_m: float) -> np.ndarray:
    """Eq. (1): Z = f·B/d. d_px: any shape, pixels; returns metres, NaN where d <= 0 (no match)."""
    d = np.asarray(d_px, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, f_px * baseline_m / np.where(d > 0, d, 1.0), np.nan)


def normalised(u_px: np.ndarray, v_px: np.ndarray, K: np.ndarray, D: np.ndarray | None = None):
    """Pixel -> normalised image coordinates (x/z, y/z) in the optical frame, (N,) each.

    Without distortion this is eqs. (2)-(3) divided by Z: ((u − cx)/fx, (v − cy)/fy)."""
    uv = np.stack([np.asarray(u_px, np.float64).ravel(), np.asarray(v_px, np.float64).ravel()], 1)
    n = geometry.normalised(uv, K, D, criteria=geometry.EXACT)
    return n[:, 0], n[:, 1]


def point_camera(u_px, v_px, Z_m, K: np.ndarray, D: np.ndarray | None = None) -> np.ndarray:
    """Eqs. (2)-(3): pixels (N,) with depth Z (N,) m along the optical axis -> (N, 3) optical frame.

    x right, y down, z forward, metres. K: (3, 3). D: OpenCV distortion or None (the paper's pinhole)."""
    Z = np.asarray(Z_m, np.float64).ravel()
    uv = np.stack([np.asarray(u_px, np.float64).ravel(), np.asarray(v_px, np.float64).ravel()], 1)
    if uv.shape[0] != Z.shape[0]:
        raise ShapeError(f"point_camera: {uv.shape[0]} pixels but {Z.shape[0]} depths")
    return geometry.back_project(uv, Z, K, D, criteria=geometry.EXACT)


def paper_world_from_camera(p_camera: np.ndarray, gamma_deg: float = 30.0, height_m: float = 2.0) -> np.ndarray:
    """Eq. (20) as printed: [X_W, Y_W, Z_W] from [X_C, Y_C, Z_C], (N, 3) -> (N, 3).

    X_W = X_C;  Y_W = Y_C·cos γ + Z_C·sin γ + h;  Z_W = −Y_C·sin γ + Z_C·cos γ  (γ = 30°, h = 2 m)."""
    p = np.asarray(p_camera, np.float64)
    g = math.radians(gamma_deg)
    X, Y, Z = p[:, 0], p[:, 1], p[:, 2]
    return np.stack([X, Y * math.cos(g) + Z * math.sin(g) + height_m, -Y * math.sin(g) + Z * math.cos(g)], 1)


def paper_camera_from_world(p_world: np.ndarray, gamma_deg: float = 30.0, height_m: float = 2.0) -> np.ndarray:
    """Eq. (28): the inverse of eq. (20): X_C = X_W; Y_C = (Y_W − h) cos γ − Z_W sin γ;
    Z_C = (Y_W − h) sin γ + Z_W cos γ."""
    p = np.asarray(p_world, np.float64)
    g = math.radians(gamma_deg)
    X, Y, Z = p[:, 0], p[:, 1] - height_m, p[:, 2]
    return np.stack([X, Y * math.cos(g) - Z * math.sin(g), Y * math.sin(g) + Z * math.cos(g)], 1)


def median_depth_m(depth_mm: np.ndarray, u0: int, v0: int, u1: int, v1: int) -> tuple[float | None, int]:
    """Median of the valid depths (mm > 0) in the window [u0, u1) × [v0, v1), metres, and their count.

    depth_mm: (H, W) uint16. None when the window holds no return."""
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ShapeError(f"depth_mm must be (H, W) uint16, found {depth_mm.shape} {depth_mm.dtype}")
    H, W = depth_mm.shape
    win = depth_mm[max(0, v0):min(H, v1), max(0, u0):min(W, u1)]
    vals = win[win > 0]
    if vals.size == 0:
        return None, 0
    return float(np.median(vals)) * 1e-3, int(vals.size)
