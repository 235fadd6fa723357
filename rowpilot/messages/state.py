"""Messages of the fuser: the vehicle state on key `state` (see nodes/fuser/README.md).

Frames. The pose is in a local tangent plane (ENU: x east, y north, z up, metres) whose origin is
the datum `datum_lat_deg, datum_lon_deg, datum_alt_m`; `yaw_rad` is the angle of the vehicle's x axis
(forward) from east, counter-clockwise, in (-pi, pi]. The reference point is the vehicle-frame origin
(ground under the rear axle centre or the articulation joint).
"""
from __future__ import annotations

from typing import Annotated

import msgspec

from rowpilot.messages import Latitude, Longitude, Message, NonNegative, Offset, register

#: Order of the state vector and of `covariance` (row-major 5 x 5).
STATE_FIELDS = ("x_east_m", "y_north_m", "yaw_rad", "speed_mps", "yaw_rate_radps")


@register(keys=("state",))
class State(Message, frozen=True):
    """The fused vehicle state and its error to the guidance line, published by the fuser."""

    datum_lat_deg: Latitude
    datum_lon_deg: Longitude
    datum_alt_m: float
    x_east_m: float
    y_north_m: float
    yaw_rad: float  # ENU, from east, counter-clockwise
    speed_mps: float  # along the vehicle x axis
    yaw_rate_radps: float  # counter-clockwise positive
    lat_deg: Latitude  # the same position as x_east_m, y_north_m, in WGS84
    lon_deg: Longitude
    covariance: Annotated[list[float], msgspec.Meta(min_length=25, max_length=25)]  # 25 values, row-major, order STATE_FIELDS, SI units (m, rad, m/s, rad/s)
    # Guidance line: the line being followed, in the same tangent plane (None when there is none yet).
    guidance: str = "none"  # "ab" (from params) | "first-pass" (learned on the first RTK pass) | "none"
    line_east_m: float | None = None  # a point on the followed line (row `line_index`)
    line_north_m: float | None = None
    line_yaw_rad: float | None = None  # the line's direction as driven, ENU, from east, counter-clockwise
    line_index: int = 0  # which row: 0 = the AB line, k = shifted k row spacings to the left (of the line as mapped)
    xte_m: Offset | None = None  # cross-track error: signed distance of the vehicle from the line, + = left
    xte_sigma_m: NonNegative | None = None  # its 1-sigma from the covariance
    heading_error_rad: float | None = None  # yaw_rad - line_yaw_rad, wrapped to (-pi, pi]
    # Sources: which measurements updated the filter in the last `sources_window_s` (fuser param),
    # e.g. ["gnss:rtk-fixed", "hdt", "cog", "rows", "edge", "cmd"].
    sources: list[str] = msgspec.field(default_factory=list)
    gnss_quality: str = "none"  # quality of the latest fix used: none|single|dgps|rtk-float|rtk-fixed|dead-reckoning
    valid: bool = False  # False until the filter is initialised, or once it has diverged (position sigma too large)
    line_direction: int = 1  # +1: the line is driven along its mapped / AB direction; -1: the other way (after a headland turn)
    line_curvature_1pm: float | None = None  # curvature of the followed line where the vehicle is, as driven (+ = bends left); 0 for an AB line
    # What xte_m / heading_error_rad / line_* are measured from (fuser param `follow`): "line" the guidance
    # line (row line_index); "rows" the crop row centre as vision sees it, blended into the guidance line
    # shifted by the last learned offset when vision is absent (line_* is then that row centre line).
    follow: str = "line"
    line_xte_m: float | None = None  # cross-track error to the guidance line itself (= xte_m with follow "line")
    row_offset_m: float | None = None  # follow "rows": the followed row centre's offset from the guidance line, + = left as driven
    row_offset_sigma_m: float | None = None  # its 1-sigma (the fuser's estimate of the row's offset)
    row_angle_rad: float | None = None  # follow "rows": the row centre's angle to the guidance line, counter-clockwise as driven
