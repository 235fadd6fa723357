"""follow "rows" through a headland turn: vision lines seen while the vehicle heads against the
followed line (back in the rows before the pilot counts the turn) must not be fused.

Scenario (a closed-form truth): the vehicle drives along y = 0 (rows exactly on the AB line, row
spacing 0.9 m) at 0.83 m/s for 20 s with RTK, HDT and vision; then, back in the rows, it drives
onto y = -1.8 (the pass two rows over) heading west 8.6 deg off it for 3 s, seeing that pass's
centre line (its angle reported within +-90 deg, as a detector does) before the pilot's turn count
goes up, and then along it. The
rows' angle to the line stays 0 and the published xte on the new pass stays the vehicle's true 0.

Before the fix (every line fused) the adaptive filter, in `rowpilot eval guidance --turn --follow
rows`, turned a_rows by 2.85 rad and the pilot stopped on the xte sigma; that closed-loop case is
tests/nodes/pilot/test_turn.py's (this synthetic one passes before the fix too: only its
counter would fail).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.fuser import fuser
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(31.4667, -83.5167, 110.0)
NS = 1_000_000_000
V = 0.83


def _line(y, yaw, y_line):
    """The line y = y_line (along east) in the vehicle frame: (y0 where it crosses the vehicle's
    y axis, its angle folded into +-90 deg, as a detector reports a line)."""
    phi = math.remainder(-yaw, math.pi)
    return (y_line - y) / math.cos(yaw), phi


def _step(st, p, rng, t, x, y, yaw, turns, y_line=0.0):
    ns = int(round(t * NS))
    st = fuser.on_command(st, fuser.CommandObs(ns, V, 0.0, turns), p)
    lat, lon, _ = DATUM.to_geodetic(x + rng.normal(0, 0.01), y + rng.normal(0, 0.01), 0.0)
    hdg = 0.5 * math.pi - yaw
    st, _ = fuser.on_gnss(st, fuser.GnssObs(ns, float(lat), float(lon), "rtk-fixed", sigma_east_m=0.01,
                                            sigma_north_m=0.01, speed_mps=V, course_rad=hdg, heading_rad=hdg), p)
    y0, phi = _line(y, yaw, y_line)
    st, _ = fuser.on_line(st, fuser.LineObs(ns, "rows", y0 + rng.normal(0, 0.01), phi + rng.normal(0, 0.005),
                                            0.9, 1.2), p)
    return st, fuser.output(st, ns, p)


def drive_turn(params, back_before_count_s=3.0, after_s=15.0, seed=0):
    rng = np.random.default_rng(seed)
    p = replace(params, guidance="ab", follow="rows", datum_lat_deg=DATUM.lat_deg, datum_lon_deg=DATUM.lon_deg,
                datum_alt_m=DATUM.alt_m, ab_a_lat_deg=DATUM.lat_deg, ab_a_lon_deg=DATUM.lon_deg,
                ab_b_lat_deg=DATUM.lat_deg, ab_b_lon_deg=DATUM.lon_deg + 0.01, row_spacing_m=0.9,
                sigma_vision_lateral_m=0.10, sigma_vision_heading_rad=0.10)
    st = fuser.empty(p)
    t = 0.0
    for _ in range(200):  # east along row 0
        st, _ = _step(st, p, rng, t, 1.0 + V * t, 0.0, 0.0, 0)
        t += 0.1
    x_end = 1.0 + V * t
    t_back = t + 20.0  # the turn itself (no fixes needed for this test: the filter predicts)
    outs = []
    n0 = int(back_before_count_s * 10)
    yaw_in = math.pi - 0.15  # coming out of the turn, 8.6 deg onto the new pass
    for k in range(int((back_before_count_s + after_s) * 10)):
        tk = t_back + 0.1 * k
        turns = 0 if k < n0 else 1
        if k < n0:
            s_left = V * 0.1 * (n0 - k)  # driven until the pass's centre is reached
            x, y, yaw = x_end + s_left * math.cos(yaw_in), -1.8 - s_left * math.sin(yaw_in), yaw_in
        else:
            x, y, yaw = x_end - V * 0.1 * (k - n0), -1.8, math.pi
        st, out = _step(st, p, rng, tk, x, y, yaw, turns, y_line=-1.8)
        outs.append((turns, out))
    return st, outs


def test_lines_seen_against_the_followed_line_are_not_fused_and_the_new_pass_is_followed():
    # the turn here is 20 s with no command at all (a stand-in: a real turn is commanded); the yaw
    # rate's relaxation to 0 without a command (tau_yaw_rate_free_s) would hold the yaw through it,
    # which the next test covers, so it is off here and the vision lines are what is tested
    st, outs = drive_turn(replace(FuserParams(), tau_yaw_rate_free_s=math.inf))
    after = [o for turns, o in outs if turns == 1]
    assert after[-1].line_index == -2 and after[-1].line_direction == -1
    assert abs(after[-1].row_angle_rad) < 0.02  # the rows are on the AB line
    assert max(abs(o.xte_m) for o in after[10:]) < 0.05  # the vehicle is on the new pass's centre
    assert max(o.xte_sigma_m for o in after) < 0.10
    assert st.counters.get("rows_off_heading", 0) >= 25  # the 3 s back before the count


def test_a_rows_offset_slid_by_whole_rows_is_brought_back_and_published_right():
    """The recorded run (/tmp/hl/run3, issue 8): after the wrongly fused lines the rows' offset
    state had slid by whole rows (b_rows ~ 8.2 m = 9 x 0.914 in the eval's replay); association,
    nearest row, kept the filter consistent, but the published offset sat at the 0.25 m limit and
    the pass was followed ~0.3 m off. Here: row 0 on the AB line, b_rows pushed 9 rows + 3 cm off
    mid-pass; with the wrap the published row offset is back within 5 cm in 2 s (before: 0.25)."""
    rng = np.random.default_rng(1)
    p = replace(FuserParams(), guidance="ab", follow="rows", datum_lat_deg=DATUM.lat_deg,
                datum_lon_deg=DATUM.lon_deg, datum_alt_m=DATUM.alt_m, ab_a_lat_deg=DATUM.lat_deg,
                ab_a_lon_deg=DATUM.lon_deg, ab_b_lat_deg=DATUM.lat_deg, ab_b_lon_deg=DATUM.lon_deg + 0.01,
                row_spacing_m=0.9, sigma_vision_lateral_m=0.10, sigma_vision_heading_rad=0.10)
    st = fuser.empty(p)
    t = 0.0
    for _ in range(100):
        st, _ = _step(st, p, rng, t, 1.0 + V * t, 0.0, 0.0, 0)
        t += 0.1
    x = st.est.x.copy()
    x[5] += 9 * 0.9 + 0.03  # b_rows
    st = replace(st, est=replace(st.est, x=x))
    outs = []
    for _ in range(100):
        st, out = _step(st, p, rng, t, 1.0 + V * t, 0.0, 0.0, 0)
        outs.append(out)
        t += 0.1
    assert abs(float(st.est.x[5] + st.est.x[9])) < 0.45
    assert max(abs(o.row_offset_m) for o in outs[20:]) < 0.05
    assert max(abs(o.xte_m) for o in outs[20:]) < 0.05


def test_a_run_of_refused_receiver_headings_reinitialises_the_yaw():
    # with the yaw rate held at 0 through 20 s with no command the filter is sure of a yaw the
    # vehicle left behind: the receiver's heading (HDT) is refused, epoch after epoch. Before the
    # yaw was re-initialised from such a run, the turn's end was counted with the old yaw and the
    # new pass followed the wrong way (line_direction +1)
    st, outs = drive_turn(FuserParams())
    after = [o for turns, o in outs if turns == 1]
    assert st.counters.get("yaw_resets", 0) >= 1
    assert after[-1].line_index == -2 and after[-1].line_direction == -1
    assert abs(after[-1].row_angle_rad) < 0.02
