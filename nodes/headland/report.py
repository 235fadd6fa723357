"""A detection and its turn path -> the HeadlandMsg on `headland` (no bus: node.py publishes it)."""
from __future__ import annotations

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


def to_message(stamp_ns: int, det: Detection, confirmed: bool, state: str, calib: Calib,
               p: HeadlandParams, turn: TurnPath | None = None, path_xy: np.ndarray | None = None) -> HeadlandMsg:
    """HeadlandMsg for one frame. path_xy: (N, 2) vehicle-frame path to publish instead of
    turn.points (a held path re-expressed at this frame's pose); the arc fields come from `turn`."""
    kw: dict = {}
    if turn is not None:
        kw.update(radius_m=turn.R, arc_centre_x_m=turn.centre_xy[0], arc_centre_y_m=turn.centre_xy[1],
                  arc_angle_rad=turn.alpha, turn="left" if turn.side > 0 else "right", pattern=turn.pattern)
    pts = path_xy if path_xy is not None else (turn.points if turn is not None else None)
    if pts is not None and len(pts) >= 2:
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
