"""Messages of the headland part (see docs/ARCHITECTURE.md). Owned by that part."""
from __future__ import annotations

import msgspec

from rowpilot.messages import Fraction, Latitude, Longitude, Message, Offset, register


@register(keys=("headland",))
class HeadlandMsg(Message, frozen=True):
    """The end of the rows ahead and seed 002's turn path, on key `headland` (nodes/headland).

    Vehicle frame: x forward, y left, z up, origin on the ground under the rear axle, at `stamp_ns`
    (the camera frame's stamp). distance_m: along the vehicle's +x to the headland line (where the
    rows end). x_m, y_m, z_m: the headland point the distance was measured at (the row end nearest
    the vehicle's x axis), vehicle frame; camera_x_m .. camera_z_m: the same point in the camera's
    optical frame (x right, y down, z forward; eqs. 1-3 of seed 002 §2.3.3).
    path_x_m, path_y_m: the turn path (seed 002 §2.5) in driving order, vehicle frame, metres, from
    the vehicle's origin into the next row (what nodes/pilot follows); path_u_px, path_v_px: the
    part of it in front of the camera projected into the image (with distortion, clipped), for
    overlays. detected False: `reason` says why; the position, distance and path are then empty.
    state: "detect_start" | "guidance" | "end" (the end-of-crop machine of seed 003 §7.4).
    """

    detected: bool
    state: str = "detect_start"
    method: str = "geometric"  # "geometric" | "onnx"
    reason: str = ""
    confidence: Fraction = 0.0
    distance_m: Offset | None = None
    x_m: float | None = None
    y_m: float | None = None
    z_m: float | None = None
    camera_x_m: float | None = None
    camera_y_m: float | None = None
    camera_z_m: float | None = None
    row_heading_rad: float | None = None  # the crop rows' direction relative to the vehicle's x axis
    row_offset_m: Offset | None = None  # where the followed row's centre line crosses the vehicle's y axis
    bbox_px: list[float] = msgspec.field(default_factory=list)  # u0, v0, u1, v1 of the headland region
    # §2.5.1: radius (eq. 21), centre of the main arc (eqs. 22-24, vehicle frame), arc angle (eq. 25)
    radius_m: float | None = None
    arc_centre_x_m: float | None = None
    arc_centre_y_m: float | None = None
    arc_angle_rad: float | None = None
    turn: str = ""  # "left" | "right"
    pattern: str = ""  # "u" (arc, straight, arc) | "bulb" (three arcs, when the next row is nearer than 2R)
    path_x_m: list[float] = msgspec.field(default_factory=list)
    path_y_m: list[float] = msgspec.field(default_factory=list)
    path_u_px: list[float] = msgspec.field(default_factory=list)
    path_v_px: list[float] = msgspec.field(default_factory=list)
    # Added for the pilot and the fuser (issue 9), all vehicle frame at stamp_ns like the path:
    # held: the path is a plan from an earlier frame re-expressed at this frame's pose through
    # `state` (the row end has left the view, or is within commit_m), not re-planned from this frame.
    held: bool = False
    # turn_start_m: arc length along path_x_m/path_y_m where the path leaves the followed row's
    # centre line by more than 0.10 m (where the turn starts; the pilot may compute its own).
    turn_start_m: float | None = None
    # next_row_x_m, next_row_y_m: where the next row's centre line meets the headland line;
    # next_row_heading_rad: the direction the rover drives in it (about pi: back the other way);
    # next_row_offset_m: the lateral step from the followed row to the next one, + left (turn side
    # times row_spacing_m), what the fuser shifts its guidance line by after the turn.
    next_row_x_m: float | None = None
    next_row_y_m: float | None = None
    next_row_heading_rad: float | None = None
    next_row_offset_m: Offset | None = None
    # The turn path in WGS84 (the same points as path_x_m/path_y_m, through the fuser's `state` at
    # this stamp; empty without one): for the map (a recording's `headland/path`, foxglove.GeoJSON).
    path_lat_deg: list[Latitude] = msgspec.field(default_factory=list)
    path_lon_deg: list[Longitude] = msgspec.field(default_factory=list)
