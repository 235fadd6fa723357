"""Adaptive vision noise and re-acquisition (nodes/fuser/adaptive.py, fuser vision_noise "adaptive"):
closed forms for the covariance matching and the fading factor, and the outage the first sessions'
fixed gate loses: a filter that is off, with vision lines that all agree where the row is."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.fuser import adaptive, ekf, fuser, model
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(31.4667, -83.5167, 110.0)
NS = 1_000_000_000
# the second session's fuser: fixed noise, the 99 % gate, its yaw-rate process noise
OLD = FuserParams(vision_noise="fixed", gnss_aid_noise="fixed", vision_gate_prob=0.99, q_yaw_accel_rad2ps3=0.01,
                  follow_carry="none", follow="line")


def _window(rng, n, sigma_true, sigma_nom, hph=(0.0, 0.0), bias=(0.0, 0.0)):
    r = rng.normal(0.0, 1.0, (n, 2)) * np.asarray(sigma_true) + np.asarray(bias)
    return np.column_stack([r, np.tile(hph, (n, 1)), np.tile(np.square(sigma_nom), (n, 1))])


def test_noise_factor_is_the_variance_ratio():
    """Innovations 3x the nominal lateral sigma and 1.5x the heading one (H P H' = 0): the factors
    are 9 and 2.25 (within the sampling error of a median over 2000)."""
    rng = np.random.default_rng(0)
    w = _window(rng, 2000, (0.06, 0.03), (0.02, 0.02))
    ly, lphi = adaptive.noise_factors(w, 5.0, 10)
    assert ly == pytest.approx(9.0, rel=0.12) and lphi == pytest.approx(2.25, rel=0.12)


def test_noise_factor_subtracts_the_filters_own_uncertainty():
    """E[r^2] = HPH' + R: innovations of sigma 5 cm of which HPH' explains 3 cm leave R = 4 cm,
    a factor 4 on a nominal 2 cm."""
    rng = np.random.default_rng(1)
    w = _window(rng, 2000, (0.05, 0.02), (0.02, 0.02), hph=(0.03**2, 0.0))
    assert adaptive.noise_factors(w, 5.0, 10)[0] == pytest.approx(4.0, rel=0.15)


def test_noise_factor_ignores_outliers_and_a_common_bias_and_has_a_floor():
    rng = np.random.default_rng(2)
    w = _window(rng, 2000, (0.02, 0.02), (0.02, 0.02), bias=(0.15, 0.0))  # the filter off, vision nominal
    k = rng.random(2000) < 0.06
    w[k, 0] += rng.choice([-1, 1], k.sum()) * rng.uniform(0.2, 0.45, k.sum())  # 6 % weed lines (eval hard)
    ly, lphi = adaptive.noise_factors(w, 5.0, 10)
    assert ly < 1.3 and lphi < 1.2  # a median over 94 % inliers: (0.726 / 0.674)^2 = 1.16
    calm = _window(rng, 200, (0.01, 0.01), (0.02, 0.02))  # quieter than nominal: the nominal is the floor
    assert adaptive.noise_factors(calm, 5.0, 10) == (1.0, 1.0)
    assert adaptive.noise_factors(calm[:5], 5.0, 10) == (1.0, 1.0)  # too few samples
    wild = _window(rng, 200, (1.0, 1.0), (0.02, 0.02))
    assert adaptive.noise_factors(wild, 5.0, 10) == pytest.approx((25.0, 25.0))  # capped at max_scale^2


def test_reacquire_factor_brings_the_mean_innovation_to_its_expectation():
    rng = np.random.default_rng(3)
    R = np.diag([0.02**2, 0.02**2])
    hph = np.diag([0.01**2, 0.005**2])
    rows = [adaptive.refused_row(np.array([0.15, 0.0]) + rng.normal(0, 0.02, 2), hph + R, R) for _ in range(10)]
    run = np.stack(rows)
    alpha = adaptive.reacquire_factor(run)
    m = run[:, :2].mean(axis=0)
    assert alpha > 10
    assert float(m @ np.linalg.solve(alpha * hph + R, m)) == pytest.approx(2.0, rel=1e-6)
    scattered = run.copy()
    scattered[:, 0] += rng.choice([-0.3, 0.3], len(run))  # lines that disagree: vision's fault
    assert adaptive.reacquire_factor(scattered) is None
    P = np.diag([1.0, 4.0, 9.0])
    P[0, 1] = P[1, 0] = 1.0
    Pi = adaptive.inflate(P, [0, 1], 4.0)
    np.testing.assert_allclose(Pi, [[4.0, 4.0, 0.0], [4.0, 16.0, 0.0], [0.0, 0.0, 9.0]])


def _off_in_an_outage(params, off_m=0.12):
    """A fuser in a single-point outage that believes, 1.5 cm sure, it is on the row, while the
    vehicle is off_m to its left; the rows line offset (b_rows) is known from the RTK pass."""
    line = GuidanceLine((0.0, 0.0), 0.0, params.row_spacing_m, "ab")
    P = np.diag([0.015, 0.015, 0.003, 0.02, 0.005, 0.005, 0.05, 1.0, 1.0, 0.0, 0.0]) ** 2
    est = ekf.Estimate(np.array([10.0, 0.0, 0.0, 0.83, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), P, 0)
    st = replace(fuser.empty(params), datum=DATUM, est=est, line=line, yaw_known=True, gnss_quality="single",
                 gnss_error=(1.2, params.tau_single_s))
    return st, off_m


def _single_point_step(st, params, rng, k, off_m):
    """Step k (10 Hz) of the truth driving east at 0.83 m/s along y = off_m: the command, and a
    single-point fix (truth + 0.5 m white) with course and speed over ground."""
    t = int(k * 0.1 * NS)
    st = fuser.on_command(st, fuser.CommandObs(t, 0.83, 0.0), params)
    lat, lon, _ = DATUM.to_geodetic(10.0 + 0.83 * k * 0.1 + rng.normal(0, 0.5), off_m + rng.normal(0, 0.5), 0.0)
    st, _ = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "single", speed_mps=0.83,
                                            course_rad=math.pi / 2 + rng.normal(0, 0.03)), params)
    return st


def _drive(st, params, off_m, seconds=4.0, sigma_m=0.01, seed=0, weeds_m=0.0):
    """10 Hz: a single-point fix (truth + 0.5 m white) with course and speed over ground, and a
    vision line seeing the row where it is (the vehicle off_m left of it, parallel) with sigma_m of
    noise (weeds_m: each line that far to one side or the other, at random); the truth drives
    straight east along y = off_m. Returns the final estimate's y and the counters."""
    rng = np.random.default_rng(seed)
    for k in range(1, int(seconds * 10) + 1):
        t = int(k * 0.1 * NS)
        st = _single_point_step(st, params, rng, k, off_m)
        weed = weeds_m * rng.choice([-1.0, 1.0])
        st, _ = fuser.on_line(st, fuser.LineObs(t, "rows", -off_m + weed + rng.normal(0, sigma_m),
                                                rng.normal(0, 0.005), 1.0), params)
    return float(st.est.x[model.PY]), st.counters


def test_the_fixed_gate_refuses_consistent_lines_and_stays_off_adaptive_reacquires():
    """The filter is 12 cm off and 1.5 cm sure: with the second session's fuser (fixed noise, 99 %
    gate) every one of 40 lines that agree (1 cm apart) is refused and the estimate stays 12 cm off;
    the defaults (vision_noise "adaptive") re-open the filter after vision_reacquire_after of them
    and end within 2 cm."""
    st, off = _off_in_an_outage(OLD)
    y, counters = _drive(st, OLD, off)
    assert counters.get("rows_gated", 0) == 40 and abs(y - off) > 0.10
    adaptive_p = FuserParams(follow="line")
    st, off = _off_in_an_outage(adaptive_p)
    y, counters = _drive(st, adaptive_p, off)
    assert counters.get("rows_reacquired", 0) >= 1 and abs(y - off) < 0.02


def test_scattered_lines_do_not_reopen_the_filter():
    """Lines that disagree with each other (weeds, 30 cm either side of the row) are vision's fault:
    no re-acquisition, and the estimate stays near where RTK left it."""
    params = FuserParams(follow="line")
    st, _ = _off_in_an_outage(params, off_m=0.0)
    y, counters = _drive(st, params, 0.0, weeds_m=0.3, seed=4)
    assert counters.get("rows_reacquired", 0) == 0 and abs(y) < 0.05


def test_adaptive_gnss_aid_noise_learns_a_noisier_course():
    """Course over ground 3x noisier than sigma_sog / speed says: after a few seconds its factor is ~9."""
    params = FuserParams()
    st, _ = _off_in_an_outage(params, off_m=0.0)
    rng = np.random.default_rng(5)
    sigma_nominal = params.sigma_sog_mps / 0.83
    for k in range(1, 101):
        t = int(k * 0.1 * NS)
        st = fuser.on_command(st, fuser.CommandObs(t, 0.83, 0.0), params)
        lat, lon, _ = DATUM.to_geodetic(10.0 + 0.83 * k * 0.1, 0.0, 0.0)
        course = math.pi / 2 + rng.normal(0, 3 * sigma_nominal)  # east, compass convention
        st, _ = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "single", speed_mps=0.83,
                                                course_rad=course), params)
    (lam,) = adaptive.noise_factors(st.noise_windows["cog"], params.gnss_aid_max_scale, params.noise_min_samples)
    assert 4.0 < lam < 16.0


def test_unknown_noise_modes_are_config_errors():
    from rowpilot.errors import ConfigError

    for bad in (dict(vision_noise="robust"), dict(gnss_aid_noise="robust")):
        params = FuserParams(follow="line", **bad)
        st, _ = _off_in_an_outage(params, off_m=0.0)
        with pytest.raises(ConfigError):
            _drive(st, params, 0.0, seconds=0.1)


# A line is best known where the camera saw it (RowsMsg.seen_x_m, fuser vision_offset_at "seen"):
# its offset at the axle carries the distance ahead times the angle's error as well, an error
# correlated with the angle's that an update at the axle with independent sigmas cannot undo.
SEEN_X, SIGMA_SEEN, SIGMA_ANGLE = 1.2, 0.01, 0.05  # seed 000's rig: ~1.2 m ahead, 1 cm there, 3 deg


def _outage_rms(params, seconds=30.0, off_m=0.05, seed=0):
    """RMS (m) of the fuser's lateral position error over a single-point outage (fixes 0.5 m white)
    with a rows line per 0.1 s whose error is SIGMA_SEEN at SEEN_X ahead and SIGMA_ANGLE in angle;
    the truth drives straight east off_m left of the row."""
    st, _ = _off_in_an_outage(params, off_m=0.0)
    st = replace(st, est=replace(st.est, x=st.est.x + np.eye(model.NX)[model.PY] * off_m))  # on the truth
    rng = np.random.default_rng(seed)
    errors = []
    for k in range(1, int(seconds * 10) + 1):
        t = int(k * 0.1 * NS)
        st = _single_point_step(st, params, rng, k, off_m)
        e_angle, e_seen = rng.normal(0, SIGMA_ANGLE), rng.normal(0, SIGMA_SEEN)
        y0 = -off_m + e_seen - math.tan(e_angle) * SEEN_X  # the line through the seen point, turned by e_angle
        st, _ = fuser.on_line(st, fuser.LineObs(t, "rows", y0, e_angle, 1.0, SEEN_X), params)
        errors.append(float(st.est.x[model.PY]) - off_m)
    return float(np.sqrt(np.mean(np.square(errors[50:]))))


def test_comparing_the_offset_where_the_line_was_seen_halves_the_outage_error():
    base = dict(follow="line", vision_noise="fixed", sigma_vision_heading_rad=SIGMA_ANGLE)
    seen = FuserParams(**base, vision_offset_at="seen", sigma_vision_lateral_m=SIGMA_SEEN)
    # the same lines at the axle, with the sigma their offset really has there
    axle = FuserParams(**base, vision_offset_at="axle",
                       sigma_vision_lateral_m=math.hypot(SIGMA_SEEN, SEEN_X * SIGMA_ANGLE))
    rms_seen, rms_axle = _outage_rms(seen), _outage_rms(axle)
    assert rms_seen < 0.5 * rms_axle, (rms_seen, rms_axle)
    assert rms_seen < 0.01


def test_a_line_seen_at_the_axle_is_the_first_sessions_update():
    params = FuserParams(follow="line", vision_noise="fixed")
    P = np.diag([0.05] * 9 + [0.0, 0.0]) ** 2
    est = ekf.Estimate(np.array([3.0, 0.1, 0.02, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), P, 0)
    args = (0.0, 0.0, 0.02, 0.02, np.zeros(2), 0.0, model.B_ROWS, params.vision_gate_prob)
    a, _ = ekf.update_line(est, -0.09, -0.01, *args[2:])
    b, _ = ekf.update_line(est, -0.09, -0.01, *args[2:], False, 0.0)
    np.testing.assert_array_equal(a.x, b.x)
    c, _ = ekf.update_line(est, -0.09, -0.01, *args[2:], False, 1.2)
    assert not np.allclose(a.x, c.x)
    with pytest.raises(Exception, match="vision_offset_at"):
        st = replace(fuser.empty(params), datum=DATUM, est=est, line=GuidanceLine((0.0, 0.0), 0.0, 0.914, "ab"),
                     yaw_known=True)
        fuser.on_line(st, fuser.LineObs(0, "rows", -0.09, -0.01, 1.0, 1.2),
                      replace(params, vision_offset_at="somewhere"))


def test_a_non_finite_innovation_never_enters_a_window():
    """Issue 20: an inf in a noise window made every later median nan, and the source's gate with it."""
    w = adaptive.push(None, [0.01, 0.0, 1e-4, 1e-4, 4e-4, 4e-4], 40)
    w = adaptive.push(w, [float("inf"), 0.0, 1e-4, 1e-4, 4e-4, 4e-4], 40)
    w = adaptive.push(w, [float("nan")] * 6, 40)
    assert len(w) == 1 and np.all(np.isfinite(w))
    assert len(adaptive.push(None, [float("nan")] * 6, 40)) == 0
    assert np.all(np.isfinite(adaptive.noise_factors(w, 5.0, 1)))
