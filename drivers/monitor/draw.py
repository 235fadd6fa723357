"""The pictures and the status line the monitor shows (no bus: messages in, image/text out)."""
from __future__ import annotations

import math

import cv2
import numpy as np

from rowpilot.geometry import project_vehicle_points

TRUTH = (80, 220, 80)  # BGR
ROWS = (0, 200, 255)
BOLLS = (255, 80, 255)
EDGE = (255, 200, 0)
PATH = (60, 60, 255)
PILOT_GONE_S = 1.0  # a newer command than this is expected (the pilot's 10 Hz, its state up to 0.5 s old)


def _polyline(img, pts, color, thickness=2):
    pts = np.asarray(pts, dtype=np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)] if len(pts) else pts
    if len(pts) >= 2:
        cv2.polylines(img, [np.round(pts).astype(np.int32)], False, color, thickness, cv2.LINE_AA)


def overlay(rgb: np.ndarray, info=None, truth=None, rows=None, bolls=None, edge=None, headland=None) -> np.ndarray:
    """The camera image with what the nodes found drawn on it (truth thin green, detections bold)."""
    img = np.ascontiguousarray(rgb.copy() if rgb.ndim == 3 else cv2.cvtColor(rgb, cv2.COLOR_GRAY2BGR))
    if info is not None and truth is not None:
        for row in truth.rows:
            if len(row.points_m) >= 2:
                uv, ok = project_vehicle_points(info, np.array(row.points_m))
                _polyline(img, uv[ok], TRUTH, 1)
    if rows is not None:
        for row in rows.rows:
            _polyline(img, np.asarray(row.polyline_px, dtype=np.float64).reshape(-1, 2), ROWS, 2)
    if bolls is not None:
        for b in bolls.bolls:
            c = (int(round(b.u_px)), int(round(b.v_px)))
            cv2.circle(img, c, 9, BOLLS, 2, cv2.LINE_AA)
            cv2.putText(img, str(b.id), (c[0] + 10, c[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, BOLLS, 1, cv2.LINE_AA)
    if edge is not None and info is not None and edge.candidates_x_m:
        uv, ok = project_vehicle_points(info, np.column_stack([edge.candidates_x_m, edge.candidates_y_m]))
        for (u, v), good in zip(uv, ok):
            if good:
                cv2.drawMarker(img, (int(u), int(v)), EDGE, cv2.MARKER_CROSS, 8, 1)
    if headland is not None:
        _polyline(img, np.stack([headland.path_u_px, headland.path_v_px], axis=1).reshape(-1, 2), PATH, 3)
    return img


def operator_text(operator) -> str | None:
    """`STOPPED: stop by ann@base at 12:03:04 (cli): fence down` while an operator's hold is in force
    (operator: an OperatorState, rowpilot.operator), else None."""
    if operator is None or operator.mode == "run" or not operator.holds:
        return None
    from rowpilot.operator import describe

    return f"{'STOPPED' if operator.mode == 'stop' else 'PAUSED'}: {describe(operator.holds[-1])}" + (
        f" (+{len(operator.holds) - 1} more)" if len(operator.holds) > 1 else "")


def banner(img: np.ndarray, operator) -> np.ndarray:
    """A red (stop) or amber (pause) band across the top of the picture saying who, when and why."""
    text = operator_text(operator)
    if text is None:
        return img
    h = max(24, img.shape[0] // 16)
    img[:h] = (0, 0, 200) if operator.mode == "stop" else (0, 160, 230)
    cv2.putText(img, text, (8, int(h * 0.7)), cv2.FONT_HERSHEY_SIMPLEX, h / 48, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def status_line(now_ns: int, start_ns: int, state=None, fix=None, cmd=None, truth=None, rows=None,
                bolls=None, edge=None, headland=None, operator=None) -> str:
    parts = [f"t={(now_ns - start_ns) / 1e9:7.1f}s"]
    held = operator_text(operator)
    if held is not None:
        parts.append(held)
    if truth is not None:
        parts.append(f"speed {truth.speed_mps:4.2f} m/s")
    elif state is not None:
        parts.append(f"speed {state.speed_mps:4.2f} m/s")
    parts.append(f"fix {fix.quality if fix is not None else '-'}")
    if state is not None and state.xte_m is not None:
        parts.append(f"xte {state.xte_m * 100:+5.1f} cm")
    if truth is not None and truth.centre_offset_m is not None:
        parts.append(f"(true {-truth.centre_offset_m * 100:+5.1f} cm)")
    if cmd is not None and now_ns - cmd.stamp_ns > PILOT_GONE_S * 1e9:
        # the pilot commands at 10 Hz: a command this old is from a pilot that is gone, not the steering now
        parts.append(f"steer: no pilot (last command {(now_ns - cmd.stamp_ns) / 1e9:.1f} s ago)")
    elif cmd is not None:
        parts.append(f"steer {math.degrees(cmd.steer_angle_rad):+5.1f}° {cmd.mode or ''}".rstrip())
    if rows is not None:
        parts.append(f"rows {rows.quality}")
    if bolls is not None:
        parts.append(f"bolls {len(bolls.bolls)}")
    if edge is not None:
        parts.append(f"edge {edge.state}")
    if headland is not None and getattr(headland, "detected", False):
        parts.append(f"headland {headland.distance_m:.1f} m")
    return "  ".join(parts)
