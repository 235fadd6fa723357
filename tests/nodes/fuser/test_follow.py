"""follow "rows" vs "line": rows that wander off a straight AB line, seen by the camera, with RTK.

Truth: the vehicle drives exactly on a crop row y_r(x) = 0.10 + 0.05 sin(2 pi x / 40) at 0.83 m/s
(heading along the row), an AB line along y = 0. The camera sees the row under the vehicle (y0 =
0, phi = 0, with 1 cm noise); the GNSS fixes are RTK with 1 cm noise and HDT. So the true
distance to the row centre is 0 and the distance to the AB line is y_r(x): follow "rows" must
publish the first, follow "line" the second (today's behaviour), without jumps when vision drops
out and comes back.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(31.4667, -83.5167, 110.0)
NS = 1_000_000_000
V = 0.83


def row_y(x):
    return 0.10 + 0.05 * np.sin(2 * np.pi * x / 40.0)


def row_slope(x):
    return 0.05 * 2 * np.pi / 40.0 * np.cos(2 * np.pi * x / 40.0)


def drive(drive_ab, params, seconds=40.0, vision=lambda t: True, seed=0, row_y=row_y, row_slope=row_slope):
    """10 Hz GNSS and vision, a command every step; returns [(t, Output, true row offset m)]."""
    def lines(t, rng):
        return [("rows", rng.normal(0, 0.01), rng.normal(0, 0.005))] if vision(t) else []
    return drive_ab(params, DATUM, row_y, row_slope, lines, seconds, seed, V, row_spacing_m=0.9)


def test_follow_rows_publishes_the_distance_to_the_row_and_line_the_distance_to_the_ab_line(drive_ab):
    rows = drive(drive_ab, FuserParams(follow="rows"))
    line = drive(drive_ab, FuserParams(follow="line"))
    late = [i for i, (t, _, _) in enumerate(rows) if t > 15.0]
    xte_rows = np.array([rows[i][1].xte_m for i in late])
    xte_line = np.array([line[i][1].xte_m for i in late])
    y_true = np.array([rows[i][2] for i in late])
    assert np.sqrt(np.mean(xte_rows**2)) < 0.02  # on the row: 0
    assert np.sqrt(np.mean((xte_line - y_true) ** 2)) < 0.04  # off the AB line by y_r (vision pulls it a little)
    assert np.min(np.abs(xte_line)) > 0.04
    o = rows[late[-1]][1]
    assert o.follow == "rows" and abs(o.row_offset_m - y_true[-1]) < 0.02
    assert abs(o.line_xte_m - y_true[-1]) < 0.02
    assert abs(o.heading_error_rad) < 0.01  # the vehicle runs along the row, not the AB line
    assert line[late[-1]][1].row_offset_m is None and line[late[-1]][1].line_xte_m == line[late[-1]][1].xte_m


def test_follow_rows_goes_straight_to_rows_far_off_the_ab_line_when_they_are_first_seen(drive_ab):
    """Rows 35 cm beside the AB line (hard cotton), the rover placed on one: within follow_lock_s
    of the first line the followed xte is the distance to the row (about 0), not the rate-limited
    move from the AB line (follow_lock_s 0: still more than 20 cm off after 1.5 s, which steered
    the rover towards the plants)."""
    on_row = dict(row_y=lambda x: 0.35 + 0.0 * x, row_slope=lambda x: 0.0 * x)
    locked = drive(drive_ab, FuserParams(follow="rows", follow_max_offset_m=0.45), seconds=3.0, **on_row)
    limited = drive(drive_ab, FuserParams(follow="rows", follow_max_offset_m=0.45, follow_lock_s=0.0),
                    seconds=3.0, **on_row)
    at = lambda out, t: next(o for tt, o, _ in out if tt >= t)  # noqa: E731
    assert abs(at(locked, 1.0).xte_m) < 0.03 and abs(at(locked, 2.9).xte_m) < 0.03
    assert abs(at(limited, 1.5).xte_m) > 0.20


def test_follow_rows_has_no_jump_when_vision_goes_and_comes_back_and_holds_the_offset(drive_ab):
    """Vision on until 15 s, off until 25 s, on again: the published xte moves by no more than
    follow_max_slope x the distance driven (+ noise) between outputs, and through the dropout the
    followed line keeps the learned offset (the vehicle, on the row, stays within a few cm)."""
    p = FuserParams(follow="rows")
    res = drive(drive_ab, p, vision=lambda t: t < 15.0 or t > 25.0)
    xte = np.array([o.xte_m for _, o, _ in res])
    steps = np.abs(np.diff(xte))[20:]
    assert steps.max() < p.follow_max_slope * V * 0.1 + 0.01
    gap = np.array([abs(o.xte_m) for t, o, _ in res if 15.0 < t < 25.0])
    assert gap.max() < 0.05  # the row wanders 5 cm; the offset is carried, the wander fades
    back = np.array([abs(o.xte_m) for t, o, _ in res if t > 32.0])
    assert back.max() < 0.03


def test_follow_rows_without_vision_is_the_guidance_line(drive_ab):
    res = drive(drive_ab, FuserParams(follow="rows"), vision=lambda t: False, seconds=10.0)
    ref = drive(drive_ab, FuserParams(follow="line"), vision=lambda t: False, seconds=10.0)
    for (_, o, _), (_, r, _) in zip(res, ref):
        if r is not None and r.xte_m is not None:
            assert o.xte_m == r.xte_m and o.xte_sigma_m == r.xte_sigma_m


def test_a_long_vision_gap_slows_the_pilot_with_follow_rows_but_never_stops_it(drive_ab):
    """Intended (README "follow"): without vision the row centre is known only to the rows' wander
    model, whose stationary 1-sigma sigma_a L_w sqrt(L_a / (L_a + L_w)) (ekf.wander_sigma_m: 0.141 m
    at the defaults) is above the pilot's slow_sigma_m 0.10 and below its stop_sigma_m 0.30. After
    10 s of vision and 90 s (75 m) without, RTK fixed throughout: xte_sigma_m has grown to that
    bound and the pilot drives on, slowed ("slow:sigma"), at 0.86 x its speed; follow "line" keeps
    the position's centimetre sigma and the full speed."""
    from rowpilot.nodes.fuser import ekf
    from rowpilot.nodes.pilot import pilot
    from rowpilot.nodes.pilot.params import PilotParams

    pp = PilotParams()
    params = FuserParams(follow="rows")
    bound = ekf.wander_sigma_m(params)
    assert pp.slow_sigma_m < bound < pp.stop_sigma_m
    for follow in ("rows", "line"):
        t, out, _ = drive(drive_ab, replace(params, follow=follow), seconds=100.0, vision=lambda t: t < 10.0)[-1]
        view = pilot.StateView(int(t * NS), float(out.x[0]), float(out.x[1]), float(out.x[2]), float(out.x[3]),
                               out.valid, out.xte_m, out.heading_error_rad, out.xte_sigma_m, 0.0)
        cmd = pilot.command(view, int(t * NS), None, pp)
        if follow == "rows":
            assert 0.95 * bound < out.xte_sigma_m < 1.1 * bound
            expected = 1.0 - (1.0 - pp.min_speed_fraction) * (out.xte_sigma_m - pp.slow_sigma_m) / (
                pp.stop_sigma_m - pp.slow_sigma_m)
            assert cmd.reason == "slow:sigma" and cmd.steer_on
            assert cmd.speed_mps == pytest.approx(expected * pp.speed_mps) and 0.8 < expected < 0.9
        else:
            assert out.xte_sigma_m < 0.02 and cmd.reason == "ok" and cmd.speed_mps == pp.speed_mps
