"""follow "rows" through a headland turn: while the pilot's command is in mode "headland" the rows'
wander and angle are held (no rows in the headland; the rover comes back to the row end it left).
Without the hold, 45 m driven round a turn without vision faded the learned wander away."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.fuser import fuser, model
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(31.4667, -83.5167, 110.0)
V = 0.83


def _fix(st, p, rng, t, x, y, yaw):
    ns = int(round(t * 1e9))
    lat, lon, _ = DATUM.to_geodetic(x + rng.normal(0, 0.01), y + rng.normal(0, 0.01), 0.0)
    hdg = 0.5 * math.pi - yaw
    st, _ = fuser.on_gnss(st, fuser.GnssObs(ns, float(lat), float(lon), "rtk-fixed", sigma_east_m=0.01,
                                            sigma_north_m=0.01, speed_mps=V, course_rad=hdg, heading_rad=hdg), p)
    return st


def _drive(mode):
    rng = np.random.default_rng(3)
    p = replace(FuserParams(), guidance="ab", follow="rows", datum_lat_deg=DATUM.lat_deg,
                datum_lon_deg=DATUM.lon_deg, datum_alt_m=DATUM.alt_m, ab_a_lat_deg=DATUM.lat_deg,
                ab_a_lon_deg=DATUM.lon_deg, ab_b_lat_deg=DATUM.lat_deg, ab_b_lon_deg=DATUM.lon_deg + 0.01,
                row_spacing_m=0.9)
    st, t = fuser.empty(p), 0.0
    for _ in range(300):  # 25 m east, the rows 12 cm left of the line at the end, at 4 mrad to it
        x = 1.0 + V * t
        off = 0.12 + 0.004 * (x - 1.0 - 25.0)
        st = fuser.on_command(st, fuser.CommandObs(int(t * 1e9), V, 0.0, 0, "pure-pursuit"), p)
        st = _fix(st, p, rng, t, x, 0.0, 0.0)
        st, _ = fuser.on_line(st, fuser.LineObs(int(t * 1e9), "rows", off + rng.normal(0, 0.01),
                                                0.004 + rng.normal(0, 0.005), 0.9, 1.2), p)
        t += 0.1
    before = fuser.output(st, int(t * 1e9), p).row_offset_m
    wa0 = st.est.x[[model.W_ROWS, model.A_ROWS]].copy()
    x0 = 1.0 + V * t
    R = 5.0
    for k in range(540):  # 45 m round a circle of 5 m, no rows in view
        a = V * 0.1 * k / R
        st = fuser.on_command(st, fuser.CommandObs(int(t * 1e9), V, 1 / R, 0, mode), p)
        st = _fix(st, p, rng, t, x0 + R * math.sin(a), R - R * math.cos(a), a)
        t += 0.1
    wa1 = st.est.x[[model.W_ROWS, model.A_ROWS]].copy()
    return before, fuser.output(st, int(t * 1e9), p).row_offset_m, wa0, wa1


def test_the_rows_offset_is_held_through_a_headland_turn():
    before, after, wa0, wa1 = _drive("headland")
    assert before == pytest.approx(0.12, abs=0.02)
    assert after == pytest.approx(before, abs=0.005)
    np.testing.assert_allclose(wa1, wa0, atol=2e-3)


def test_without_the_turn_mode_the_wander_fades_as_in_the_rows_without_vision():
    before, after, wa0, wa1 = _drive("pure-pursuit")
    assert abs(after - before) > 0.03
