"""The fuser's state and its inputs: plain frozen dataclasses (fuser.py and follow.py step them).

`FuserState` is passed in and handed back by every step (`st, results = fuser.on_gnss(st, obs,
params)`); GnssObs, LineObs and CommandObs are what node.py and the guidance evaluation fill from
the bus messages (`gnss/fix`, `rows`, `edge`, `steer/cmd`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser import ekf
from rowpilot.nodes.fuser.guidance import GuidanceLine


@dataclass(frozen=True)
class GnssObs:
    """One GNSS epoch (rowpilot.messages.gnss.Fix's fields). Angles in the compass convention."""

    stamp_ns: int
    lat_deg: float
    lon_deg: float
    quality: str  # one of QUALITIES
    alt_m: float | None = None
    sigma_east_m: float | None = None  # GST
    sigma_north_m: float | None = None
    speed_mps: float | None = None  # speed over ground (RMC/VTG)
    course_rad: float | None = None  # course over ground, clockwise from true north
    heading_rad: float | None = None  # HDT/THS, clockwise from true north


@dataclass(frozen=True)
class LineObs:
    """A line (row centre or crop edge) seen by the camera, in the vehicle frame at stamp_ns."""

    stamp_ns: int
    source: str  # "rows" | "edge"
    lateral_offset_m: float  # y (left +) where the line crosses the vehicle's x axis
    heading_rad: float  # the line's direction relative to the vehicle's x axis, counter-clockwise +
    confidence: float  # in [0, 1]
    seen_x_m: float = 0.0  # where ahead the camera saw it (RowsMsg.seen_x_m); 0: at the axle


@dataclass(frozen=True)
class CommandObs:
    stamp_ns: int
    speed_mps: float
    curvature_1pm: float  # + = turning left
    turns: int | None = None  # headland turns the pilot has finished (SteerCmd.turns); None: not counted
    mode: str = ""  # the pilot's mode (SteerCmd.mode): "headland" holds the rows' states (_predict_params)


@dataclass(frozen=True)
class FuserState:
    datum: Datum | None = None
    est: ekf.Estimate | None = None
    line: GuidanceLine | None = None
    first_pass: tuple = ()  # RTK-fixed positions (x, y) collected towards a first-pass line
    command: CommandObs | None = None
    last_fix_xy: tuple | None = None  # for the yaw initialisation from displacement
    yaw_known: bool = False
    gnss_rejects: int = 0
    yaw_rejects: int = 0  # consecutive refused HDT / COG yaws (a run of them re-initialises the yaw)
    gnss_refused_from: tuple | None = None  # (x, y, stamp_ns) of the first fix of the current run of refused fixes
    gnss_quality: str = "none"
    gnss_error: tuple = (0.0, math.inf)  # (sigma_m, tau_s) of the GNSS error process in force
    row: int | None = None  # the row being followed (sticky; see follow.follow_row)
    direction: int = 1  # +1: along the guidance line's direction; -1: the other way (after a headland turn)
    turns_seen: int | None = None  # the pilot's turn count last seen (None: no counted command yet)
    rows_seen: bool = False  # follow "rows" / "edge": a line of the followed source has been fused (until then the guidance line is followed)
    follow_offset_m: float = 0.0  # follow "rows": the offset of the followed line from the guidance line, as published
    follow_stamp_ns: int | None = None  # ... and when it was last moved (towards b_rows + w_rows, follow_max_slope)
    follow_locked_ns: int | None = None  # ... when a line of the followed source was first fused (follow_lock_s)
    used: tuple = ()  # ((source, stamp_ns), ...): the latest update from each source
    noise_windows: dict = field(default_factory=dict)  # adaptive noise: "rows" / "edge" / "hdt" / "cog" / "sog" -> innovation window (adaptive.py)
    vision_refused: dict = field(default_factory=dict)  # vision source -> (n, 10) its current run of refused lines
    counters: dict = field(default_factory=dict)


def counted(st: FuserState, name: str, n: int = 1) -> dict:
    c = dict(st.counters)
    c[name] = c.get(name, 0) + n
    return c


def used_at(st: FuserState, source: str, stamp_ns: int) -> tuple:
    d = dict(st.used)
    d[source] = max(stamp_ns, d.get(source, 0))
    return tuple(sorted(d.items()))
