"""The camera model every node and the simulator share: pixel → ray → ground, depth → cloud, projection.

Frames: vehicle x forward, y left, z up, origin on the ground under the rear axle centre (the ground
is z = 0); camera optical frame x right, y down, z forward. `T_vehicle_camera` (4, 4) maps
optical-frame points into the vehicle frame (what CameraInfo carries). Pinhole intrinsics K (3, 3)
and OpenCV distortion D (k1, k2, p1, p2, k3); a ray is the optical-frame direction (x/z, y/z, 1) of
a pixel, the distortion removed, so that a point at depth Z (the depth image's value, along the
optical axis) on that pixel is Z · ray.

Undistortion (cv2.undistortPoints) iterates: `criteria=None` is OpenCV's default (5 iterations),
`EXACT` iterates to 1e-9 (at most 20): which one a caller uses is part of its figures, so each keeps
its own. Depth -> cloud comes in two precisions, kept as the nodes had them: `cloud_from_depth`
(float32, cached rays: the edge node and new nodes) and `Camera.points_from_depth` (float64, with
the pixels: the rows node). numpy and OpenCV only: no bus, no clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from rowpilot.errors import ShapeError

EXACT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-9)   # undistortion to 1e-9


def intrinsics(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """K (3, 3) float64."""
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]], dtype=np.float64)


# ---------------------------------------------------------------- pixel -> ray
def normalised(uv_px: np.ndarray, K: np.ndarray, D: np.ndarray | None = None, criteria=None) -> np.ndarray:
    """Pixels (N, 2) -> normalised image coordinates (x/z, y/z) (N, 2) float64, distortion removed.

    Without distortion (D None or all zero): ((u − cx)/fx, (v − cy)/fy). criteria: None (OpenCV's
    default) or EXACT."""
    uv = np.asarray(uv_px, np.float64).reshape(-1, 2)
    if D is not None and np.any(np.asarray(D, np.float64)):
        if criteria is None:
            return cv2.undistortPoints(uv.reshape(-1, 1, 2), K, np.asarray(D, np.float64)).reshape(-1, 2)
        return cv2.undistortPoints(uv.reshape(-1, 1, 2), K, np.asarray(D, np.float64),
                                   criteria=criteria).reshape(-1, 2)
    return np.column_stack(((uv[:, 0] - K[0, 2]) / K[0, 0], (uv[:, 1] - K[1, 2]) / K[1, 1]))


def rays(uv_px: np.ndarray, K: np.ndarray, D: np.ndarray | None = None, criteria=None) -> np.ndarray:
    """Pixels (N, 2) -> optical-frame rays (N, 3) float64 with z = 1 (distortion removed)."""
    xy = normalised(uv_px, K, D, criteria)
    return np.column_stack([xy, np.ones(len(xy))])


def back_project(uv_px: np.ndarray, z_m: np.ndarray, K: np.ndarray, D: np.ndarray | None = None,
                 criteria=None) -> np.ndarray:
    """Pixels (N, 2) with depths z_m (N,) along the optical axis, m -> (N, 3) optical-frame points, m:
    Z · K^-1 [u, v, 1]^T after undistortion."""
    return rays(uv_px, K, D, criteria) * np.asarray(z_m, np.float64).reshape(-1, 1)


def pixel_grid(width: int, height: int, stride: int = 1) -> np.ndarray:
    """Pixels (h·w, 2) float64 of every stride-th column and row, row by row (u fastest)."""
    uu, vv = np.meshgrid(np.arange(0, width, stride, dtype=np.float64), np.arange(0, height, stride, dtype=np.float64))
    return np.column_stack([uu.ravel(), vv.ravel()])


def grid_rays(K: np.ndarray, D: np.ndarray | None, width: int, height: int, stride: int = 1,
              criteria=None) -> np.ndarray:
    """Rays (h, w, 3) float64 (z = 1) of every stride-th pixel: rays[i, j] is pixel (j·stride, i·stride)."""
    h, w = len(range(0, height, stride)), len(range(0, width, stride))
    return rays(pixel_grid(width, height, stride), K, D, criteria).reshape(h, w, 3)


# ---------------------------------------------------------------- frames
def camera_to_vehicle(p_camera: np.ndarray, T_vehicle_camera: np.ndarray) -> np.ndarray:
    """(N, 3) optical-frame points -> (N, 3) vehicle frame (x forward, y left, z up): R p + t."""
    p = np.asarray(p_camera, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"camera_to_vehicle: expected (N, 3) points, found {p.shape}")
    T = np.asarray(T_vehicle_camera, np.float64)
    if T.size != 16:
        raise ShapeError(f"T_vehicle_camera must be (4, 4), found {T.shape}")
    T = T.reshape(4, 4)
    return p @ T[:3, :3].T + T[:3, 3]


def vehicle_to_camera(p_vehicle: np.ndarray, T_vehicle_camera: np.ndarray) -> np.ndarray:
    """The inverse of camera_to_vehicle: R^T (p − t), (N, 3) -> (N, 3)."""
    p = np.asarray(p_vehicle, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"vehicle_to_camera: expected (N, 3) points, found {p.shape}")
    T = np.asarray(T_vehicle_camera, np.float64).reshape(4, 4)
    return (p - T[:3, 3]) @ T[:3, :3]


# ---------------------------------------------------------------- ray -> ground
def ground_hits(rays_vehicle: np.ndarray, t: np.ndarray, min_descent: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Where rays from the camera centre t (3,) meet the ground z = 0.

    rays_vehicle: (N, 3) directions in the vehicle frame. Returns s (N,), p = t + s·ray, and ok (N,)
    bool: the ray goes down by more than min_descent per unit and meets the ground in front (s > 0);
    s is NaN where not ok."""
    d = np.asarray(rays_vehicle)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -t[2] / d[:, 2]
    ok = np.isfinite(s) & (s > 0) & (d[:, 2] < -min_descent)
    return np.where(ok, s, np.nan), ok


# ---------------------------------------------------------------- projection
def project(p_camera: np.ndarray, K: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Optical-frame points (N, 3) -> pixels (N, 2) float64 through K and the distortion D."""
    uv, _ = cv2.projectPoints(np.asarray(p_camera).reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    return uv.reshape(-1, 2)


def project_vehicle_points(info, p_vehicle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of vehicle-frame points through the calibrated camera (with its distortion).

    info: rowpilot.messages.camera.CameraInfo. p_vehicle: (N, 3) metres (or (N, 2): on the ground, z = 0).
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
        uv[in_front] = project(p_cam[in_front], info.K(), info.dist())
    in_view = in_front & (uv[:, 0] >= 0) & (uv[:, 0] < info.width) & (uv[:, 1] >= 0) & (uv[:, 1] < info.height)
    return uv, in_view


# ---------------------------------------------------------------- depth -> cloud
@lru_cache(maxsize=8)
def _cloud_rays(width: int, height: int, fx: float, fy: float, cx: float, cy: float,
          dist: tuple[float, ...], T: tuple[float, ...], stride: int):
    """Per-pixel ray directions rotated into the vehicle frame: (3, h, w) float32, and t (3,)."""
    rays = grid_rays(intrinsics(fx, fy, cx, cy), np.asarray(dist, dtype=np.float64),
                              width, height, stride)
    Tm = np.asarray(T, dtype=np.float64).reshape(4, 4)
    R, t = Tm[:3, :3], Tm[:3, 3]
    ray_cam = np.ascontiguousarray(np.moveaxis(rays, 2, 0))  # (3, h, w), optical frame, z = 1
    ray_vehicle = np.einsum("ab,bhw->ahw", R, ray_cam).astype(np.float32)
    return ray_vehicle, t.astype(np.float32)


def cloud_from_depth(depth_mm: np.ndarray, info, stride: int = 1) -> np.ndarray:
    """Point cloud in the vehicle frame from a depth image and its calibration (seed 003 §3), float32.

    depth_mm: (H, W) uint16, millimetres along the optical axis, 0 = no return.
    info: rowpilot.messages.camera.CameraInfo of that image (fx, fy, cx, cy, D, T_vehicle_camera).
    stride: use every stride-th pixel in u and v.
    Returns (N, 3) float32, metres, vehicle frame (x forward, y left, z up), one row per return.
    """
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ShapeError(f"depth_mm must be (H, W) uint16, found {depth_mm.shape} {depth_mm.dtype}")
    if (depth_mm.shape[1], depth_mm.shape[0]) != (info.width, info.height):
        raise ShapeError(f"depth image is {depth_mm.shape[1]}x{depth_mm.shape[0]} but its CameraInfo "
                         f"is for {info.width}x{info.height}")
    rays, t = _cloud_rays(info.width, info.height, float(info.fx), float(info.fy), float(info.cx),
                    float(info.cy), tuple(float(d) for d in info.D),
                    tuple(float(v) for v in info.T_vehicle_camera), int(stride))
    d = depth_mm[::stride, ::stride]
    valid = d > 0
    z = d[valid].astype(np.float32) * np.float32(1e-3)
    return np.stack([rays[0][valid] * z + t[0], rays[1][valid] * z + t[1], rays[2][valid] * z + t[2]],
                    axis=1)


# ---------------------------------------------------------------- one calibrated camera
@dataclass(frozen=True)
class Camera:
    """Intrinsics K (3, 3), distortion D (k,), T_vehicle_camera (4, 4), image size."""

    K: np.ndarray
    D: np.ndarray
    T_vehicle_camera: np.ndarray
    width: int
    height: int

    @classmethod
    def from_info(cls, info) -> "Camera":
        """From a rowpilot.messages.camera.CameraInfo."""
        return cls(info.K(), info.dist(), info.T(), int(info.width), int(info.height))

    def scaled(self, width: int, height: int) -> "Camera":
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        return Camera(K, self.D, self.T_vehicle_camera, width, height)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixels → (N, 3) optical-frame rays with z = 1 (distortion removed)."""
        return rays(uv, self.K, self.D)

    def pixels_to_ground(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixels → (N, 2) ground points (x, y) m in the vehicle frame, and (N,) bool: the ray
        meets the ground in front of the camera."""
        R, t = self.T_vehicle_camera[:3, :3], self.T_vehicle_camera[:3, 3]
        d = self.rays(uv) @ R.T
        s, ok = ground_hits(d, t)
        p = t[None, :2] + np.where(ok, s, 0)[:, None] * d[:, :2]
        return p, ok

    def ground_to_pixels(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) ground points (vehicle frame, z = 0) → (N, 2) pixels and (N,) bool: in front of the camera."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        T_cv = np.linalg.inv(self.T_vehicle_camera)
        p = np.column_stack([xy, np.zeros(len(xy))]) @ T_cv[:3, :3].T + T_cv[:3, 3]
        ok = p[:, 2] > 1e-6
        return project(np.where(ok[:, None], p, [[0, 0, 1]]), self.K, self.D), ok

    def points_from_depth(self, depth_mm: np.ndarray, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
        """depth_mm: (H, W) uint16 optical z, 0 = no return → (N, 3) vehicle-frame points m, (N, 2) pixels."""
        if depth_mm.ndim != 2 or depth_mm.shape != (self.height, self.width):
            raise ShapeError(f"depth must be ({self.height}, {self.width}) to match the calibration, found {depth_mm.shape}")
        uv_all, d_all = self._strided_rays(stride)
        z = depth_mm[::stride, ::stride].astype(np.float64).ravel() / 1000.0
        ok = z > 0
        p = z[ok][:, None] * d_all[ok] + self.T_vehicle_camera[:3, 3]
        return p, uv_all[ok]

    def _strided_rays(self, stride: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (M, 2) of the stride grid and their rays (M, 3) rotated into the vehicle frame; the
        undistortion is the costly part and depends on the calibration only, so it is kept (4 entries)."""
        key = (self.K.tobytes(), np.asarray(self.D).tobytes(), self.T_vehicle_camera.tobytes(), self.width, self.height, stride)
        hit = _RAYS.get(key)
        if hit is None:
            uv = pixel_grid(self.width, self.height, stride)
            hit = (uv, self.rays(uv) @ self.T_vehicle_camera[:3, :3].T)
            if len(_RAYS) >= 4:
                _RAYS.pop(next(iter(_RAYS)))
            _RAYS[key] = hit
        return hit


_RAYS: dict = {}


# ---------------------------------------------------------------- mounts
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
