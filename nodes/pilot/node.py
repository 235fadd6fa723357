"""The pilot node: `state` (and `headland`) in, `steer/cmd` out at rate_hz (see README.md).

A command goes out every 1/rate_hz whether or not a state came, so a stale state turns into stop
commands (and the steer driver's own watchdog covers a dead pilot).
"""
from __future__ import annotations

import numpy as np

from rowpilot.messages.steer import SteerCmd
from rowpilot.nodes.pilot import pilot
from rowpilot.nodes.pilot.params import PilotParams as Params


def state_view(msg) -> pilot.StateView:
    return pilot.StateView(msg.stamp_ns, msg.x_east_m, msg.y_north_m, msg.yaw_rad, msg.speed_mps, msg.valid,
                           msg.xte_m, msg.heading_error_rad, msg.xte_sigma_m)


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


def to_message(cmd: pilot.Command) -> SteerCmd:
    return SteerCmd(stamp_ns=cmd.stamp_ns, steer_angle_rad=cmd.steer_angle_rad, speed_mps=cmd.speed_mps,
                    steer_on=cmd.steer_on, xte_m=cmd.xte_m, curvature_1pm=cmd.curvature_1pm, mode=cmd.mode,
                    reason=cmd.reason)


def main(node) -> None:
    params = node.params(Params)
    has_headland = "headland" in node.spec.inputs
    path, path_seq = None, None
    for now_ns in node.every(1.0 / params.rate_hz):
        msg = node.latest("state")
        if has_headland:
            h = node.latest("headland")
            if h is not None and h.seq != path_seq:
                path, path_seq = headland_path(h, msg), h.seq
        cmd = pilot.command(None if msg is None else state_view(msg), now_ns, path, params)
        node.publish("cmd", to_message(cmd))
        if cmd.reason != "ok":
            node.count(f"cmd_{cmd.reason}")
