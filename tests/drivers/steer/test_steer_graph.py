"""The steer node in a real graph: SteerCmd on Zenoh in, AgOpenGPS frames on a pty out, status back."""
from __future__ import annotations

import math
import time


from rowpilot.messages import encode, encoding_for
from rowpilot.messages.common import Health
from rowpilot.messages.steer import SteerCmd, SteerStatus
from rowpilot.drivers.steer import protocol
from rowpilot.testing import BusProbe, launch_graph

def test_steer_node_writes_commands_stops_when_they_go_stale_and_on_shutdown(tmp_path, linked_pty, graphs):
    frames_from = linked_pty.steer_frames
    with launch_graph(graphs.yaml("test/steer", graphs.steer(linked_pty.path)), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["steer/status", "node/steer/health"]) as probe:
        probe.wait("node/steer/health", timeout_s=30, where=lambda h: isinstance(h, Health) and h.state == "running")
        first = frames_from(0.35)
        assert first and all(not f.steer_on and f.speed_kmh == 0 for _, f in first)  # stops before any command
        pub = probe.publisher("steer/cmd")
        sent = []
        for k in range(8):  # 20 Hz for 0.4 s: 2 deg left, 1.5 m/s
            cmd = SteerCmd(stamp_ns=time.time_ns(), seq=k + 1, steer_angle_rad=math.radians(2.0),
                           speed_mps=1.5, steer_on=True, xte_m=-0.04)
            pub.put(encode(cmd), encoding=encoding_for(SteerCmd))
            sent.append(time.monotonic())
            time.sleep(0.05)
        got = frames_from(0.6)
        on = [(t, f) for t, f in got if f.steer_on]
        assert len(on) >= 6
        f = on[0][1]
        assert (f.steer_angle_deg, f.speed_kmh, f.xte_cm) == (-2.0, 5.4, 4.0)  # wire: + = right
        stop_at = next(t for t, f in got if not f.steer_on and t > on[-1][0])
        # the last command left the test at sent[-1]; it crosses Zenoh and a process first
        assert 0.19 <= stop_at - sent[-1] <= 0.45, stop_at - sent[-1]  # + Zenoh and a shared CPU

        # the module reports: 1.25 deg right, no IMU
        payload = ((125).to_bytes(2, "little", signed=True) + (9999).to_bytes(2, "little", signed=True)
                   + (8888).to_bytes(2, "little", signed=True) + bytes((0b11, 40)))
        linked_pty.write(protocol.frame(protocol.PGN_FROM_AUTOSTEER, payload))
        st = probe.wait("steer/status", timeout_s=5, where=lambda s: isinstance(s, SteerStatus) and s.link == "ok")
        assert math.isclose(st.actual_steer_angle_rad, -math.radians(1.25)) and st.pwm == 40
        assert st.watchdog_tripped and not st.last_sent_steer_on
        h = probe.wait("node/steer/health", timeout_s=5,
                       where=lambda h: isinstance(h, Health) and h.counters.get("watchdog_trips", 0) >= 1)
        assert h.counters["frames_sent"] > 10
        assert h.state == "watchdog-tripped"  # `rowpilot nodes` shows the vehicle held stopped

        # shutdown: a stop is the last thing on the line
        frames_from(0.05)
        g.stop()
        tail = frames_from(0.5)
        assert tail and not tail[-1][1].steer_on and tail[-1][1].speed_kmh == 0.0
