"""The fuser tests' drive along a known curve: the one loop test_follow.py and test_follow_edge.py share."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from rowpilot.nodes.fuser import fuser

NS = 1_000_000_000


def _drive_ab(params, datum, y_of_x, slope_of_x, lines, seconds: float, seed: int = 0, speed_mps: float = 0.83,
              **line_params):
    """10 Hz: a command, an RTK fix (1 cm noise, with HDT and course) of a vehicle driving exactly on
    y = y_of_x(x) from x = 1 m at speed_mps, then the vision lines `lines(t, rng)` gives, as
    [(source, lateral_offset_m, heading_rad)], each at confidence 0.9; an AB line along y = 0 from
    `datum` (line_params: more FuserParams, e.g. row_spacing_m). Returns [(t, Output, y)]."""
    rng = np.random.default_rng(seed)
    p = replace(params, guidance="ab", datum_lat_deg=datum.lat_deg, datum_lon_deg=datum.lon_deg,
                datum_alt_m=datum.alt_m, ab_a_lat_deg=datum.lat_deg, ab_a_lon_deg=datum.lon_deg,
                ab_b_lat_deg=datum.lat_deg, ab_b_lon_deg=datum.lon_deg + 0.01, **line_params)
    st = fuser.empty(p)
    out = []
    for k in range(int(seconds * 10)):
        t = k * 0.1
        ns = int(round(t * NS))
        x = 1.0 + speed_mps * t
        y = float(y_of_x(x))
        yaw = math.atan(float(slope_of_x(x)))
        st = fuser.on_command(st, fuser.CommandObs(ns, speed_mps, 0.0), p)
        lat, lon, _ = datum.to_geodetic(x + rng.normal(0, 0.01), y + rng.normal(0, 0.01), 0.0)
        st, _ = fuser.on_gnss(st, fuser.GnssObs(ns, float(lat), float(lon), "rtk-fixed", sigma_east_m=0.01,
                                                sigma_north_m=0.01, speed_mps=speed_mps,
                                                course_rad=0.5 * math.pi - yaw, heading_rad=0.5 * math.pi - yaw), p)
        for source, y0, phi in lines(t, rng):
            st, _ = fuser.on_line(st, fuser.LineObs(ns, source, y0, phi, 0.9), p)
        out.append((t, fuser.output(st, ns, p), y))
    return out


@pytest.fixture
def drive_ab():
    return _drive_ab
