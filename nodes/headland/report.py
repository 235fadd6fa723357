"""A detection and its turn path -> the HeadlandMsg on `headland` (no bus: node.py publishes it)."""
from __future__ import annotations

import math

import numpy as np

from rowpilot.messages.headland import HeadlandMsg
from rowpilot.nodes.headland.detect import Calib, Detection
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.nodes.headland.path import TurnPath, project_path, resample, turn_path


def plan(det: Detection, p: HeadlandParams) -> TurnPath | None:
    """The §2.5 turn for a detection (None when there is none or the path is switched off)."""
    if not det.detected or not p.publish_path or det.p_vehicle is None or det.p_vehicle[0] <= 0:
        return None
    rows = det.rows
    return turn_path((float(det.p_vehicle[0]), float(det.p_vehicle[1])),
                     rows.heading_rad if rows is not None else 0.0,
                     rows.offset_m if rows is not None else 0.0, p)


def _r(v):
    return None if v is None else float(v)


def turn_start_m(points: np.ndarray, heading_rad: float = 0.0, offset_m: float = 0.0,
                 depart_m: float = 0.10) -> float | None:
    """Arc length (m) along a path (N, 2) where it first leaves the followed row's centre line (the
    line through (0, offset_m) at heading_rad, vehicle frame) by more than depart_m; None if never."""
    if len(points) < 2:
        return None
    nrm = np.array([-np.sin(heading_rad), np.cos(heading_rad)])
    off = np.abs((points - np.array([0.0, offset_m])) @ nrm)
    # the join from the vehicle onto the row line may start off it: the turn leaves it later
    on = np.nonzero(off <= depart_m)[0]
    if on.size == 0:
        return None
    off[:on[0]] = 0.0
    i = np.nonzero(off > depart_m)[0]
    if i.size == 0:
        return None
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    return float(s[i[0]])


def to_message(stamp_ns: int, det: Detection, confirmed: bool, state: str, calib: Calib,
               p: HeadlandParams, turn: TurnPath | None = None, path_xy: np.ndarray | None = None,
               next_row: tuple[float, float, float] | None = None, start_m: float | None = None) -> HeadlandMsg:
    """HeadlandMsg for one frame. path_xy: (N, 2) vehicle-frame path to publish instead of
    turn.points (a held path re-expressed at this frame's pose: `held`), with next_row (x, y,
    heading) re-expressed the same way and start_m, the held path's turn start; the arc fields come
    from `turn`."""
    kw: dict = {}
    if turn is not None:
        kw.update(radius_m=turn.R, arc_centre_x_m=turn.centre_xy[0], arc_centre_y_m=turn.centre_xy[1],
                  arc_angle_rad=turn.alpha, turn="left" if turn.side > 0 else "right", pattern=turn.pattern,
                  next_row_offset_m=float(turn.side * p.row_spacing_m))
        nx, ny, nh = next_row if next_row is not None else (*turn.next_row_point, turn.next_row_heading)
        kw.update(next_row_x_m=float(nx), next_row_y_m=float(ny), next_row_heading_rad=math.remainder(float(nh), math.tau))
    pts = path_xy if path_xy is not None else (turn.points if turn is not None else None)
    if pts is not None and len(pts) >= 2:
        rows = det.rows
        kw.update(held=path_xy is not None,
                  turn_start_m=start_m if path_xy is not None else turn_start_m(
                      pts, rows.heading_rad if rows else 0.0, rows.offset_m if rows else 0.0))
        kw.update(path_x_m=[round(float(x), 4) for x in pts[:, 0]], path_y_m=[round(float(y), 4) for y in pts[:, 1]])
        fine = resample(pts, p.project_step_m)
        uv = project_path(np.c_[fine, np.zeros(len(fine))], calib.K, calib.D, calib.T, calib.width, calib.height)
        kw.update(path_u_px=[round(float(u), 1) for u in uv[:, 0]], path_v_px=[round(float(v), 1) for v in uv[:, 1]])
    if det.detected and confirmed:
        pv, pc = det.p_vehicle, det.p_camera
        kw.update(distance_m=_r(det.distance_m), x_m=_r(pv[0]), y_m=_r(pv[1]), z_m=_r(pv[2]),
                  camera_x_m=_r(pc[0]), camera_y_m=_r(pc[1]), camera_z_m=_r(pc[2]),
                  bbox_px=[float(v) for v in det.bbox_px] if det.bbox_px else [])
    if det.rows is not None:
        kw.update(row_heading_rad=float(det.rows.heading_rad), row_offset_m=float(det.rows.offset_m))
    reason = "" if (det.detected and confirmed) else (det.reason or "waiting for confirm_frames")
    return HeadlandMsg(stamp_ns=int(stamp_ns), detected=bool(det.detected and confirmed), state=state,
                       method=det.method, reason=reason, confidence=float(det.confidence) if confirmed else 0.0,
                       **kw)
