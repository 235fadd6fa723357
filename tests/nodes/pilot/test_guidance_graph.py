"""fuser and pilot in a real graph: real F9P fixes in on Zenoh, steering commands out; when the
fixes stop, the state goes stale and the pilot stops the rover."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.source import to_message
from rowpilot.messages import encode, encoding_for
from rowpilot.messages.common import Health
from rowpilot.messages.gnss import Fix
from rowpilot.messages.state import State
from rowpilot.messages.steer import SteerCmd
from rowpilot.testing import BusProbe, launch_graph

LOG = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"

GRAPH = """
namespace: test/guidance
nodes:
  - name: fuser
    run: rowpilot.nodes.fuser
    params: {{guidance: ab, ab_a_lat_deg: {lat}, ab_a_lon_deg: {lon}, ab_b_lat_deg: {lat}, ab_b_lon_deg: {lon2}}}
    inputs: {{fix: gnss/fix}}
    outputs: [state]
  - name: pilot
    run: rowpilot.nodes.pilot
    inputs: {{state: state}}
    outputs: {{cmd: steer/cmd}}
"""


@pytest.mark.skipif(not LOG.exists(), reason=f"needs ../shared/data/nmea/nmea_navsat_driver ({LOG} absent)")
def test_fixes_become_state_and_commands_and_stale_state_stops_the_rover(tmp_path):
    fixes, _ = nmea.decode_bytes(LOG.read_bytes())
    assert len(fixes) >= 100 and all(f.quality == "rtk-fixed" for f in fixes)
    lat, lon = fixes[0].lat_deg, fixes[0].lon_deg
    yaml_text = GRAPH.format(lat=lat, lon=lon, lon2=lon + 0.001)  # an AB line due east through the rover
    with launch_graph(yaml_text, tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["state", "steer/cmd", "node/fuser/health", "node/pilot/health"]) as probe:
        for name in ("fuser", "pilot"):
            probe.wait(f"node/{name}/health", timeout_s=30,
                       where=lambda h: isinstance(h, Health) and h.state in ("running", "waiting"))
        pub = probe.publisher("gnss/fix")
        for fx in fixes[:15]:  # 1.5 s of the real receiver, restamped to now, at its 10 Hz... 2 Hz log sped up
            msg = to_message(fx, time.time_ns())
            pub.put(encode(msg), encoding=encoding_for(Fix))
            time.sleep(0.1)
        last_fix = time.monotonic()
        st = probe.wait("state", timeout_s=5, where=lambda s: isinstance(s, State) and s.valid)
        assert st.gnss_quality == "rtk-fixed" and "gnss:rtk-fixed" in st.sources
        assert abs(st.xte_m) < 0.05 and st.xte_sigma_m < 0.05  # the line runs through the rover
        assert abs(st.lat_deg - lat) < 1e-6 and abs(st.lon_deg - lon) < 1e-6
        go = probe.wait("steer/cmd", timeout_s=5, where=lambda c: isinstance(c, SteerCmd) and c.steer_on)
        assert go.speed_mps > 0.5 and go.mode == "pure-pursuit"
        n_before = len(probe.received["steer/cmd"])
        stop = probe.wait("steer/cmd", timeout_s=5, count=1,
                          where=lambda c: isinstance(c, SteerCmd) and c.reason == "stale"
                          and probe.received["steer/cmd"].index(c) >= n_before)
        waited = time.monotonic() - last_fix
        assert stop.speed_mps == 0.0 and not stop.steer_on
        assert 0.3 <= waited <= 1.5, waited  # stale_s = 0.5 after the last state, plus a 10 Hz tick and transport
