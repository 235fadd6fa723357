"""The pilot node: `state` (and `headland`) in, `steer/cmd` out at rate_hz (see README.md).

A headland path is handed to pilot.offer and the turn is held between steps (pilot.step: follow
the row until the path leaves it, then the path to its end; `turns` on the command tells the fuser
when it is done). A command goes out on every new state (polled at poll_hz) and at least every 1/rate_hz whether or
not a state came, so a stale state turns into stop commands (and the steer driver's own watchdog covers a dead pilot). A command carries the stamp of
the state it was computed from (bench/guidance.py follows a camera frame to the steering bytes by it).
"""
from __future__ import annotations

import numpy as np

from rowpilot import operator as operator_cmd
from rowpilot.messages.steer import SteerCmd
from rowpilot.nodes.pilot import boundary, pilot
from rowpilot.nodes.pilot.operator import Pause, obey
from rowpilot.nodes.pilot.params import PilotParams as Params


def state_view(msg) -> pilot.StateView:
    return pilot.StateView(msg.stamp_ns, msg.x_east_m, msg.y_north_m, msg.yaw_rad, msg.speed_mps, msg.valid,
                           msg.xte_m, msg.heading_error_rad, msg.xte_sigma_m, getattr(msg, "line_curvature_1pm", None),
                           getattr(msg, "lat_deg", None), getattr(msg, "lon_deg", None))


def headland_path(msg, state) -> pilot.Path | None:
    """A headland message's path in the vehicle frame (`path_x_m`, `path_y_m` at its stamp) -> ENU,
    through the latest state. None when the message has no path."""
    xs, ys = getattr(msg, "path_x_m", None), getattr(msg, "path_y_m", None)
    if not xs or state is None or len(xs) < 2:
        return None
    c, s = np.cos(state.yaw_rad), np.sin(state.yaw_rad)
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    xy = np.stack([state.x_east_m + c * xs - s * ys, state.y_north_m + s * xs + c * ys], axis=1)
    return pilot.Path(xy, msg.stamp_ns)


def to_message(cmd: pilot.Command, stamp_ns: int) -> SteerCmd:
    """stamp_ns: the stamp of the state the command was computed from (when its source observed
    the world, the project's time convention), or the pilot's time for a stop without a state."""
    return SteerCmd(stamp_ns=stamp_ns, steer_angle_rad=cmd.steer_angle_rad, speed_mps=cmd.speed_mps,
                    steer_on=cmd.steer_on, xte_m=cmd.xte_m, curvature_1pm=cmd.curvature_1pm, mode=cmd.mode,
                    reason=cmd.reason, turns=cmd.turns)


def rows_seen(msg) -> bool:
    """A line to follow came: a rows message of quality good or moderate, or (the harvest graph wires
    `rows: edge`) a crop edge fitted this frame (quality ok; not `low`, nor `held` from earlier)."""
    q = getattr(msg, "quality", "none")
    if hasattr(msg, "centre_offset_m"):
        return q in ("good", "moderate") and msg.centre_offset_m is not None
    return q == "ok"


def main(node) -> None:
    params = node.params(Params)
    fence = boundary.load(params.boundary, params.boundary_file)
    if fence is not None:
        node.log.info("pilot: field boundary of %d vertices; the vehicle stops before it leaves it", len(fence.xy))
    has_headland = "headland" in node.spec.inputs
    has_rows = "rows" in node.spec.inputs
    seen_xy, rows_seq = None, None  # where the rover was when the rows were last seen (ENU)
    last_reason = None
    turn, path_seq = pilot.Turn(), None
    period_ns = int(1e9 / params.rate_hz)
    last_pub_ns, last_state = None, None
    # poll fast, publish on a new state (low latency) and at least every 1/rate_hz (stale -> stop)
    poll_s = 1.0 / params.poll_hz if params.react_to_state else 1.0 / params.rate_hz
    # the operator's stop / pause (operator/cmd; nodes/pilot/operator.py), learnt from the launcher
    # before the first command: a pilot restarted after a stop comes back stopped
    operator = operator_cmd.for_node(node)
    op_mode, pause, last_speed = operator.mode, Pause(), 0.0
    for now_ns in node.every(poll_s):
        msg = node.latest("state")
        new_state = msg is not None and (msg.stamp_ns, msg.seq) != last_state
        op_changed = operator.mode != op_mode  # a command at once, not at the next period
        if not new_state and not op_changed and last_pub_ns is not None \
                and now_ns - last_pub_ns < period_ns - poll_s * 0.5e9:
            continue
        op_mode = operator.mode
        if msg is not None:
            last_state = (msg.stamp_ns, msg.seq)
        view = None if msg is None else state_view(msg)
        if has_headland:
            h = node.latest("headland")
            if h is not None and h.seq != path_seq:
                # a held path is the pending plan re-published: the pilot's copy has moved with the
                # line since (pilot.realign); a fresh plan, or a held one with nothing pending, is taken
                if not (getattr(h, "held", False) and turn.phase == "pending"):
                    turn = pilot.offer(turn, headland_path(h, msg), view, params)
                path_seq = h.seq
        rows_lost = None
        if has_rows and view is not None:
            r = node.latest("rows")
            if turn.phase != "none":
                seen_xy = pilot.crop_reach_xy(view)  # in a turn the rows are out of view by design
            elif r is not None and r.seq != rows_seq and rows_seen(r):
                # an edge line that sees the crop's end ahead: the crop goes on to there (the edge
                # node's lines stop ~6 m before it, end_margin and its end state)
                seen_xy = pilot.crop_reach_xy(view, getattr(r, "crop_end_x_m", None) or 0.0)
            if r is not None:
                rows_seq = r.seq
            if seen_xy is not None:  # before the rows are first seen the row cannot have ended
                rows_lost = pilot.rows_lost_m(seen_xy, view)
        phase = turn.phase
        turn, cmd = pilot.step(turn, view, now_ns, params, rows_lost, fence)
        if cmd.reason in ("row-end", "boundary") and cmd.reason != last_reason:
            node.log.warning("pilot: stopped: %s", "the row ended and no turn was planned (no rows for %.1f m)"
                             % rows_lost if cmd.reason == "row-end" else "the field boundary is ahead")
        last_reason = cmd.reason
        if turn.phase != phase:
            node.count(f"turn_{turn.phase}")
        fresh_state = msg is not None and cmd.reason not in ("stale", "no-state")
        cmd, pause = obey(cmd, op_mode, pause, now_ns, last_speed, params.pause_decel_mps2)
        last_speed = cmd.speed_mps
        node.publish("cmd", to_message(cmd, msg.stamp_ns if fresh_state else now_ns))
        last_pub_ns = now_ns
        if cmd.reason != "ok":
            node.count(f"cmd_{cmd.reason}")
