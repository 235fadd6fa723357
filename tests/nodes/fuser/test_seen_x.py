"""A line is best known where the camera saw it (RowsMsg.seen_x_m, fuser vision_offset_at "seen"):
its offset at the axle carries the distance ahead times the angle's error as well, an error
correlated with the angle's that an update at the axle with independent sigmas cannot undo."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.fuser import ekf, fuser, model
from rowpilot.nodes.fuser.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(31.4667, -83.5167, 110.0)
NS = 1_000_000_000
SEEN_X, SIGMA_SEEN, SIGMA_ANGLE = 1.2, 0.01, 0.05  # seed 000's rig: ~1.2 m ahead, 1 cm there, 3 deg


def _outage_rms(params, seconds=30.0, off_m=0.05, seed=0):
    """RMS (m) of the fuser's lateral position error over a single-point outage (fixes 0.5 m white)
    with a rows line per 0.1 s whose error is SIGMA_SEEN at SEEN_X ahead and SIGMA_ANGLE in angle;
    the truth drives straight east off_m left of the row."""
    line = GuidanceLine((0.0, 0.0), 0.0, params.row_spacing_m, "ab")
    P = np.diag([0.015, 0.015, 0.003, 0.02, 0.005, 0.005, 0.05, 1.0, 1.0, 0.0, 0.0]) ** 2
    x0 = np.array([10.0, off_m, 0.0, 0.83, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    st = replace(fuser.empty(params), datum=DATUM, est=ekf.Estimate(x0, P, 0), line=line, yaw_known=True,
                 gnss_quality="single", gnss_error=(1.2, params.tau_single_s))
    rng = np.random.default_rng(seed)
    errors = []
    for k in range(1, int(seconds * 10) + 1):
        t = int(k * 0.1 * NS)
        st = fuser.on_command(st, fuser.CommandObs(t, 0.83, 0.0), params)
        lat, lon, _ = DATUM.to_geodetic(10.0 + 0.83 * k * 0.1 + rng.normal(0, 0.5), off_m + rng.normal(0, 0.5), 0.0)
        st, _ = fuser.on_gnss(st, fuser.GnssObs(t, float(lat), float(lon), "single", speed_mps=0.83,
                                                course_rad=math.pi / 2 + rng.normal(0, 0.03)), params)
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
