"""The fuser's filter on simulated runs: consistency (NEES), gating, the first-pass line, GST sigmas."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from rowpilot.nodes.fuser import ekf, fuser, model
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(31.4667, -83.5167, 110.0)
NS = 1_000_000_000


def _truth_run(rng, params, steps, dt=0.05, sigma_gnss=0.01):
    """Truth from the filter's own process model with its own process noise (the consistency
    test's premise), driven by a weaving command at 3 km/h; the GNSS error state follows the
    Gauss-Markov process of an RTK-fixed receiver reporting sigma_gnss."""
    w = params.gnss_white_fraction
    sigma_g = math.sqrt(1 - w * w) * sigma_gnss
    tau_g = params.tau_rtk_fixed_s
    x = np.array([0.0, 0.0, 0.3, 0.83, 0.0, rng.normal(0, params.sigma_vision_offset_m),
                  rng.normal(0, params.sigma_vision_offset_m), rng.normal(0, sigma_g), rng.normal(0, sigma_g),
                  0.0, 0.0])  # follow "line": the rows' wander and angle are inert
    Q = model.Q_matrix(dt, params.q_position_m2ps, params.q_yaw_rad2ps, params.q_accel_m2ps3,
                       params.q_yaw_accel_rad2ps3, params.q_vision_offset_m2ps, sigma_g, tau_g)
    out = []
    for k in range(steps):
        u = np.array([0.83, 0.05 * math.sin(0.2 * k * dt)])
        x = model.f(x, u, dt, params.tau_speed_s, params.tau_yaw_rate_s, tau_g) \
            + rng.multivariate_normal(np.zeros(model.NX), Q)
        out.append((x.copy(), u))
    return out, sigma_g


def _nees_run(seed, params, steps=400, sigma_gnss=0.01):
    rng = np.random.default_rng(seed)
    truth, sigma_g = _truth_run(rng, params, steps, sigma_gnss=sigma_gnss)
    line = GuidanceLine((0.0, 0.0), 0.3, params.row_spacing_m, "ab")
    sb = params.sigma_vision_offset_m
    P0 = np.diag([0.02, 0.02, 0.01, 0.05, 0.01, sb, sb, sigma_g, sigma_g, 0.0, 0.0]) ** 2
    est = ekf.Estimate(truth[0][0] + rng.multivariate_normal(np.zeros(model.NX), P0), P0, 0)
    est.x[[model.G_E, model.G_N]] = 0.0  # the prior mean of the GNSS error ...
    est.x[:2] = truth[0][0][:2] + rng.normal(0, 0.02, 2)
    P0[model.G_E, model.G_E] = P0[model.G_N, model.G_N] = sigma_g**2  # ... with its prior sigma
    st = replace(fuser.empty(params), datum=DATUM, est=est, line=line, yaw_known=True,
                 gnss_quality="rtk-fixed", gnss_error=(sigma_g, params.tau_rtk_fixed_s))
    nees = []
    white = params.gnss_white_fraction * sigma_gnss
    for k, (x, u) in enumerate(truth[1:], start=1):
        t = int(k * 0.05 * NS)
        st = fuser.on_command(st, fuser.CommandObs(t - int(0.05 * NS), float(u[0]), float(u[1])), params)
        if k % 2 == 0:  # GNSS at 10 Hz with GST sigma, vision at 10 Hz
            e, n = x[:2] + x[[model.G_E, model.G_N]] + rng.normal(0, white, 2)
            lat, lon, _ = DATUM.to_geodetic(e, n, 0.0)
            st, _ = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "rtk-fixed",
                                                    sigma_east_m=sigma_gnss, sigma_north_m=sigma_gnss,
                                                    speed_mps=float(x[3] + rng.normal(0, params.sigma_sog_mps))), params)
            for src, bi in (("rows", model.B_ROWS), ("edge", model.B_EDGE)):
                k_row = line.nearest_row(x[:2]) if src == "edge" else 0
                o, yaw = line.row_line(k_row, x[:2])
                y0, phi = model.h_line(x, o, yaw, bi)
                st, res = fuser.on_line(st, fuser.LineObs(t, src, y0 + rng.normal(0, params.sigma_vision_lateral_m),
                                                          phi + rng.normal(0, params.sigma_vision_heading_rad), 1.0), params)
            st = fuser.at(st, t, params)
            err = st.est.x - x
            err[model.PSI] = model.wrap(err[model.PSI])
            n = model.NX_LINE  # the states follow "line" uses (the other two stay exactly 0)
            nees.append(float(err[:n] @ np.linalg.solve(st.est.P[:n, :n], err[:n])))
    return np.array(nees)


def test_filter_is_consistent_on_simulated_runs_nees():
    """Average NEES over 20 runs x 200 epochs lies in the two-sided 99% interval of chi2(9 N)/N."""
    params = FuserParams(gnss_gate_prob=1.0, vision_gate_prob=1.0, follow="line")
    runs = np.stack([_nees_run(seed, params) for seed in range(20)])
    burn = 20
    per_epoch = runs[:, burn:].mean(axis=0)  # average over runs, per epoch
    n_runs = runs.shape[0]
    lo, hi = chi2.ppf([0.005, 0.995], model.NX_LINE * n_runs) / n_runs
    inside = np.mean((per_epoch > lo) & (per_epoch < hi))
    assert inside >= 0.9, f"only {inside:.0%} of epochs consistent; mean NEES {per_epoch.mean():.2f}, interval [{lo:.2f}, {hi:.2f}]"
    assert 0.85 * model.NX_LINE < per_epoch.mean() < 1.15 * model.NX_LINE


def test_nees_detects_an_overconfident_filter():
    """The NEES test can fail: a GNSS sigma 5x too small makes the filter inconsistent."""
    params = FuserParams(gnss_gate_prob=1.0, vision_gate_prob=1.0)
    rng = np.random.default_rng(0)
    truth, _ = _truth_run(rng, params, 200)
    st = replace(fuser.empty(params), datum=DATUM, yaw_known=True, gnss_quality="rtk-fixed",
                 est=ekf.Estimate(truth[0][0] * np.r_[np.ones(7), 0, 0, 0, 0], np.diag([1e-4] * model.NX), 0))
    nees = []
    for k, (x, u) in enumerate(truth[1:], start=1):
        if k % 2:
            continue
        t = int(k * 0.05 * NS)
        e, n = x[:2] + rng.normal(0, 0.05, 2)  # true noise 5 cm (white), the fix claims 1 cm
        lat, lon, _ = DATUM.to_geodetic(e, n, 0.0)
        st, _ = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "rtk-fixed", sigma_east_m=0.01,
                                                sigma_north_m=0.01), params)
        err = (st.est.x - x)[:2]
        nees.append(float(err @ np.linalg.solve(st.est.P[:2, :2], err)))
    assert np.mean(nees[10:]) > 3 * 2


def _fuser_on_line(params, y_true=0.05):
    """A fuser sitting at y = y_true on an east-west AB line, well converged on RTK."""
    line = GuidanceLine((0.0, 0.0), 0.0, params.row_spacing_m, "ab")
    P = np.diag([0.01, 0.01, 0.005, 0.05, 0.01, 0.01, 0.01, 0.01, 0.01, 0.0, 0.0]) ** 2
    est = ekf.Estimate(np.array([10.0, y_true, 0.0, 0.83, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), P, 0)
    return replace(fuser.empty(params), datum=DATUM, est=est, line=line, yaw_known=True)


def test_gating_rejects_an_outlier_vision_measurement():
    params = FuserParams()
    st = _fuser_on_line(params, y_true=0.05)
    # consistent: the line (y = 0) is seen 5 cm to the right
    st1, res = fuser.on_line(st, fuser.LineObs(0, "rows", -0.05, 0.0, 1.0), params)
    assert res.accepted and "rows" in dict(st1.used)
    # an outlier: a weed line 30 cm to the right of where the row must be
    st2, res = fuser.on_line(st, fuser.LineObs(0, "rows", -0.35, 0.0, 1.0), params)
    assert not res.accepted and res.reason == "mahalanobis"
    assert res.mahalanobis2 > res.gate == pytest.approx(chi2.ppf(params.vision_gate_prob, 2))
    np.testing.assert_array_equal(st2.est.x, st.est.x)
    assert st2.counters["rows_gated"] == 1
    # a low-confidence measurement is not even tried
    st3, res = fuser.on_line(st, fuser.LineObs(0, "rows", -0.05, 0.0, 0.1), params)
    assert res is None and st3.counters["rows_low_confidence"] == 1


def test_vision_measurement_of_the_next_row_is_associated_with_that_row():
    """Rows repeat every spacing: the row one spacing to the left updates as row +1, not as an outlier."""
    params = FuserParams()
    st = _fuser_on_line(params, y_true=0.05)
    st2, res = fuser.on_line(st, fuser.LineObs(0, "rows", params.row_spacing_m - 0.05, 0.0, 1.0), params)
    assert res.accepted and abs(res.innovation[0]) < 1e-9


def test_first_pass_line_is_fitted_from_the_rtk_track():
    params = FuserParams(guidance="first-pass", first_pass_length_m=10.0)
    rng = np.random.default_rng(4)
    yaw = math.radians(30.0)
    st = fuser.empty(params)
    speed = 0.83
    for k in range(200):
        t = int(k * 0.1 * NS)
        s = speed * k * 0.1
        e, n = 3.0 + s * math.cos(yaw), -2.0 + s * math.sin(yaw)
        e, n = e + rng.normal(0, 0.008), n + rng.normal(0, 0.008)
        lat, lon, _ = DATUM.to_geodetic(e, n, 0.0)
        st, _ = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "rtk-fixed", speed_mps=speed,
                                                course_rad=math.pi / 2 - yaw), params)
        if st.line is not None:
            break
    assert st.line is not None and st.line.kind == "first-pass"
    assert 10.0 <= s <= 11.0  # fitted as soon as 10 m were driven
    assert st.line.yaw_rad == pytest.approx(yaw, abs=0.004)  # 8 mm noise over 10 m
    out = fuser.output(st, t, params)
    # heading from 8 mm positions and course over ground only (no HDT): 1.0 deg at the second
    # session's yaw-rate process noise (0.01), 1.35 deg at the sim rover's identified 0.03
    assert abs(out.xte_m) < 0.02 and abs(out.heading_error_rad) < 0.03


def test_gst_sigma_is_used_when_present_and_quality_table_otherwise():
    params = FuserParams()
    with_gst = fuser.GnssObs(0, 31.0, -83.0, "single", sigma_east_m=0.3, sigma_north_m=0.4)
    np.testing.assert_allclose(fuser.sigma_for_fix(with_gst, params), [0.3, 0.4])
    no_gst = fuser.GnssObs(0, 31.0, -83.0, "rtk-float")
    np.testing.assert_allclose(fuser.sigma_for_fix(no_gst, params), [0.40, 0.40])
    assert fuser.sigma_for_fix(fuser.GnssObs(0, 31.0, -83.0, "none"), params) is None


def test_fuser_defaults_match_their_sources():
    p = FuserParams()
    # u-blox ZED-F9P data sheet: PVT 1.5 m CEP, SBAS 1.0 m CEP, RTK 0.01 m CEP; CEP = 1.1774 sigma
    assert p.sigma_single_m == pytest.approx(1.5 / 1.1774, abs=0.005)
    assert p.sigma_dgps_m == pytest.approx(1.0 / 1.1774, abs=0.005)
    assert p.sigma_rtk_fixed_m == pytest.approx(0.01 / 1.1774, abs=0.0005)
    assert p.row_spacing_m == pytest.approx(0.0254 * 30)  # seed 000 §1: 30-40 in rows


def test_camera_latency_is_undone_along_the_motion():
    """A line seen 0.1 s ago: straight driving at v moves its crossing by v dt tan(phi); turning by
    omega dt turns it by -omega dt. Closed form against an independent construction."""
    x = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    est = ekf.Estimate(x, np.eye(model.NX), int(0.1 * NS))
    obs = fuser.LineObs(0, "rows", -0.2, 0.05, 1.0)
    moved = fuser._shift_to(obs, est)
    assert moved.stamp_ns == est.stamp_ns
    assert moved.lateral_offset_m == pytest.approx(-0.2 + 0.1 * math.tan(0.05), abs=1e-12)
    assert moved.heading_rad == pytest.approx(0.05)
    # turning: build the old-frame line's points, move them into the new frame by hand, refit
    x[model.OMEGA] = 0.3
    est = ekf.Estimate(x, np.eye(model.NX), int(0.1 * NS))
    moved = fuser._shift_to(obs, est)
    dpsi, d = 0.03, 0.1
    origin = np.array([d * math.cos(dpsi / 2), d * math.sin(dpsi / 2)])
    pts_old = np.array([[s, -0.2 + s * math.tan(0.05)] for s in (-1.0, 1.0)])
    R = np.array([[math.cos(dpsi), math.sin(dpsi)], [-math.sin(dpsi), math.cos(dpsi)]])
    p1, p2 = (R @ (pts_old - origin).T).T
    y0 = p1[1] - p1[0] * (p2[1] - p1[1]) / (p2[0] - p1[0])
    assert moved.lateral_offset_m == pytest.approx(y0, abs=1e-12)
    assert moved.heading_rad == pytest.approx(0.05 - dpsi, abs=1e-12)


def test_single_point_fixes_after_rtk_move_the_gnss_error_not_the_vehicle():
    """RTK drops to single and the fixes jump 1.5 m: the filter puts the jump into the GNSS error
    state (reset at the quality change), the position moves by centimetres, not metres."""
    params = FuserParams()
    st = _fuser_on_line(params, y_true=0.0)
    st = replace(st, gnss_quality="rtk-fixed", gnss_error=(0.011, params.tau_rtk_fixed_s))
    p_before = st.est.x[:2].copy()
    for k in range(1, 11):
        t = int(k * 0.1 * NS)
        e, n = p_before[0] + 0.083 * k + 1.2, p_before[1] + 0.9  # truth drives east; fixes 1.5 m off
        lat, lon, _ = DATUM.to_geodetic(e, n, 0.0)
        st, res = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "single", speed_mps=0.83,
                                                  course_rad=math.pi / 2), params)
        assert res[0][1].accepted
    assert st.counters["gnss_quality_changes"] == 1
    truth = p_before + np.array([0.83, 0.0])
    assert np.hypot(*(st.est.x[:2] - truth)) < 0.10
    assert np.hypot(st.est.x[model.G_E] - 1.2, st.est.x[model.G_N] - 0.9) < 0.15


def test_configuration_and_input_errors_say_what_and_where(tmp_path):
    from rowpilot.errors import ConfigError
    from rowpilot.nodes.fuser.node import load_map

    with pytest.raises(ConfigError, match=r"fuser.params.ab_a_lat_deg: guidance 'ab' needs ab_a_lat_deg"):
        fuser.empty(FuserParams(guidance="ab", ab_b_lat_deg=31.0, ab_b_lon_deg=-83.0))
    bad = tmp_path / "rows.json"
    bad.write_text("[[31.0, -83.0], [31.0]]")
    with pytest.raises(ConfigError, match=r"rows.json: fuser.params.map_file: expected a JSON list"):
        load_map(str(bad), DATUM, 0.9)
    # a fix with a quality nobody knows is counted and dropped, not fatal
    st, res = fuser.on_gnss(fuser.empty(FuserParams()), fuser.GnssObs(0, 31.0, -83.0, "rtk-fixd"), FuserParams())
    assert res == [] and st.est is None and st.counters == {"gnss_bad_quality": 1}


def test_map_guidance_follows_a_curved_row():
    """A sinusoidal row (15 cm, 60 m): the cross-track error is measured from the curve, not its chord."""
    xs = np.arange(0.0, 60.5, 0.5)
    path = np.stack([xs, 0.15 * np.sin(2 * np.pi * xs / 60.0)], axis=1)
    line = GuidanceLine.from_path(path, 0.9)
    for x in (7.5, 15.0, 33.0):
        y_row = 0.15 * math.sin(2 * math.pi * x / 60.0)
        assert line.offset_of((x, y_row + 0.05)) == pytest.approx(0.05, abs=2e-3)
        k1 = line.nearest_row((x, y_row + 0.9 + 0.1))
        assert k1 == 1


def test_state_carries_the_mapped_row_curvature_as_driven():
    """The same sinusoidal row: kappa = y'' / (1 + y'^2)^1.5 of y = A sin(2 pi x / lambda), and the
    sign flips when the line is driven the other way (after a headland turn)."""
    A, lam = 0.15, 60.0
    xs = np.arange(0.0, 60.5, 0.5)
    line = GuidanceLine.from_path(np.stack([xs, A * np.sin(2 * np.pi * xs / lam)], axis=1), 0.9)
    x = 15.0  # the crest: y' = 0, y'' = -A (2 pi / lambda)^2
    params = FuserParams(guidance="map")
    est = ekf.Estimate(np.array([x, A, 0.0, 0.83, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), np.eye(model.NX) * 1e-4, 0)
    st = replace(fuser.empty(params), datum=DATUM, est=est, line=line, yaw_known=True)
    kappa = -A * (2 * np.pi / lam) ** 2
    assert fuser.output(st, 0, params).line_curvature_1pm == pytest.approx(kappa, rel=0.02)
    back = replace(st, direction=-1)
    assert fuser.output(back, 0, params).line_curvature_1pm == pytest.approx(-kappa, rel=0.02)


def test_a_fix_at_latitude_1000_never_starts_the_filter_nor_sets_its_datum():
    """Issue 20: with the receiver silent, a Fix at 1000 deg started the fuser (the rover swung 44 cm)."""
    st = fuser.empty(FuserParams())
    for lat, lon in ((1000.0, 5.0), (52.0, 181.0), (-90.5, 0.0)):
        st, results = fuser.on_gnss(st, fuser.GnssObs(1_000_000_000, lat, lon, "rtk-fixed"), FuserParams())
        assert results == [] and st.est is None and st.datum is None
    assert st.counters["gnss_implausible"] == 3
    st, _ = fuser.on_gnss(st, fuser.GnssObs(2_000_000_000, 52.0, 5.0, "rtk-fixed"), FuserParams())
    assert st.datum is not None and abs(st.datum.lat_deg - 52.0) < 1e-12
