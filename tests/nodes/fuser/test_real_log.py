"""The fuser on a real receiver: the F9P log of ../shared/data/nmea/nmea_navsat_driver (2 Hz, RTK
fixed, a rover creeping 25 cm in a minute), through the real NMEA parser and the node's adapter."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.source import to_message
from rowpilot.nodes.fuser import fuser
from rowpilot.nodes.fuser.node import gnss_obs
from rowpilot.nodes.fuser.params import FuserParams

LOG = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"


@pytest.mark.skipif(not LOG.exists(), reason=f"needs ../shared/data/nmea/nmea_navsat_driver ({LOG} absent)")
def test_fuser_follows_a_real_rtk_fixed_receiver():
    fixes, _ = nmea.decode_bytes(LOG.read_bytes())
    assert len(fixes) == 120
    p = FuserParams()
    st = fuser.empty(p)
    miss, speed_err = [], []
    for fx in fixes:
        st, res = fuser.on_gnss(st, gnss_obs(to_message(fx, fx.time_ns)), p)
        assert all(r.accepted for _, r in res)
        e, n, _ = st.datum.to_enu(fx.lat_deg, fx.lon_deg)
        miss.append(np.hypot(st.est.x[0] - e, st.est.x[1] - n))
        speed_err.append(st.est.x[3] - fx.speed_mps)
    assert st.gnss_quality == "rtk-fixed" and st.counters == {}
    assert np.sqrt(np.mean(np.square(miss[10:]))) < 0.002  # RTK fixed: the fix is the position
    assert np.max(np.abs(speed_err[10:])) < 0.01  # and its speed over ground the speed
    # 1-sigma from the quality table (no GST in this log): about the F9P's 1 cm CEP
    sigma = np.sqrt(st.est.P[0, 0])
    assert 0.005 < sigma < 0.015
    out = fuser.output(st, fixes[-1].time_ns, p)
    assert abs(out.lat_deg - fixes[-1].lat_deg) < 2e-8 and abs(out.lon_deg - fixes[-1].lon_deg) < 2e-8
    assert not out.valid  # a creeping rover with no HDT and no line never learns its heading
