"""Our decoder on the simulator's receiver model (rowpilot.sim.gnss): the NMEA the closed loop runs on.

The simulator reports what each epoch meant (position, quality); our fixes must say the same, to
the 7 decimals of arc-minutes it prints, through an RTK outage and with injected receiver faults.
"""
from __future__ import annotations

import math

import pytest

from rowpilot.drivers.gnss.nmea import decode_bytes
from rowpilot.sim import gnss as sim_gnss

QUALITY = {"fixed": "rtk-fixed", "float": "rtk-float", "dgps": "dgps", "single": "single", "none": "none"}
T0_NS = 1_765_000_000 * 10**9  # 2025-12-06T05:46:40Z
DATUM = (48.77, 8.91, 420.0)
HALF_DIGIT_DEG = 0.5e-7 / 60.0  # half the last printed digit of the minutes


def run(params, n=300):
    state, data, reports = sim_gnss.GnssState(seed=3), b"", []
    for k in range(n):
        t_ns = T0_NS + k * 100_000_000
        s = 0.8 * k * 0.1  # 0.8 m/s north-east, yawing slowly
        state, wire, rep = sim_gnss.epoch(state, t_ns, (s, s, 1.0), (0.8, 0.8), 0.3 + 0.001 * k, DATUM, params)
        data += wire
        reports.append(rep)
    return state, data, reports


def test_every_simulated_epoch_decodes_to_its_position_and_quality_through_an_outage():
    params = sim_gnss.GnssParams(script=(sim_gnss.Degradation(10.0, 20.0, "single"),), reconverge_s=5.0)
    _, data, reports = run(params)
    fixes, counts = decode_bytes(data)
    assert len(fixes) == len(reports) == 300
    assert counts["bad_checksum"] == counts["truncated"] == counts["bad_field"] == 0
    seen = set()
    for f, r in zip(fixes, reports):
        assert f.time_ns == r.t_ns
        assert f.quality == QUALITY[r.quality]
        seen.add(f.quality)
        assert abs(f.lat_deg - r.lat_deg) <= HALF_DIGIT_DEG + 1e-12
        assert abs(f.lon_deg - r.lon_deg) <= HALF_DIGIT_DEG + 1e-12
        assert f.alt_m + f.geoid_sep_m == pytest.approx(r.alt_m, abs=1e-3)
        assert f.lat_sigma_m == pytest.approx(max(r.sigma_m, 0.005), abs=1e-3)
        assert f.speed_mps == pytest.approx(0.8 * math.sqrt(2), abs=0.05)
        if f.quality in ("rtk-fixed", "rtk-float"):
            assert f.heading_deg is not None
    assert seen == {"rtk-fixed", "single", "rtk-float"}


def test_injected_receiver_faults_are_counted_and_never_become_fixes():
    params = sim_gnss.GnssParams(garble_probability=0.05, truncate_probability=0.05, drop_probability=0.02)
    state, data, reports = run(params)
    fixes, counts = decode_bytes(data)
    assert state.garbled > 0 and state.truncated > 0 and state.dropped > 0
    broken = counts["bad_checksum"] + counts["truncated"] + counts["no_checksum"] + counts["bad_field"]
    # a sentence both garbled and truncated counts once
    assert max(state.garbled, state.truncated) <= broken <= state.garbled + state.truncated
    assert counts["accepted"] == 5 * 300 - state.dropped - broken
    by_ns = {r.t_ns: r for r in reports}
    for f in fixes:  # whatever survived is exactly what the receiver meant
        r = by_ns[f.time_ns] if f.time_ns is not None else None
        if r is not None and f.lat_deg is not None:
            assert abs(f.lat_deg - r.lat_deg) <= HALF_DIGIT_DEG + 1e-12
            assert f.quality == QUALITY[r.quality]
