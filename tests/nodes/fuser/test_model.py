"""Every Jacobian of the fuser against central finite differences, and the geodesy against closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rowpilot.nodes.fuser import model
from rowpilot.geodesy import A_M, E2, Datum


def numeric_jacobian(fun, x, eps=1e-6):
    x = np.asarray(x, float)
    cols = []
    for i in range(len(x)):
        d = np.zeros_like(x)
        d[i] = eps
        hi, lo = np.asarray(fun(x + d)), np.asarray(fun(x - d))
        cols.append((hi - lo) / (2 * eps))
    return np.stack(cols, axis=-1)


def random_states(n=25, seed=7):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        yield np.array([rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-3.1, 3.1),
                        rng.uniform(-1, 3), rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4),
                        rng.uniform(-0.4, 0.4), rng.uniform(-2, 2), rng.uniform(-2, 2),
                        rng.uniform(-0.3, 0.3), rng.uniform(-0.05, 0.05)])


@pytest.mark.parametrize("rows", [None, (12.0, 10.0)])
@pytest.mark.parametrize("with_input", [False, True])
def test_process_jacobian_matches_finite_differences(with_input, rows):
    u = np.array([0.9, 0.12]) if with_input else None
    for x in random_states():
        if rows is not None and abs(x[model.V]) < 1e-3:
            continue  # |v| has no derivative at 0
        for dt in (0.01, 0.05, 0.2):
            J = model.F_jacobian(x, u, dt, 0.5, 0.3, 7.0, rows)
            Jn = numeric_jacobian(lambda s: model.f(s, u, dt, 0.5, 0.3, 7.0, rows), x)
            np.testing.assert_allclose(J, Jn, atol=1e-7)


def test_rows_wander_integrates_the_rows_angle_and_fades():
    """follow "rows": over a distance s with the angle a held (L_a huge), the wander grows by a s;
    with no angle it fades as exp(-s / L_w); with follow "line" both stay."""
    x = np.zeros(model.NX)
    x[model.V], x[model.A_ROWS], x[model.W_ROWS] = 1.0, 0.01, 0.0
    y = model.f(x, None, 2.0, 0.5, 0.3, np.inf, (1e9, 1e9))
    assert y[model.W_ROWS] == pytest.approx(0.02, rel=1e-6) and y[model.A_ROWS] == pytest.approx(0.01)
    x[model.A_ROWS], x[model.W_ROWS] = 0.0, 0.1
    y = model.f(x, None, 6.0, 0.5, 0.3, np.inf, (12.0, 10.0))
    assert y[model.W_ROWS] == pytest.approx(0.1 * math.exp(-0.5), rel=1e-9)
    assert model.f(x, None, 6.0, 0.5, 0.3)[model.W_ROWS] == 0.1


def test_gnss_jacobian_with_lever_arm_matches_finite_differences():
    for x in random_states():
        for lever in ((0.0, 0.0), (1.2, -0.35)):
            np.testing.assert_allclose(model.H_gnss(x, lever), numeric_jacobian(lambda s: model.h_gnss(s, lever), x),
                                       atol=1e-7)


def test_yaw_and_speed_jacobians_match_finite_differences():
    for x in random_states():
        np.testing.assert_allclose(model.H_yaw(x), numeric_jacobian(model.h_yaw, x), atol=1e-8)
        np.testing.assert_allclose(model.H_speed(x), numeric_jacobian(model.h_speed, x), atol=1e-8)


@pytest.mark.parametrize("rows", [False, True])
@pytest.mark.parametrize("bias_index", [model.B_ROWS, model.B_EDGE])
def test_line_jacobian_matches_finite_differences(bias_index, rows):
    rng = np.random.default_rng(3)
    for x in random_states():
        line_xy = rng.uniform(-20, 20, 2)
        # a line within +-1 rad of the vehicle's heading (the camera sees nothing else)
        line_yaw = float(model.wrap(x[model.PSI] + rng.uniform(-1.0, 1.0)))
        J = model.H_line(x, line_xy, line_yaw, bias_index, rows)
        Jn = numeric_jacobian(lambda s: model.h_line(s, line_xy, line_yaw, bias_index, rows), x)
        np.testing.assert_allclose(J, Jn, atol=1e-6)


def test_line_seen_from_the_vehicle_has_the_closed_form_offset():
    # vehicle 0.3 m left of a line along +east, heading 0.1 rad left of it: the line crosses the
    # vehicle's x axis at y0 = -0.3 / cos(0.1) and runs at -0.1 rad in the vehicle frame
    x = np.array([5.0, 0.3, 0.1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    y0, phi = model.h_line(x, np.zeros(2), 0.0, model.B_ROWS)
    assert y0 == pytest.approx(-0.3 / math.cos(0.1), abs=1e-12)
    assert phi == pytest.approx(-0.1, abs=1e-12)
    # cross-check by intersecting the line y_world = 0 with the vehicle's y axis in the world
    # point on the vehicle's lateral axis: p + t (-sin psi, cos psi); y_world = 0 at t = -0.3/cos(0.1)
    t = -0.3 / math.cos(0.1)
    assert 0.3 + t * math.cos(0.1) == pytest.approx(0.0, abs=1e-12)


def test_row_line_at_an_angle_has_the_closed_form_crossing():
    """follow "rows": the row through (0, b) at angle a to an east-west guidance line, seen from a
    vehicle at (0, c) heading e: it crosses the vehicle's y axis at t = (b - c) cos(a) / cos(e - a)
    and runs at a - e in the vehicle frame (intersection by hand)."""
    b, w, a, c, e = 0.05, 0.03, 0.02, -0.04, 0.07
    x = np.zeros(model.NX)
    x[model.PY], x[model.PSI], x[model.B_ROWS], x[model.W_ROWS], x[model.A_ROWS] = c, e, b, w, a
    y0, phi = model.h_line(x, np.zeros(2), 0.0, model.B_ROWS, rows=True)
    # points on the vehicle's y axis: (-t sin e, c + t cos e); on the row: y = (b + w) + x tan a
    t = ((b + w) - c) / (math.cos(e) + math.sin(e) * math.tan(a))
    assert y0 == pytest.approx(t, abs=1e-12) and phi == pytest.approx(a - e, abs=1e-12)
    # the rows' states are ignored with follow "line"
    y0l, phil = model.h_line(x, np.zeros(2), 0.0, model.B_ROWS)
    assert phil == pytest.approx(-e) and y0l == pytest.approx(-(c - b) / math.cos(e))


def test_enu_north_step_is_the_meridian_radius_times_the_latitude_step():
    lat = 31.4667
    d = Datum(lat, -83.5167, 110.0)
    dlat = 1e-5
    e, n, u = d.to_enu(lat + dlat, -83.5167, 110.0)
    M = A_M * (1 - E2) / (1 - E2 * math.sin(math.radians(lat)) ** 2) ** 1.5  # meridian radius
    assert float(n) == pytest.approx((M + 110.0) * math.radians(dlat), rel=1e-6)  # at 110 m height
    assert abs(float(e)) < 1e-9
    Nr = A_M / math.sqrt(1 - E2 * math.sin(math.radians(lat)) ** 2)  # prime vertical radius
    e, n, u = d.to_enu(lat, -83.5167 + dlat, 110.0)
    assert float(e) == pytest.approx((Nr + 110.0) * math.cos(math.radians(lat)) * math.radians(dlat), rel=1e-6)


def test_enu_round_trip_is_exact_to_a_micrometre_over_a_field():
    d = Datum(50.6156, 6.9991, 229.0)
    rng = np.random.default_rng(1)
    e, n = rng.uniform(-2000, 2000, 100), rng.uniform(-2000, 2000, 100)
    lat, lon, alt = d.to_geodetic(e, n, 0.0)
    e2, n2, u2 = d.to_enu(lat, lon, alt)
    np.testing.assert_allclose(e2, e, atol=1e-6)
    np.testing.assert_allclose(n2, n, atol=1e-6)
    np.testing.assert_allclose(u2, 0.0, atol=1e-6)
