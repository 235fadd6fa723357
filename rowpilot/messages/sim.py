"""Messages of the sim part: the simulator's ground truth, on key `sim/truth`.

Vehicle frame x forward, y left, z up, origin on the ground under the rear axle centre; headings are
angles of a line's direction relative to the vehicle's +x, counter-clockwise positive (a row that
bends to the left ahead has a positive heading). Optional fields are None where the field kind has no
such thing (no rows on a harvest field, no crop edge on a row crop) or it is out of reach.
"""
from __future__ import annotations

import msgspec

from rowpilot.messages import Message, register


class TruthRow(msgspec.Struct, frozen=True, kw_only=True):
    """One crop row's centre line near the vehicle."""

    index: int                 # row number in the field (0 = the row with the smallest field y)
    offset_m: float            # lateral position where the row crosses the vehicle's y axis (x = 0)
    heading_rad: float         # row direction there, relative to the vehicle's +x
    points_m: list[list[float]] = msgspec.field(default_factory=list)  # [[x, y], ...] ahead, vehicle frame
    ground_z_m: float = 0.0    # height of the ground the row grows on (soybean ridge tops: 0.25 m)


class TruthBoll(msgspec.Struct, frozen=True, kw_only=True):
    """A cotton boll that the camera sees (in the image and not hidden by leaves)."""

    id: int
    x_m: float                 # boll centre, vehicle frame
    y_m: float
    z_m: float                 # height above the datum (the ground, off ridges)
    diameter_m: float
    height_above_ground_m: float
    u_px: float                # where its centre projects in the image (with distortion)
    v_px: float
    depth_m: float             # optical-frame z of its centre


@register(keys=("sim/truth",))
class Truth(Message, frozen=True):
    """Ground truth of the simulated world at `stamp_ns` (the camera frame or GNSS epoch it matches)."""

    field_kind: str            # "cotton" | "soybean" | "beet" | "harvest"
    seed: int
    difficulty: str
    # true vehicle pose in the field frame (ENU around the datum) and geodetic
    x_m: float
    y_m: float
    yaw_rad: float             # from east, counter-clockwise
    lat_deg: float
    lon_deg: float
    heading_deg: float         # true heading, clockwise from north (as NMEA HDT)
    speed_mps: float = 0.0
    steer_rad: float = 0.0     # actual steering / articulation angle
    # rows
    row_spacing_m: float | None = None
    nearest_row_offset_m: float | None = None     # lateral offset of the row nearest the origin
    nearest_row_heading_rad: float | None = None
    centre_offset_m: float | None = None          # centre line between the rows either side of the origin
    centre_heading_rad: float | None = None
    rows: list[TruthRow] = msgspec.field(default_factory=list)
    # crop edge (harvest): standing crop on the edge's left side (larger field y)
    edge_offset_m: float | None = None
    edge_heading_rad: float | None = None
    crop_state: str | None = None   # "before_crop" | "in_crop" | "after_crop" (harvest only)
    # headland line (end of the rows / of the crop)
    headland_distance_m: float | None = None      # along the vehicle's +x to the headland line
    headland_heading_rad: float | None = None     # the headland line's direction
    # bolls the camera sees
    bolls: list[TruthBoll] = msgspec.field(default_factory=list)
    camera: str | None = None       # rig the visibility refers to
    # the field's spec beyond kind, seed and difficulty: make_field(kind, seed, difficulty, crop or
    # None, **field_overrides) rebuilds it (rowpilot eval session scores a recording against it)
    crop: str = ""
    field_overrides: dict[str, float | int | str | bool] = msgspec.field(default_factory=dict)


@register(keys=("sim/pose",))  # the simulated vehicle's true state (sim_steer): recorded for rowpilot eval session
class SimPose(Message, frozen=True):
    """The simulated vehicle's true state, on `sim/pose` at the physics rate's fraction (sim_steer).

    The sim_camera and sim_gnss drivers follow it; algorithms must not read it (use `sim/truth` for
    scoring). Field frame (ENU around the datum); steer/articulation angle + = left.
    """

    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    yaw_rate_rad_s: float
    steer_rad: float
    steer_cmd_rad: float = 0.0
    steer_on: bool = False
    track_m: float | None = None  # the vehicle's wheel track (rowpilot eval session puts its wheels by it); None: VehicleParams'
