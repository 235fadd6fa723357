"""The result every rows method returns (the camera model, pixel ↔ ground and depth → points, is
rowpilot.geometry.Camera).

Vehicle frame x forward, y left, z up, ground at z = 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
