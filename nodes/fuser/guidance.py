"""The guidance line: an AB line, one learned from the first RTK pass, or a mapped (curved) row,
and its parallels.

Rows are parallel to the line, `spacing_m` apart; row k is the line shifted k spacings to the left
(k < 0: to the right). Everything is in the fuser's local tangent plane (ENU metres). A mapped line
(`path_xy`, a polyline) is used through its local tangent at the point nearest the vehicle; rows
curve gently (the simulator's 15 cm over a 60 m wavelength bend by under 0.002 1/m), so the
tangent is within millimetres of the curve over the camera's view.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.errors import ShapeError


@dataclass(frozen=True)
class GuidanceLine:
    """origin_xy: a point on row 0 (m, ENU); yaw_rad: its direction (from east, counter-clockwise);
    spacing_m: distance between parallel rows (0 = a single line); kind: "ab" | "first-pass"."""

    origin_xy: tuple[float, float]
    yaw_rad: float
    spacing_m: float
    kind: str  # "ab" | "first-pass" | "map"
    path_xy: np.ndarray | None = None  # (N, 2) row 0 as a polyline (kind "map"); None = straight

    def _nearest_segment(self, p_xy) -> tuple[int, np.ndarray, np.ndarray]:
        """(index of the path segment nearest p, the foot of p on it (2,), every segment's vector (N-1, 2))."""
        path = self.path_xy
        p = np.asarray(p_xy, float)
        a, ab = path[:-1], np.diff(path, axis=0)
        L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
        foot = a + t[:, None] * ab
        i = int(np.argmin(np.einsum("ij,ij->i", foot - p, foot - p)))
        return i, foot[i], ab

    def tangent(self, p_xy) -> tuple[np.ndarray, float]:
        """Row 0 near p: (a point on it (2,), its direction rad). For a straight line, (origin, yaw)."""
        if self.path_xy is None:
            return np.asarray(self.origin_xy, float), self.yaw_rad
        i, foot, ab = self._nearest_segment(p_xy)
        return foot, float(np.arctan2(ab[i, 1], ab[i, 0]))

    def curvature(self, p_xy) -> float:
        """Curvature (1/m, + = turning left along the line's direction) of row 0 near p: the heading
        change between the segments either side of the nearest one over their distance; 0 for a
        straight line. The parallels of a gently curving row have the same curvature to within
        spacing x curvature^2."""
        if self.path_xy is None or len(self.path_xy) < 3:
            return 0.0
        i, _, ab = self._nearest_segment(p_xy)
        i0, i1 = max(i - 1, 0), min(i + 1, len(ab) - 1)
        if i1 == i0:
            return 0.0
        h = np.arctan2(ab[[i0, i1], 1], ab[[i0, i1], 0])
        dh = float(np.angle(np.exp(1j * (h[1] - h[0]))))
        L = np.hypot(ab[:, 0], ab[:, 1])
        ds = 0.5 * float(L[i0] + L[i1]) + float(np.sum(L[i0 + 1:i1]))
        return dh / ds

    def offset_of(self, p_xy) -> float:
        """Signed distance (m, + = left) of a point from row 0."""
        o, yaw = self.tangent(p_xy)
        d = np.asarray(p_xy, float) - o
        return float(-d[0] * np.sin(yaw) + d[1] * np.cos(yaw))

    def nearest_row(self, p_xy) -> int:
        if self.spacing_m <= 0.0:
            return 0
        return int(np.round(self.offset_of(p_xy) / self.spacing_m))

    def row_line(self, k: int, p_xy) -> tuple[np.ndarray, float]:
        """Row k near p as a straight line: (a point on it (2,), its direction rad)."""
        o, yaw = self.tangent(p_xy)
        return o + k * self.spacing_m * np.array([-np.sin(yaw), np.cos(yaw)]), yaw

    @staticmethod
    def from_path(path_xy, spacing_m) -> "GuidanceLine":
        path = np.asarray(path_xy, float)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
            raise ShapeError(f"guidance map: expected (N >= 2, 2) points, found {path.shape}")
        d = path[-1] - path[0]
        return GuidanceLine((float(path[0, 0]), float(path[0, 1])), float(np.arctan2(d[1], d[0])),
                            spacing_m, "map", path)

    @staticmethod
    def from_points(a_xy, b_xy, spacing_m, kind="ab") -> "GuidanceLine":
        a, b = np.asarray(a_xy, float), np.asarray(b_xy, float)
        if np.hypot(*(b - a)) < 1e-6:
            raise ValueError(f"AB line: A {a.tolist()} and B {b.tolist()} are the same point")
        return GuidanceLine((float(a[0]), float(a[1])), float(np.arctan2(*(b - a)[::-1])), spacing_m, kind)


def fit_first_pass(track_xy: np.ndarray, spacing_m: float, max_rms_m: float) -> GuidanceLine | None:
    """Total-least-squares line through an RTK track (N, 2), directed from its first point to its
    last; None when the track is not straight (RMS perpendicular residual above max_rms_m)."""
    track_xy = np.asarray(track_xy, float)
    if track_xy.ndim != 2 or track_xy.shape[1] != 2:
        raise ShapeError(f"first-pass track: expected (N, 2), found {track_xy.shape}")
    if len(track_xy) < 3:
        return None
    c = track_xy.mean(axis=0)
    _, _, vt = np.linalg.svd(track_xy - c, full_matrices=False)
    direction = vt[0]
    if direction @ (track_xy[-1] - track_xy[0]) < 0.0:
        direction = -direction
    normal = np.array([-direction[1], direction[0]])
    rms = float(np.sqrt(np.mean(((track_xy - c) @ normal) ** 2)))
    if rms > max_rms_m:
        return None
    return GuidanceLine((float(c[0]), float(c[1])), float(np.arctan2(direction[1], direction[0])),
                        spacing_m, "first-pass")
