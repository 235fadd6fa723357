"""Camera ↔ ground plane, and the result every method returns.

Vehicle frame x forward, y left, z up, ground at z = 0. `T_vehicle_camera` maps camera optical-frame
points (x right, y down, z forward) into the vehicle frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from rowpilot.errors import ShapeError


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
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 1, 2)
        if np.any(self.D):
            xy = cv2.undistortPoints(uv, self.K, self.D).reshape(-1, 2)
        else:
            xy = (uv.reshape(-1, 2) - self.K[:2, 2]) / np.diag(self.K)[:2]
        return np.column_stack([xy, np.ones(len(xy))])

    def pixels_to_ground(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) pixels → (N, 2) ground points (x, y) m in the vehicle frame, and (N,) bool: the ray
        meets the ground in front of the camera."""
        R, t = self.T_vehicle_camera[:3, :3], self.T_vehicle_camera[:3, 3]
        d = self.rays(uv) @ R.T
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -t[2] / d[:, 2]
        ok = np.isfinite(s) & (s > 0)
        p = t[None, :2] + np.where(ok, s, 0)[:, None] * d[:, :2]
        return p, ok

    def ground_to_pixels(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) ground points (vehicle frame, z = 0) → (N, 2) pixels and (N,) bool: in front of the camera."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        T_cv = np.linalg.inv(self.T_vehicle_camera)
        p = np.column_stack([xy, np.zeros(len(xy))]) @ T_cv[:3, :3].T + T_cv[:3, 3]
        ok = p[:, 2] > 1e-6
        uv, _ = cv2.projectPoints(np.where(ok[:, None], p, [[0, 0, 1]]), np.zeros(3), np.zeros(3), self.K, self.D)
        return uv.reshape(-1, 2), ok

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
            vv, uu = np.mgrid[0:self.height:stride, 0:self.width:stride]
            uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
            hit = (uv, self.rays(uv) @ self.T_vehicle_camera[:3, :3].T)
            if len(_RAYS) >= 4:
                _RAYS.pop(next(iter(_RAYS)))
            _RAYS[key] = hit
        return hit


_RAYS: dict = {}


@dataclass(frozen=True)
class Row:
    """One detected row: the ground line y = offset_m + tan(heading_rad)·x (vehicle frame) and its
    overlay in image pixels (polyline (N, 2))."""

    offset_m: float
    heading_rad: float
    polyline_px: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))


@dataclass(frozen=True)
class RowsResult:
    """What every method returns. quality "none" carries a reason and no numbers."""

    quality: str  # "good" | "moderate" | "none"
    confidence: float  # [0, 1]
    rows: tuple[Row, ...] = ()
    heading_rad: float | None = None  # of the rows relative to the vehicle x axis, + = left
    spacing_m: float | None = None
    nearest_row_offset_m: float | None = None
    centre_offset_m: float | None = None  # the line to follow (between the rows either side, or the row)
    centre_heading_rad: float | None = None
    reason: str = ""
    detail: dict = field(default_factory=dict)  # method-specific figures (pattern offset, window offsets, ...)

    @classmethod
    def none(cls, reason: str, confidence: float = 0.0, **detail) -> "RowsResult":
        return cls("none", float(confidence), reason=reason, detail=detail)


def summarise(rows: list[Row], quality: str, confidence: float, spacing_m: float | None = None,
              reason: str = "", **detail) -> RowsResult:
    """Fill nearest row, centre line and heading from the rows (sorted by offset)."""
    if not rows:
        return RowsResult.none(reason or "no rows", confidence, **detail)
    rows = sorted(rows, key=lambda r: r.offset_m)
    offs = np.array([r.offset_m for r in rows])
    heads = np.array([r.heading_rad for r in rows])
    nearest = int(np.argmin(np.abs(offs)))
    left = [i for i in range(len(rows)) if offs[i] >= 0]
    right = [i for i in range(len(rows)) if offs[i] < 0]
    if left and right:
        i, j = right[-1], left[0]
        centre, centre_h = 0.5 * (offs[i] + offs[j]), 0.5 * (heads[i] + heads[j])
    else:
        centre, centre_h = offs[nearest], heads[nearest]
    if spacing_m is None and len(rows) > 1:
        spacing_m = float(np.median(np.diff(offs) * np.cos(np.median(heads))))
    return RowsResult(quality, float(np.clip(confidence, 0, 1)), tuple(rows), float(np.median(heads)),
                      spacing_m, float(offs[nearest]), float(centre), float(centre_h), reason, detail)
