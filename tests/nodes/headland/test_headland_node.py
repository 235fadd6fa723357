"""The headland node in a real launched graph: a rendered soybean camera, the node, a probe on Zenoh."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from rowpilot.messages.headland import HeadlandMsg
from rowpilot.testing import BusProbe, launch_graph

HERE = Path(__file__).resolve().parent


def test_headland_node_publishes_the_row_end_and_holds_its_turn_path_through_state(tmp_path):
    """The default-graph wiring (state: state): the row end 5 m ahead is detected and a turn planned;
    once the rover is past the line (no rows in view) the node re-publishes the same path, moved
    into the new vehicle frame through `state`, marked held, with the next row moved with it."""
    graph = textwrap.dedent("""
        namespace: rover/1
        nodes:
          - name: camera
            run: headland_scene_source
            params: {camera_distance_m: 5.0, then_distance_m: -1.0, frames_before: 20, rate_hz: 5.0, state: true}
            outputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info, state: state}
            hang_timeout_s: 300          # it renders both scenes before its first frame
          - name: headland
            run: rowpilot.nodes.headland
            inputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info, state: state}
            outputs: [headland]
    """)
    with launch_graph(graph, tmp_path, pythonpath=[HERE]) as g:
        probe = BusProbe(g.hub, g.namespace, ["headland", "node/headland/health"])
        with g.explained():
            msg = probe.wait("headland", timeout_s=120, where=lambda m: isinstance(m, HeadlandMsg) and m.detected)
            held = probe.wait("headland", timeout_s=60, where=lambda m: isinstance(m, HeadlandMsg) and m.held)
        health = probe.wait("node/headland/health", timeout_s=30, where=lambda h: h.counters.get("held", 0) >= 1)
        probe.close()
        assert g.stop() == 0, g.output()[-3000:]
    # the camera is 5.0 m before the headland line, 0.5 m ahead of the rear axle: 5.5 m; seed 002
    # §3.1.5 bounds the error at 3-7 m by 4 % of the camera's distance
    assert abs(msg.distance_m - 5.5) <= 0.04 * 5.0
    assert msg.state == "guidance" and msg.method == "geometric" and 0 < msg.confidence <= 1 and not msg.held
    assert msg.camera_z_m is not None and msg.camera_z_m > 3.0
    # the path the pilot follows: from the vehicle's origin, R >= R_min, back into a row 1.1 m over
    x, y = np.asarray(msg.path_x_m), np.asarray(msg.path_y_m)
    assert len(x) == len(y) > 50 and abs(x[0]) < 1e-6 and abs(y[0]) < 1e-6
    assert msg.radius_m == pytest.approx(5.0) and msg.pattern == "bulb"
    assert abs(abs(y[-1]) - 1.1) < 0.15 and x[-1] < msg.distance_m
    assert len(msg.path_u_px) == len(msg.path_v_px) > 10
    assert 0 <= min(msg.path_u_px) and max(msg.path_u_px) <= 639 and max(msg.path_v_px) <= 479
    # the fields for the pilot and the fuser: the turn starts past the row end (bulb: lead_m on),
    # the next row one ridge over on the turn's side, driven the other way
    assert msg.next_row_offset_m == pytest.approx(1.1 if msg.turn == "left" else -1.1)
    assert msg.next_row_y_m == pytest.approx(msg.next_row_offset_m + (msg.row_offset_m or 0.0), abs=0.15)
    assert abs(abs(msg.next_row_heading_rad) - np.pi) < 0.1
    # (lead_m = 3 m past the row end, then 0.10 m off the line on an arc of R = 5 m: within ~1 m)
    assert msg.distance_m + 3.0 < msg.turn_start_m < msg.distance_m + 3.0 + 1.5
    # held: the rover moved 6 m along x (yaw 0): the same path, 6 m nearer, not detected this frame
    assert not held.detected and held.pattern == msg.pattern and held.turn_start_m == pytest.approx(msg.turn_start_m)
    np.testing.assert_allclose(np.asarray(held.path_x_m), x - 6.0, atol=2e-3)
    np.testing.assert_allclose(np.asarray(held.path_y_m), y, atol=2e-3)
    assert held.next_row_x_m == pytest.approx(msg.next_row_x_m - 6.0, abs=2e-3)
    assert held.next_row_heading_rad == pytest.approx(msg.next_row_heading_rad, abs=1e-6)
    assert health.errors == 0 and health.processed >= 2


def test_held_path_round_trips_through_the_field_frame_and_follows_the_rover():
    from types import SimpleNamespace

    from rowpilot.nodes.headland.node import _to_enu, _to_vehicle

    P = np.c_[np.linspace(0, 8, 20), np.linspace(0, 1.1, 20) ** 2]
    s0 = SimpleNamespace(x_east_m=12.0, y_north_m=-3.0, yaw_rad=0.7)
    held = _to_enu(P, s0)
    np.testing.assert_allclose(_to_vehicle(held, s0), P, atol=1e-12)
    # 2 m further along its heading, the same path lies 2 m closer in the vehicle frame
    s1 = SimpleNamespace(x_east_m=12.0 + 2 * np.cos(0.7), y_north_m=-3.0 + 2 * np.sin(0.7), yaw_rad=0.7)
    np.testing.assert_allclose(_to_vehicle(held, s1), P - [2.0, 0.0], atol=1e-12)


def test_the_turn_is_planned_on_the_fusers_line_not_the_cameras_rows():
    """path_rows "state": with the camera's rows 2° off, the bulb still starts (lead_m = 3 m past
    the row end) on the fuser's line, 5 cm right of the rover; "camera" keeps the 2° (the paper's
    rows: 0.34 m left there), and a state without a line leaves the camera's."""
    from types import SimpleNamespace

    from rowpilot.nodes.headland.detect import Detection, RowLines
    from rowpilot.nodes.headland.node import Params, rows_from_state
    from rowpilot.nodes.headland.report import plan

    det = Detection(True, distance_m=6.0, p_vehicle=np.array([6.0, 0.0, 0.0]), rows_seen=True,
                    rows=RowLines(np.radians(2.0), 0.03, 4))

    def bulb_start_y(p, state):
        pts = plan(rows_from_state(det, state, p), p).points
        out = pts[:int(np.argmax(pts[:, 0]))]                  # the way out, not the way back
        return float(out[int(np.argmin(np.abs(out[:, 0] - 9.0))), 1])

    line = SimpleNamespace(valid=True, xte_m=0.05, heading_error_rad=0.0)
    assert bulb_start_y(Params(turn="left"), line) == pytest.approx(-0.05, abs=0.005)
    camera = bulb_start_y(Params(turn="left", path_rows="camera"), line)
    assert camera == pytest.approx(0.03 + 9.0 * np.tan(np.radians(2.0)), abs=0.01)
    no_line = SimpleNamespace(valid=True, xte_m=None, heading_error_rad=None)
    assert bulb_start_y(Params(turn="left"), no_line) == camera
