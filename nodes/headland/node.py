"""The headland node: colour + depth + calibration in, HeadlandMsg on `headland` out (seed 002).

Subscribes, decodes, calls detect / track_step / plan, publishes. With the optional `state` input
(the fuser's ENU pose) the newest planned path is held in the field frame and re-published in the
current vehicle frame after the row end has left the view, until the rover nears its end, so the
pilot can follow the whole turn (see README.md).
"""
from __future__ import annotations

import dataclasses
import math

import msgspec
import numpy as np

from rowpilot.geodesy import Datum
from rowpilot.nodes.headland.detect import Calib, HeadlandTrack, RowLines, detect, track_step
from rowpilot.nodes.headland.params import HeadlandParams as Params
from rowpilot.nodes.headland.report import plan, to_message, turn_start_m

__all__ = ["Params", "main"]


def _to_enu(pts, s):
    c, n = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    return np.stack([s.x_east_m + c * pts[:, 0] - n * pts[:, 1], s.y_north_m + n * pts[:, 0] + c * pts[:, 1]], 1)


def _to_vehicle(xy, s):
    c, n = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    d = xy - np.array([s.x_east_m, s.y_north_m])
    return np.stack([c * d[:, 0] + n * d[:, 1], -n * d[:, 0] + c * d[:, 1]], 1)


def with_wgs84_path(msg, state):
    """The message with its path also in WGS84 (path_lat_deg / path_lon_deg, for the map), through
    the fuser's pose and datum; unchanged without a path or a state."""
    if state is None or len(msg.path_x_m) < 2:
        return msg
    enu = _to_enu(np.column_stack([msg.path_x_m, msg.path_y_m]), state)
    datum = Datum(state.datum_lat_deg, state.datum_lon_deg, state.datum_alt_m)
    lat, lon, _ = datum.to_geodetic(enu[:, 0], enu[:, 1], np.zeros(len(enu)))
    return msgspec.structs.replace(msg, path_lat_deg=[float(v) for v in lat], path_lon_deg=[float(v) for v in lon])


def rows_from_state(det, state, p: Params):
    """`path_rows: state`: the detection with its rows replaced by the fuser's followed line in the
    vehicle frame (heading -heading_error, crossing the y axis at -xte / cos(heading_error)), so the
    turn is planned on the line the rover follows; unchanged without a usable line."""
    if p.path_rows != "state" or state is None or not getattr(state, "valid", False):
        return det
    he, xte = getattr(state, "heading_error_rad", None), getattr(state, "xte_m", None)
    if he is None or xte is None or abs(he) > math.radians(30):
        return det
    rows = det.rows
    return dataclasses.replace(det, rows=RowLines(-he, -xte / math.cos(he), rows.n if rows else 0,
                                                  rows.centres_m if rows else ()))


def turn_params(p: Params, state) -> Params:
    """`turn: alternate-left|right`: that side while the fuser's line is driven along its direction
    (line_direction +1), the other side after a turn, so the passes step across the field."""
    if not p.turn.startswith("alternate-"):
        return p
    side = p.turn.removeprefix("alternate-")
    if state is not None and getattr(state, "line_direction", 1) < 0:
        side = "right" if side == "left" else "left"
    return dataclasses.replace(p, turn=side)


def main(node) -> None:
    p = node.params(Params)
    if p.detector == "onnx":
        from rowpilot.nodes.headland.onnx_detect import OnnxDetector

        onnx = OnnxDetector(p)
        run = onnx.detect
    else:
        run = lambda bgr, depth, calib: detect(bgr, depth, calib, p)  # noqa: E731
    info = node.wait_for("info")
    if info is None:
        return
    has_state = "state" in node.spec.inputs
    track, held, held_turn, held_point, held_next, held_start = HeadlandTrack.empty(), None, None, None, None, None
    for rgb, depth in node.synced("rgb", "depth", slop_ns=5_000_000):
        info = node.latest("info") or info
        calib = Calib.from_info(info)
        det = run(rgb.data, depth.data, calib)
        state = node.latest("state") if has_state else None
        det = rows_from_state(det, state, p)
        # where the headland line crosses the vehicle's axis, in the field frame: confirmed only
        # where it stays put over frames (confirm_m)
        end_xy = _to_enu(np.array([[det.distance_m, 0.0]]), state)[0] if state is not None and det.detected else None
        track, confirmed = track_step(track, det, p, end_xy)
        committed = held is not None and det.detected and det.distance_m < p.commit_m
        if state is not None and held is not None and det.detected:
            # during the turn the camera sweeps over row ends; only the same headland may re-plan
            here = _to_enu(det.p_vehicle[None, :2], state)[0]
            committed = committed or np.hypot(*(here - held_point)) > p.agree_m * 2
        turn = plan(det, turn_params(p, state)) if confirmed and not (state is not None and committed) else None
        path_xy, next_row, start_m = None, None, None
        if state is not None and turn is not None:
            held, held_turn = _to_enu(turn.points, state), turn
            held_point = _to_enu(det.p_vehicle[None, :2], state)[0]
            held_next = (_to_enu(np.array([turn.next_row_point]), state)[0], turn.next_row_heading + state.yaw_rad)
            rl = det.rows
            held_start = turn_start_m(turn.points, rl.heading_rad if rl else 0.0, rl.offset_m if rl else 0.0)
        elif state is not None and held is not None:
            path_xy = _to_vehicle(held, state)
            if np.hypot(*path_xy[-1]) < 2 * p.path_step_m + 0.5:
                held, held_turn, path_xy = None, None, None   # the turn is done
            else:
                turn = held_turn
                nxt = _to_vehicle(held_next[0][None, :], state)[0]
                next_row = (float(nxt[0]), float(nxt[1]), math.remainder(held_next[1] - state.yaw_rad, math.tau))
                start_m = held_start
        node.count("detected" if det.detected else "not_detected")
        if path_xy is not None:
            node.count("held")
        msg = to_message(rgb.stamp_ns, det, confirmed, track.machine.state, calib, p, turn, path_xy, next_row, start_m)
        node.publish("headland", with_wgs84_path(msg, state))
