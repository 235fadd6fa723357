"""Pilot: pure pursuit's closed form, Stanley's signs, the steer geometry, and the safety stops."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.pilot import control
from rowpilot.nodes.pilot.params import PilotParams
from rowpilot.nodes.pilot.pilot import Command, Path, StateView, command

NS = 1_000_000_000


def _arc_point(kappa, s):
    """Point at arc length s on the circle tangent to the x axis at the origin with curvature kappa."""
    if abs(kappa) < 1e-12:
        return s, 0.0
    return math.sin(kappa * s) / kappa, (1.0 - math.cos(kappa * s)) / kappa


@pytest.mark.parametrize("xte,herr,L", [(0.1, 0.0, 2.0), (-0.3, 0.05, 1.5), (0.02, -0.2, 3.0), (0.5, 0.3, 1.0)])
def test_pure_pursuit_arc_passes_through_the_lookahead_point(xte, herr, L):
    gx, gy = control.goal_on_line(xte, herr, L)
    assert math.hypot(gx, gy) == pytest.approx(L, abs=1e-12)  # the goal is L away ...
    # ... and on the line: back in the line frame its lateral coordinate is 0
    c, s = math.cos(herr), math.sin(herr)
    assert xte + s * gx + c * gy == pytest.approx(0.0, abs=1e-12)
    kappa = control.pure_pursuit_curvature((gx, gy))
    assert kappa == pytest.approx(2 * gy / L**2, abs=1e-12)
    # closed form: the arc of curvature kappa from the origin reaches the goal point
    chord_angle = math.atan2(gy, gx)
    s_arc = 2 * chord_angle / kappa if abs(kappa) > 1e-12 else L
    px, py = _arc_point(kappa, s_arc)
    assert (px, py) == pytest.approx((gx, gy), abs=1e-9)


def test_lookahead_grows_with_speed_and_shrinks_with_cross_track_error():
    p = PilotParams()
    assert control.lookahead_m(0.8, 0.0, p) == pytest.approx(p.lookahead_base_m + 0.8 * p.lookahead_speed_gain_s)
    assert control.lookahead_m(1.6, 0.0, p) > control.lookahead_m(0.8, 0.0, p)
    assert control.lookahead_m(0.8, 0.4, p) < control.lookahead_m(0.8, 0.0, p)
    assert control.lookahead_m(0.0, 5.0, p) == p.lookahead_min_m
    assert control.lookahead_m(50.0, 0.0, p) == p.lookahead_max_m


def test_vehicle_left_of_the_line_steers_right_with_both_laws():
    for method in ("pure-pursuit", "stanley"):
        p = PilotParams(method=method)
        view = StateView(0, 0.0, 0.0, 0.0, 0.83, True, xte_m=0.2, heading_error_rad=0.0, xte_sigma_m=0.01)
        cmd = command(view, 0, None, p)
        assert cmd.steer_on and cmd.steer_angle_rad < 0.0 and cmd.mode == method
        mirror = command(replace(view, xte_m=-0.2), 0, None, p)
        assert mirror.steer_angle_rad == pytest.approx(-cmd.steer_angle_rad)


def test_stanley_matches_its_control_law():
    p = PilotParams(method="stanley", vehicle="ackermann")
    xte, herr, v = 0.1, 0.05, 0.83
    e_front = -(xte + p.wheelbase_m * math.sin(herr))
    expect = -herr + math.atan(p.stanley_gain * e_front / (p.stanley_softening_mps + v))
    assert control.stanley_angle(xte, herr, v, p) == pytest.approx(expect, abs=1e-12)


@pytest.mark.parametrize("vehicle", ["ackermann", "articulated"])
def test_steer_angle_and_curvature_are_inverse(vehicle):
    p = PilotParams(vehicle=vehicle)
    for kappa in np.linspace(-0.3, 0.3, 13):
        assert control.curvature_for_steer(control.steer_for_curvature(kappa, p), p) == pytest.approx(kappa, abs=1e-12)


def test_articulated_turn_radius_matches_the_geometry():
    """Joint angle g: rear-axle radius (l_f + l_r cos g) / sin g (axle lines meet at the centre)."""
    p = PilotParams(vehicle="articulated")
    g = 0.3
    R = (p.front_m + p.rear_m * math.cos(g)) / math.sin(g)
    # the front axle lies at distance sqrt(R^2 + ...) from the same centre, perpendicular to its body
    rear = np.array([0.0, 0.0])
    centre = np.array([0.0, R])
    joint = rear + np.array([p.rear_m, 0.0])
    front = joint + p.front_m * np.array([math.cos(g), math.sin(g)])
    # front body direction (cos g, sin g) is perpendicular to centre->front
    assert (front - centre) @ np.array([math.cos(g), math.sin(g)]) == pytest.approx(0.0, abs=1e-9)
    assert control.steer_for_curvature(1.0 / R, p) == pytest.approx(g, abs=1e-12)


def _view(age_s=0.0, sigma=0.01, valid=True, now=10 * NS):
    return StateView(now - int(age_s * NS), 0.0, 0.0, 0.0, 0.83, valid, xte_m=0.05,
                     heading_error_rad=0.0, xte_sigma_m=sigma)


def test_stale_state_gives_a_stop_command():
    p = PilotParams()
    now = 10 * NS
    cmd = command(_view(age_s=0.6, now=now), now, None, p)
    assert cmd == Command(now, 0.0, 0.0, False, 0.0, 0.05, "stop", "stale")
    assert command(None, now, None, p).reason == "no-state"
    fresh = command(_view(age_s=0.05, now=now), now, None, p)
    assert fresh.speed_mps == pytest.approx(p.speed_mps) and fresh.steer_on


def test_ageing_state_slows_down_linearly_before_it_stops():
    p = PilotParams()
    now = 10 * NS
    mid = 0.5 * (p.slow_age_s + p.stale_s)
    cmd = command(_view(age_s=mid, now=now), now, None, p)
    assert cmd.speed_mps == pytest.approx(0.5 * p.speed_mps, rel=1e-6) and cmd.reason == "slow:age"


def test_uncertain_state_slows_then_stops():
    p = PilotParams()
    now = 10 * NS
    assert command(_view(sigma=0.05), now, None, p).speed_mps == pytest.approx(p.speed_mps)
    slow = command(_view(sigma=0.5 * (p.slow_sigma_m + p.stop_sigma_m)), now, None, p)
    assert slow.reason == "slow:sigma"
    assert slow.speed_mps == pytest.approx(p.speed_mps * 0.5 * (1 + p.min_speed_fraction))
    stop = command(_view(sigma=p.stop_sigma_m + 0.01), now, None, p)
    assert stop.speed_mps == 0.0 and not stop.steer_on and stop.reason == "uncertain"
    assert command(_view(valid=False), now, None, p).reason == "invalid"


def test_headland_path_is_followed_when_published():
    """A quarter circle of radius 6 m to the left: on the path, pure pursuit asks for kappa = 1/6 m."""
    p = PilotParams(lookahead_base_m=1.0, lookahead_speed_gain_s=0.0)
    R = 6.0
    a = np.linspace(0, math.pi / 2, 200)
    path = Path(np.stack([R * np.sin(a), R - R * np.cos(a)], axis=1), 10 * NS)
    # vehicle on the path at angle 0.3, heading along the tangent
    th = 0.3
    view = StateView(10 * NS, R * math.sin(th), R - R * math.cos(th), th, 0.83, True, xte_m=None,
                     heading_error_rad=None, xte_sigma_m=0.01)
    cmd = command(view, 10 * NS, path, p)
    assert cmd.mode == "headland"
    assert cmd.curvature_1pm == pytest.approx(1.0 / R, rel=2e-3)  # chord of a 200-point polyline
    # an old path is dropped: no line either, so stop
    late = command(replace(view, stamp_ns=13 * NS), 13 * NS, path, p)
    assert late.mode == "stop" and late.reason == "no-line"


@pytest.mark.parametrize("kappa", [0.05, -0.02, 0.0])
def test_pure_pursuit_on_a_curved_line_asks_for_the_line_curvature(kappa):
    """On the line, along it, the goal on the bending line gives the line's own curvature (the
    circle tangent to the vehicle through a point of the circle: kappa exactly; y = kappa s^2/2 is
    its second-order form, so within 1 % at kappa L = 0.2)."""
    from rowpilot.nodes.pilot.control import goal_on_arc

    L = 3.8
    gx, gy = goal_on_arc(0.0, 0.0, kappa, L)
    assert math.hypot(gx, gy) == pytest.approx(L, rel=1e-6)
    assert control.pure_pursuit_curvature((gx, gy)) == pytest.approx(kappa, rel=0.01, abs=1e-9)
    # kappa 0 is the straight line's goal
    assert goal_on_arc(0.1, 0.05, 0.0, L) == pytest.approx(control.goal_on_line(0.1, 0.05, L))


def test_mapped_row_curvature_is_the_circle_it_samples():
    from rowpilot.nodes.fuser.guidance import GuidanceLine

    R = 40.0
    a = np.linspace(0.0, 1.0, 200)
    line = GuidanceLine.from_path(np.stack([R * np.sin(a), R - R * np.cos(a)], 1), 0.9)
    assert line.curvature((R * math.sin(0.5), R - R * math.cos(0.5))) == pytest.approx(1.0 / R, rel=1e-3)
    assert GuidanceLine((0.0, 0.0), 0.3, 0.9, "ab").curvature((1.0, 2.0)) == 0.0
