"""Vehicle models against closed forms: circles of the right radius, the actuator's delay and rate."""
import math

import numpy as np
import pytest

from rowpilot.sim import VehicleParams, VehicleState, step, turning_radius_m, antenna_position


def _circle_radius(xy):
    # algebraic least-squares circle fit (Kåsa)
    x, y = xy[:, 0], xy[:, 1]
    A = np.stack([x, y, np.ones_like(x)], 1)
    b = x * x + y * y
    c = np.linalg.lstsq(A, b, rcond=None)[0]
    cx, cy = c[0] / 2, c[1] / 2
    return math.sqrt(c[2] + cx * cx + cy * cy)


@pytest.mark.parametrize("model", ["articulated", "front_steer"])
@pytest.mark.parametrize("angle_deg", [5.0, 15.0, -25.0])
def test_constant_steer_drives_a_circle_of_the_closed_form_radius(model, angle_deg):
    p = VehicleParams(model=model, delay_s=0.0, rate_rad_s=10.0)
    g = math.radians(angle_deg)
    s = VehicleState(steer_rad=g, target_rad=g)
    pts = []
    for _ in range(600):
        s = step(s, g, 1.0, 0.05, p)
        pts.append((s.x_m, s.y_m))
    R = _circle_radius(np.array(pts))
    expected = abs(turning_radius_m(g, p))
    assert R == pytest.approx(expected, rel=2e-3)
    if model == "articulated":
        assert expected == pytest.approx((1.60 * math.cos(g) + 1.10) / abs(math.sin(g)))
    # turning left for positive angles
    assert math.copysign(1, s.yaw_rate_rad_s) == math.copysign(1, g)


def test_the_actuator_waits_its_dead_time_then_slews_at_its_rate():
    p = VehicleParams(delay_s=0.2, rate_rad_s=math.radians(20))
    s = VehicleState()
    angles = []
    for _ in range(100):
        s = step(s, math.radians(10), 0.5, 0.01, p)
        angles.append(s.steer_rad)
    a = np.degrees(np.array(angles))
    t = np.arange(1, 101) * 0.01
    assert np.all(a[t <= 0.2 + 1e-9] == 0.0)
    # 20°/s after the delay: 10° reached 0.5 s after the command took effect
    i = np.searchsorted(t, 0.45)
    assert a[i] == pytest.approx(20 * (t[i] - 0.2), abs=0.25)
    assert a[-1] == pytest.approx(10.0, abs=1e-9)


def test_saturation_and_straight_line():
    p = VehicleParams()
    s = step(VehicleState(), math.radians(80), 1.0, 5.0, p)
    assert s.steer_rad == pytest.approx(p.max_angle_rad)
    s = VehicleState(yaw_rad=0.3)
    s = step(s, 0.0, 2.0, 3.0, p)
    assert (s.x_m, s.y_m) == pytest.approx((6 * math.cos(0.3), 6 * math.sin(0.3)))
    ax, ay, az = antenna_position(s, VehicleParams(antenna_xyz_m=(1.0, 0.0, 2.0)))
    assert (ax - s.x_m, ay - s.y_m, az) == pytest.approx((math.cos(0.3), math.sin(0.3), 2.0))
