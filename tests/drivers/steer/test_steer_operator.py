"""An operator's stop reaches the steering module: `rowpilot stop` in one process, the steer driver
in another (a real launcher, a real hub, a real pty), the pilot's commands still coming."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

from rowpilot.messages import encode, encoding_for
from rowpilot.messages.common import Health, LaunchStatus
from rowpilot.messages.steer import SteerCmd
from rowpilot.testing import BusProbe, launch_graph


def graph(graphs, port) -> str:
    return graphs.yaml("test/op", {**graphs.steer(port), "restart": {"policy": "on-failure", "backoff_s": 0.2}},
                       {"name": "monitor", "run": "rowpilot.drivers.monitor", "params": {"picture": "", "period_s": 0.2}})


class Pilot:
    """Driving commands at 20 Hz (2 deg left, 1.5 m/s), as a pilot would, until stopped."""

    def __init__(self, probe: BusProbe):
        self.pub, self.stop, self.k = probe.publisher("steer/cmd"), threading.Event(), 0
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self):
        while not self.stop.wait(0.05):
            self.k += 1
            cmd = SteerCmd(stamp_ns=time.time_ns(), seq=self.k, steer_angle_rad=math.radians(2.0), speed_mps=1.5,
                           steer_on=True)
            self.pub.put(encode(cmd), encoding=encoding_for(SteerCmd))


def operator(command, hub, *args, pty=None, after_s=0.6):
    """Run `rowpilot COMMAND`; with pty, read the frames meanwhile and for after_s once it returned.
    Returns (the process, the frames read after it returned)."""
    p = subprocess.Popen([sys.executable, "-m", "rowpilot", command, "--hub", hub, "--rover", "test/op",
                          "--operator", "ann@test", *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    while pty is not None and p.poll() is None:
        pty.steer_frames(0.02)  # the frames written before it returned (the stop may come first)
    out, _ = p.communicate(timeout=30)
    p.stdout_text = out
    return p, (pty.steer_frames(after_s) if pty is not None else [])


def test_a_stop_is_written_at_once_held_through_a_driver_restart_and_undone_by_resume(tmp_path, linked_pty, graphs):
    with launch_graph(graph(graphs, linked_pty.path), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["node/steer/health", "launch/status"]) as probe:
        probe.wait("node/steer/health", timeout_s=30, where=lambda h: isinstance(h, Health) and h.state == "running")
        pilot = Pilot(probe)
        try:
            assert any(f.steer_on for _, f in linked_pty.steer_frames(0.5))  # driving
            r, held = operator("stop", g.hub, "--reason", "fence down", pty=linked_pty)
            sent_by = time.monotonic()
            assert r.returncode == 0, r.stdout_text
            assert "test/op: STOPPED (held by stop by ann@test" in r.stdout_text and "fence down" in r.stdout_text
            # once it is confirmed every frame is a stop, although the pilot keeps commanding
            assert held and all(not f.steer_on and f.speed_kmh == 0 for _, f in held), held[:3]
            assert len(held) >= 5  # at the module's rate, not silence
            st = probe.wait("launch/status", timeout_s=5, where=lambda s: isinstance(s, LaunchStatus)
                            and s.operator is not None and s.operator.mode == "stop")
            hold = st.operator.holds[0]
            assert (hold.operator, hold.reason, hold.via) == ("ann@test", "fence down", "cli")
            assert time.time_ns() - hold.stamp_ns < (time.monotonic() - sent_by + 30) * 1e9
            h = probe.wait("node/steer/health", timeout_s=5, where=lambda h: isinstance(h, Health)
                           and h.state == "operator-stop")
            assert h.counters.get("operator_stop") == 1

            # the driver dies and comes back: it learns the stop before it writes anything
            os.kill(h.pid, signal.SIGKILL)
            # every frame from the kill on, through the new driver's first ones, is a stop
            after = []
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not any(
                    isinstance(x, Health) and x.pid != h.pid for x in probe.received["node/steer/health"]):
                after += linked_pty.steer_frames(0.1)
            after += linked_pty.steer_frames(0.6)
            assert "steer: restarting" in g.output()
            assert len(after) >= 5 and all(not f.steer_on for _, f in after), [f.steer_on for _, f in after]
            probe.wait("node/steer/health", timeout_s=5, where=lambda x: isinstance(x, Health) and x.pid != h.pid
                       and x.state == "operator-stop")
            assert "operator: stop in force since before this start" in g.output()
            # the monitor's line says who stopped it, when and why
            g.wait_output("INFO t=", timeout_s=5)  # the monitor's lines (every 0.2 s)
            deadline, line = time.monotonic() + 5, None
            while line is None and time.monotonic() < deadline:
                line = next((x for x in g.output().splitlines() if x.startswith("[monitor") and "STOPPED" in x), None)
                time.sleep(0.05)
            assert line is not None, g.output()[-2000:]
            assert "STOPPED: stop by ann@test at " in line and "(cli): fence down  fix -" in line, line

            r, back = operator("resume", g.hub, "--reason", "clear", pty=linked_pty)
            assert r.returncode == 0 and "test/op: running" in r.stdout_text, r.stdout_text
            assert any(f.steer_on and f.speed_kmh == 5.4 for _, f in back)
        finally:
            pilot.stop.set()


def test_the_stop_bytes_are_on_the_wire_within_200_ms_of_the_commands_publication(tmp_path, linked_pty, graphs):
    from rowpilot import operator as op
    from rowpilot.messages.operator import OperatorCmd

    with launch_graph(graph(graphs, linked_pty.path), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["node/steer/health"]) as probe:
        probe.wait("node/steer/health", timeout_s=30, where=lambda h: isinstance(h, Health) and h.state == "running")
        pilot = Pilot(probe)
        pub = probe.publisher("operator/cmd")
        delays = []
        try:
            for k in range(5):
                driving = linked_pty.steer_frames(0.25)  # driving again (and the pty drained)
                assert driving[-1][1].steer_on, driving[-3:]
                stop = op.new_command("stop", "ann@test", via="test")
                t0 = time.monotonic()
                pub.put(encode(stop), encoding=encoding_for(OperatorCmd))
                got = linked_pty.steer_frames(0.3)
                first = next(t for t, f in got if not f.steer_on)
                assert all(not f.steer_on for t, f in got if t >= first)  # and nothing but stops after it
                delays.append(first - t0)
                pub.put(encode(op.new_command("resume", "ann@test", clears=[stop.id])),
                        encoding=encoding_for(OperatorCmd))
        finally:
            pilot.stop.set()
    # issue 19: 200 ms; bench/operator.py measures ~5 ms p99 on an idle machine, so this allows a loaded CI
    assert max(delays) <= 0.2, delays
