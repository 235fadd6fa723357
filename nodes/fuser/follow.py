"""Which row the fuser follows, and the line it publishes for the pilot to steer by.

* Sticky rows: the row being followed stays while the estimate is within `row_switch_m` of it
  (`follow_row`), so a position that wanders in an RTK outage does not hand the pilot the next row.
* Headland turns (issue 9): the pilot counts the turns it has finished in its commands
  (`SteerCmd.turns`). When that count goes up the fuser follows the row nearest to its estimate
  (after a turn into the next row: the adjacent row, +-row_spacing_m on the side the path ended
  on, which the sticky `row_switch_m` would otherwise refuse) in the vehicle's direction of travel:
  a rover that came back the other way gets the line reversed (`direction` -1), so xte (+ = left of
  the line as driven) and the heading error are its own again, and the vision offsets, measured to
  the left of the line, change sign with it (`end_turn`).
* follow "rows" / "edge": the published line is the guidance row shifted by the filter's row (or
  edge) offset, moved towards it at most follow_max_slope per metre driven (`follow_offset`), the
  part of a correction the vehicle's position shares carried at once (`follow_marks`,
  `carry_follow`).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from rowpilot.nodes.fuser import ekf, model
from rowpilot.nodes.fuser.params import FuserParams
from rowpilot.nodes.fuser.state import FuserState, counted


def end_turn(st: FuserState, params: FuserParams) -> FuserState:
    """A headland turn is done: follow the row nearest to the estimate, in the direction the vehicle
    now drives. When the direction flips, the vision offsets (left of the line as driven) flip sign
    with it. Counted as `turns` (and `direction_flips`)."""
    if st.line is None or st.est is None:
        return replace(st, counters=counted(st, "turns"))
    x = st.est.x
    _, yaw0 = st.line.tangent(x[:2])
    direction = 1 if math.cos(float(x[model.PSI]) - yaw0) >= 0.0 else -1
    counters = counted(st, "turns")
    est = st.est
    if direction != st.direction:
        J = np.ones(model.NX)
        J[[model.B_ROWS, model.B_EDGE, model.W_ROWS]] = -1.0  # the rows' angle to the line: unchanged
        est = replace(est, x=est.x * J, P=est.P * np.outer(J, J))
        # the offsets (and so the refused lines' innovations) change sign: a run of refused lines
        # collected before the turn is no evidence after it
        # the vision innovation windows likewise (their lateral innovations change sign)
        windows = {k: v for k, v in st.noise_windows.items() if k not in ("rows", "edge")}
        st = replace(st, counters=counters, follow_offset_m=-st.follow_offset_m, vision_refused={},
                     noise_windows=windows)
        counters = counted(st, "direction_flips")
    return replace(st, est=est, row=st.line.nearest_row(x[:2]), direction=direction, counters=counters)


def row_line(st: FuserState, k: int, p_xy) -> tuple[np.ndarray, float]:
    """Row k near p as a straight line (a point on it, its direction as driven)."""
    origin, yaw = st.line.row_line(k, p_xy)
    return origin, (float(yaw) if st.direction > 0 else float(model.wrap(yaw + math.pi)))


def follow_marks(st: FuserState, params: FuserParams) -> tuple[float, float] | None:
    """follow "rows" (follow_carry "common"), before an update: (the rows' offset from the guidance
    line, the vehicle's), both as driven; None when nothing is carried."""
    if params.follow_carry != "common" or params.follow == "line" or not st.rows_seen or st.est is None \
            or st.line is None:
        return None
    return follow_target(st, params)[0], st.direction * st.line.offset_of(st.est.x[:2])


def carry_follow(st: FuserState, marks: tuple[float, float] | None, params: FuserParams) -> FuserState:
    """follow "rows", after an update: the part of the rows' offset change that the vehicle's
    position shares (same sign, the smaller of the two) moves the published offset at once. A fix
    or a line that moves the position and, through the correlation vision built, the rows with it
    re-expresses the same row in corrected coordinates: the distance to it is unchanged, and
    rate-limiting that shift (follow_max_slope, meant for vision locking on, when the rows move and
    the vehicle does not) made the published xte step by the position's correction, 2.4 cm when
    RTK came back after an outage. Only what changes the distance to the row is rate-limited."""
    if marks is None or st.est is None:
        return st
    now = follow_marks(st, params)
    if now is None:
        return st
    d_rows, d_vehicle = now[0] - marks[0], now[1] - marks[1]
    if d_rows * d_vehicle <= 0.0:
        return st
    common = math.copysign(min(abs(d_rows), abs(d_vehicle)), d_rows)
    m = params.follow_max_offset_m
    return replace(st, follow_offset_m=float(np.clip(st.follow_offset_m + common, -m, m)))


def follow_row(st: FuserState, params: FuserParams) -> FuserState:
    """Keep following the same row while the estimate stays within `row_switch_m` of it: a position
    that wanders in an RTK outage must not hand the pilot the neighbouring row."""
    if st.line is None or st.est is None:
        return st
    k_near = st.line.nearest_row(st.est.x[:2])
    if st.row is None:
        return replace(st, row=k_near)
    if abs(st.line.offset_of(st.est.x[:2]) - st.row * st.line.spacing_m) > params.row_switch_m:
        return replace(st, row=k_near, counters=counted(st, "row_switches"))
    return st


def followed_index(params: FuserParams):
    """The bias index of the followed source (its line carries the wander and angle states, model.py):
    B_ROWS with follow "rows", B_EDGE with "edge", False with "line"."""
    return {"rows": model.B_ROWS, "edge": model.B_EDGE}.get(params.follow, False)


def wrap_rows_offset(est: ekf.Estimate, spacing_m: float, follow_rows) -> ekf.Estimate:
    """The rows' offset state (b_rows, + w_rows with follow "rows") brought within half a row
    spacing of the guidance row by whole spacings taken off b_rows. The rows repeat every spacing
    and a line is associated with the nearest of them, so the filter is the same either way; but
    the published offset is limited to follow_max_offset_m, and an offset that had slid by whole
    rows (8.2 m = 9 rows, after a wrongly fused line turned a_rows by 2.6 rad before a headland
    turn's flip) was published as the limit: the next pass followed 0.25 m off its row centre."""
    if spacing_m <= 0.0:
        return est
    off = float(model._row_offset(est.x, model.B_ROWS, follow_rows)[0])
    n = round(off / spacing_m)
    if n == 0:
        return est
    x = est.x.copy()
    x[model.B_ROWS] -= n * spacing_m
    return replace(est, x=x)


def follow_target(st: FuserState, params: FuserParams) -> tuple[float, float]:
    """(offset m, angle rad) of the crop row centre from the guidance line, as driven, by the
    filter: (b_rows + w_rows, a_rows) with follow "rows" once a rows line has been fused, else (0, 0);
    the offset within +-follow_max_offset_m of the line, widened (follow_carry "common") by twice the
    position's 1-sigma across it: in an outage the line itself is only known that well, and a
    limit narrower than that would hold the rover off the rows it sees by the position's error
    (and hand the pilot a step when RTK came back)."""
    if params.follow == "line" or not st.rows_seen or st.est is None:
        return 0.0, 0.0
    x = st.est.x
    m = params.follow_max_offset_m
    if params.follow_carry == "common" and st.line is not None:
        _, yaw = st.line.tangent(x[:2])
        n = np.array([-math.sin(yaw), math.cos(yaw)])
        m += 2.0 * math.sqrt(max(float(n @ st.est.P[:2, :2] @ n), 0.0))
    b = followed_index(params)
    # follow "edge": the line edge_offset_m beside the edge (the working width), as driven
    off = x[b] + x[model.W_ROWS] - (st.direction * params.edge_offset_m if b == model.B_EDGE else 0.0)
    return float(np.clip(off, -m, m)), float(x[model.A_ROWS])


def follow_offset(st: FuserState, stamp_ns: int, params: FuserParams) -> float:
    """The followed line's offset at stamp_ns: the published one moved towards the filter's row
    offset by at most follow_max_slope x the distance driven since (at least 0.2 m/s), so the
    xte the pilot steers by never jumps when vision comes back. Except for follow_lock_s after the
    first lock-on: until then the rover followed nothing but the guidance line, and limiting the
    move onto rows 35 cm beside it steered the rover towards the plants for 4 m (hard cotton)."""
    target, _ = follow_target(st, params)
    if st.follow_stamp_ns is None or st.est is None:
        return st.follow_offset_m
    if st.follow_locked_ns is not None and stamp_ns - st.follow_locked_ns <= params.follow_lock_s * 1e9:
        return target
    dt = max(0.0, (stamp_ns - st.follow_stamp_ns) * 1e-9)
    step = params.follow_max_slope * max(abs(float(st.est.x[model.V])), 0.2) * dt
    return float(st.follow_offset_m + np.clip(target - st.follow_offset_m, -step, step))


def advance_follow(st: FuserState, params: FuserParams) -> FuserState:
    """Move the published offset towards the filter's (see follow_offset) up to the estimate's time."""
    if params.follow == "line" or st.est is None:
        return st
    t = st.est.stamp_ns
    if st.follow_stamp_ns is None:
        return replace(st, follow_stamp_ns=t)
    if t <= st.follow_stamp_ns:
        return st
    return replace(st, follow_offset_m=follow_offset(st, t, params), follow_stamp_ns=t)
