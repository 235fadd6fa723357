"""Headland turns on the pilot side (issue 9): the row is followed until the path leaves it, the
path is held through the turn whatever its age, the turn is counted when done, the fuser moves its
line to the row the rover came into (turned round), and in closed loop the rover ends in the next
row heading the other way."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.fuser import fuser, model
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams
from rowpilot.nodes.pilot import pilot
from rowpilot.nodes.pilot.params import PilotParams

NS = 1_000_000_000
D = 1.1  # the next row, to the left


def _u_path(x_turn=10.0):
    """Straight along y = 0 to x_turn, a half circle to the left into y = D, then back along it."""
    s = np.arange(0.0, x_turn, 0.1)
    a = np.linspace(-math.pi / 2, math.pi / 2, 120)
    # a circle of radius D/2 is too tight to drive; what matters here is only the geometry
    arc = np.stack([x_turn + (D / 2) * np.cos(a), D / 2 + (D / 2) * np.sin(a)], 1)
    back = np.stack([np.arange(x_turn, x_turn - 8.0, -0.1), np.full(80, D)], 1)
    return np.vstack([np.stack([s, np.zeros_like(s)], 1), arc, back])


def _view(t_s, x, y, yaw, xte, herr):
    return pilot.StateView(int(t_s * NS), x, y, yaw, 0.83, True, xte, herr, 0.01)


def test_row_is_followed_until_the_path_leaves_it_then_the_path_is_held_through_the_turn():
    p = PilotParams()
    xy = _u_path()
    turn = pilot.offer(pilot.Turn(), pilot.Path(xy, 0), _view(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), p)
    assert turn.phase == "pending"
    assert turn.start_m == pytest.approx(10.0 + (D / 2) * math.acos(1 - 2 * p.headland_depart_m / D), abs=0.15)
    # 2 cm right of the row, 6 m before the turn: the row law (not the path), pure pursuit
    turn, cmd = pilot.step(turn, _view(1.0, 4.0, -0.02, 0.0, -0.02, 0.0), 1 * NS, p)
    assert turn.phase == "pending" and cmd.mode == "pure-pursuit" and cmd.steer_angle_rad > 0
    # 5 s later (older than headland_stale_s, but within headland_hold_m of the turn): still held,
    # and within the look-ahead of the turn's start: the path
    turn, cmd = pilot.step(turn, _view(5.0, 8.0, 0.0, 0.0, 0.0, 0.0), 5 * NS, p)
    assert turn.phase == "active" and cmd.mode == "headland" and cmd.steer_angle_rad > 0
    # paths published during the turn are ignored
    other = pilot.Path(xy + np.array([0.0, 3.0]), 6 * NS)
    assert pilot.offer(turn, other, _view(6.0, 10.5, 0.5, 1.5, 0.5, 1.5), p) is turn
    # on the way back, 30 s after the path was published, the old line behind (heading error pi)
    turn, cmd = pilot.step(turn, _view(30.0, 4.0, D, math.pi, D, math.pi), 30 * NS, p)
    assert cmd.mode == "headland" and turn.phase == "active" and cmd.turns == 0
    # within turn_end_m of the path's end: done, counted; still on the path until the fuser turns its line
    turn, cmd = pilot.step(turn, _view(31.0, 10.0 - 8.0 + 0.5, D, math.pi, D, math.pi), 31 * NS, p)
    assert turn.phase == "ending" and cmd.turns == 1 and cmd.mode == "headland"
    # a held path re-published after the turn is not taken again
    assert pilot.offer(turn, pilot.Path(xy, 31 * NS), _view(31.0, 2.5, D, math.pi, 0.0, 0.0), p) is turn
    # the fuser's line is ahead again: follow the row
    turn, cmd = pilot.step(turn, _view(31.1, 2.4, D, math.pi, 0.01, 0.0), int(31.1 * NS), p)
    assert turn.phase == "none" and cmd.mode == "pure-pursuit" and cmd.turns == 1
    done = pilot.offer(pilot.Turn(turns=1), pilot.Path(xy, 31 * NS), _view(31.0, 2.5, D, math.pi, 0.0, 0.0), p)
    assert done.phase == "none"


def test_far_pending_path_goes_stale_and_without_the_fuser_the_rover_stops_at_the_extension_end():
    p = PilotParams()
    xy = _u_path(x_turn=30.0)
    turn = pilot.offer(pilot.Turn(), pilot.Path(xy, 0), _view(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), p)
    turn, cmd = pilot.step(turn, _view(3.0, 2.0, 0.0, 0.0, 0.0, 0.0), 3 * NS, p)  # 28 m ahead, 3 s old
    assert turn.phase == "none" and cmd.mode == "pure-pursuit"
    # a turn ended but the state never turns its line round: stop at the end of the extension
    turn = replace(pilot.offer(pilot.Turn(), pilot.Path(_u_path(), 0), _view(0, 0, 0, 0, 0, 0), p), active=True)
    x_end = 2.1 - p.turn_extend_m  # the published path ends at x = 2.1, its extension 10 m on
    turn, cmd = pilot.step(turn, _view(40.0, x_end + 0.1, D, math.pi, D, math.pi), 40 * NS, p)
    assert cmd.mode == "stop" and cmd.reason == "path-end" and cmd.turns == 1
    turn, cmd = pilot.step(turn, _view(41.0, x_end + 0.1, D, math.pi, D, math.pi), 41 * NS, p)
    assert cmd.reason == "path-end" and turn.phase == "ending"  # and stays stopped (no fighting back)


def test_fuser_moves_its_line_to_the_next_row_and_turns_it_round_when_the_turn_count_goes_up():
    fp = FuserParams(guidance="map", row_spacing_m=D)
    line = GuidanceLine((0.0, 0.0), 0.0, D, "ab")
    P = np.diag([1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-4, 1e-2, 1e-4, 1e-4, 0.0, 0.0])
    # 2 cm right of row 1 driven west (left of it as mapped), rows offset learned at +3 cm
    x = np.array([5.0, D - 0.02, math.pi, 0.83, 0.0, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0])
    from rowpilot.nodes.fuser import ekf

    st = replace(fuser.empty(fp), datum=Datum(31.4667, -83.5167, 0.0), est=ekf.Estimate(x, P, 0), line=line,
                 yaw_known=True, row=0, gnss_quality="rtk-fixed")
    st = fuser.on_command(st, fuser.CommandObs(0, 0.83, 0.0, 0), fp)
    before = fuser.output(st, 0, fp)
    assert before.line_index == 0 and abs(before.heading_error_rad) == pytest.approx(math.pi, abs=1e-9)
    st = fuser.on_command(st, fuser.CommandObs(1, 0.83, 0.0, 1), fp)
    out = fuser.output(st, 1, fp)
    assert (out.line_index, out.line_direction) == (1, -1)
    assert out.xte_m == pytest.approx(0.02, abs=1e-3)  # 2 cm north = the left of the line driven west
    assert abs(out.heading_error_rad) < 1e-6
    assert st.est.x[model.B_ROWS] == pytest.approx(-0.03)  # left of the line as driven
    assert st.counters["turns"] == 1 and st.counters["direction_flips"] == 1
    # the camera sees row 1's centre line 3 cm further: y0 = -(xte - b) = -0.05 -> accepted, not gated
    st2, res = fuser.on_line(st, fuser.LineObs(1, "rows", -0.05, 0.0, 1.0), fp)
    assert res is not None and res.accepted
    # a repeated count does nothing; the first count a fuser sees is only its baseline
    assert fuser.on_command(st, fuser.CommandObs(2, 0.83, 0.0, 1), fp).row == 1
    fresh = replace(st, turns_seen=None, row=0)
    assert fuser.on_command(fresh, fuser.CommandObs(2, 0.83, 0.0, 5), fp).row == 0


def test_closed_loop_turn_ends_in_the_next_row_heading_the_other_way():
    from rowpilot.evals.turn import TurnScenario, run_turn

    r = run_turn(TurnScenario(seed=0, headland="truth", after_m=6.0, frame_period_s=1.0))
    assert r.turns == 1 and r.direction == -1 and abs(r.line_index) == 1, r.log
    assert abs(r.end_xte_cm) < 10.0 and r.end_rms_cm < 10.0  # issue 9: within 10 cm of the row's centre
    assert abs(r.end_heading_deg) < 3.0
    # without the turn count the fuser keeps the old row: the pilot stops instead of fighting back
    old = run_turn(TurnScenario(seed=0, headland="truth", after_m=20.0, frame_period_s=1.0, count_turns=False))
    assert old.direction == 1 and any("stopped (path-end)" in line for line in old.log), old.log


def test_follow_rows_turn_on_cotton_keeps_the_new_pass():
    """`eval guidance --turn --follow rows` (the default graph's fuser on cotton, the right turn into
    the pass two rows over): before the fuser stopped fusing lines seen against the followed line
    (vision_max_angle_rad), the lines seen back in the rows before the turn was counted turned the
    rows' angle by 2.85 rad and the pilot stopped on the xte sigma (window NaN, direction +1)."""
    from dataclasses import replace as _replace

    from rowpilot.nodes.fuser.params import FuserParams as _FP
    from rowpilot.evals import turn as _te

    fp = _replace(_FP(), follow="rows", sigma_vision_lateral_m=0.10, sigma_vision_heading_rad=0.10)
    r = _te.run_turn(_te.follow_rows_scenario(), fuser_params=fp)
    assert r.turns == 1 and r.line_index == -2 and r.direction == -1
    assert r.window_rms_cm < 6.0 and r.window_max_cm < 10.0  # 3.9 / 6.8 cm (seed 0)


def test_realign_moves_a_path_rigidly_from_one_line_to_another():
    from rowpilot.nodes.pilot.pilot import arc_lengths, realign

    xy = np.array([[0.0, 0.0], [4.0, 0.0], [6.0, 1.0], [6.0, 3.0]])
    new = (10.0, 5.0, np.radians(30.0))
    out = realign(xy, (0.0, 0.0, 0.0), new)
    np.testing.assert_allclose(arc_lengths(out), arc_lengths(xy), atol=1e-12)        # rigid
    u, n = np.array([np.cos(new[2]), np.sin(new[2])]), np.array([-np.sin(new[2]), np.cos(new[2])])
    foot = np.array(new[:2]) + (-np.array(new[:2])) @ u * u                         # old point's foot on new
    np.testing.assert_allclose((out - foot) @ u, xy[:, 0], atol=1e-12)               # along the line, as before
    np.testing.assert_allclose((out - foot) @ n, xy[:, 1], atol=1e-12)               # across it, as before


def test_a_pending_turn_follows_the_line_as_it_turns_with_curving_rows():
    """Offered on a line heading east; 6 m on the fuser's line heads 3° left (the rows curve): the
    held path turns with it, so it still leaves the line 1 m past its straight part, on the line
    (the old, straight path would start its turn 20 cm beside it), and its end keeps its place across."""
    import dataclasses
    from rowpilot.nodes.pilot import pilot
    from rowpilot.nodes.pilot.params import PilotParams

    p = dataclasses.replace(PilotParams(), turn_extend_m=0.0)
    xs = np.arange(0.0, 10.0, 0.1)
    a = np.linspace(0, np.pi, 30)
    xy = np.vstack([np.stack([xs, np.zeros_like(xs)], 1), np.stack([10 + 3 * np.sin(a), 3 - 3 * np.cos(a)], 1)])
    v0 = pilot.StateView(0, 0.0, 0.0, 0.0, 0.8, True, 0.0, 0.0, 0.01, 0.0)
    turn = pilot.offer(pilot.Turn(), pilot.Path(xy, 0), v0, p)
    th = np.radians(3.0)
    v1 = pilot.StateView(1, 6.0, 0.0, 0.0, 0.8, True, 0.0, -th, 0.01, 0.0)   # on the line, which now heads 3° left
    turn, cmd = pilot.step(turn, v1, 1, p)
    assert cmd.mode != "headland" and turn.phase == "pending"
    line = pilot.followed_line(v1)
    n = np.array([-np.sin(line[2]), np.cos(line[2])])
    off = np.abs((turn.path.xy - line[:2]) @ n)
    assert pilot.departure_m(turn.path.xy, v1, p.headland_depart_m) == pytest.approx(turn.start_m, abs=0.15)
    assert np.max(off[turn.path.xy @ [np.cos(th), np.sin(th)] < 9.5]) < 0.02       # the straight part on the new line
    off_old = np.abs((xy - line[:2]) @ n)
    assert off_old[np.argmin(np.abs(xy[:, 0] - 10.0))] > 0.2     # the old path would turn 20 cm off the line


def test_the_turn_starts_where_the_path_leaves_the_line_not_where_its_run_up_strays_from_it():
    """Hard seed 10's last pass: the path starts at the vehicle, 6 cm off its line and 3° off its
    heading, runs on for 10 m (12 cm off the line 2.5 m on) and then turns: the turn starts
    near 10 m, not 1.1 m on (which stopped the last pass 5 m before the row end)."""
    from rowpilot.nodes.pilot import pilot

    th = np.radians(-3.0)
    s = np.arange(0.0, 10.0, 0.1)
    # the recorded path's offsets from the line, every 2.5 m
    run_up = np.stack([s, np.interp(s, [0, 2.5, 5, 7.5, 10], [-0.061, -0.120, -0.088, -0.027, 0.009])], 1)
    a = np.linspace(0, np.pi, 30)
    end = run_up[-1]
    turn = np.stack([end[0] + 3 * np.sin(a), end[1] + 3 - 3 * np.cos(a)], 1)
    xy = np.vstack([run_up, turn])
    view = pilot.StateView(0, 0.0, -0.06, th, 0.8, True, -0.06, th, 0.01, 0.0)   # the line: y = 0, heading east
    start = pilot.departure_m(xy, view, 0.10)
    assert 9.5 < start < 11.5   # the arc parts 10 cm from the line 0.8 m into it
    assert pilot.departure_m(xy[:60], view, 0.10) == pytest.approx(pilot.arc_lengths(xy[:60])[-1])  # no turn: never leaves
