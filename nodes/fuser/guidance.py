"""The guidance line: an AB line (or one learned from the first RTK pass) and its parallels.

Rows are parallel to the line, `spacing_m` apart; row k is the line shifted k spacings to the left
(k < 0: to the right). Everything is in the fuser's local tangent plane (ENU metres).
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
    kind: str

    def normal_left(self) -> np.ndarray:
        return np.array([-np.sin(self.yaw_rad), np.cos(self.yaw_rad)])

    def offset_of(self, p_xy) -> float:
        """Signed distance (m, + = left) of a point from row 0."""
        d = np.asarray(p_xy, float) - np.asarray(self.origin_xy)
        return float(d @ self.normal_left())

    def nearest_row(self, p_xy) -> int:
        if self.spacing_m <= 0.0:
            return 0
        return int(np.round(self.offset_of(p_xy) / self.spacing_m))

    def row_origin(self, k: int) -> np.ndarray:
        """A point on row k, (2,)."""
        return np.asarray(self.origin_xy, float) + k * self.spacing_m * self.normal_left()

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
