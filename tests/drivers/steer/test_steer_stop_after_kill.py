"""Issue 20: stop bytes on the serial link <= 200 ms after the last command, measured through a pilot
kill, as `rowpilot eval chaos` measures it: the simulated world (sim_steer, driven clock) reads the
real steer driver's bytes from a real pty; a stand-in pilot commands at 20 Hz on the graph's clock
and is SIGKILLed; the time is sim time from the last command to the first pose that read a stop.

Where the default graph's 150 ms watchdog lost time on a driven clock (10 ms ticks): the trip came on
the tick after the deadline (stale was "more than" watchdog_s), and a command was only seen at the
next tick (the loop slept on the clock), so the watchdog counted from 10 ms after it arrived.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time

from rowpilot.testing import launch_graph

PILOT = '''
import dataclasses, os, sys

from rowpilot.messages.steer import SteerCmd
from rowpilot.process import run_spec
from rowpilot.spec import SPEC_ENV, NodeSpec


def main(node):
    for now in node.every(0.05):  # the default graph's pilot: 20 Hz on the clock
        node.publish("cmd", SteerCmd(stamp_ns=now, steer_angle_rad=0.01, speed_mps=0.5, steer_on=True))


if __name__ == "__main__":
    sys.exit(run_spec(dataclasses.replace(NodeSpec.from_json(os.environ[SPEC_ENV]), module="__main__")))
'''



def graph(graphs, tmp) -> str:
    return graphs.yaml("stopkill/1", graphs.sim_steer(f"{tmp}/steer", rate=1.0), graphs.steer(f"{tmp}/steer", watchdog_s=0.15),
                       {"name": "pilot", "cmd": [sys.executable, f"{tmp}/standin_pilot.py"],
                        "restart": {"policy": "always", "max_restarts": 10, "backoff_s": 0.2, "backoff_max_s": 0.2},
                        "outputs": {"cmd": "steer/cmd"}}, clock="driven")


class Watch:
    """The sim clock, the commands (sim time at arrival) and the poses' steer_on, as eval chaos keeps them."""

    def __init__(self, session, ns):
        self.lock, self.clock_ns, self.cmds, self.poses, self.status = threading.Lock(), 0, [], [], None

        def on_clock(s):
            self.clock_ns = json.loads(s.payload.to_bytes())["stamp_ns"]

        def on_cmd(s):
            with self.lock:
                self.cmds.append((time.monotonic(), self.clock_ns, json.loads(s.payload.to_bytes())["stamp_ns"]))

        def on_pose(s):
            p = json.loads(s.payload.to_bytes())
            with self.lock:
                self.poses.append((time.monotonic(), p["stamp_ns"], p["steer_on"]))

        def on_status(s):
            self.status = json.loads(s.payload.to_bytes())

        self.subs = [session.declare_subscriber(f"{ns}/{k}", f) for k, f in
                     (("clock", on_clock), ("steer/cmd", on_cmd), ("sim/pose", on_pose), ("launch/status", on_status))]

    def pilot_pid(self):
        st = self.status or {"nodes": []}
        return next((n["pid"] for n in st["nodes"] if n["name"] == "pilot" and n["state"] == "running"), None)

    def steering_since(self, t):
        with self.lock:
            return any(w > t and on for w, _, on in self.poses)


def test_stop_reaches_the_link_within_200ms_of_the_last_command_after_a_pilot_kill(tmp_path, graphs, poll):
    import zenoh  # noqa: F401 -- the session comes from the runtime's config
    from rowpilot.bus import BusConfig, open_session

    (tmp_path / "standin_pilot.py").write_text(PILOT)
    with launch_graph(graph(graphs, tmp_path), tmp_path) as g:
        session = open_session(BusConfig(hub=g.hub))
        w = Watch(session, g.namespace)
        try:
            stops = []
            for _ in range(4):
                t_on = time.monotonic()
                assert poll(lambda: w.pilot_pid() and w.steering_since(t_on + 0.5), 40), g.output()[-3000:]
                time.sleep(0.5)  # commands flowing for a while
                pid = w.pilot_pid()
                t_kill = time.monotonic()
                os.kill(pid, signal.SIGKILL)
                assert poll(lambda: any(not on for wall, _, on in w.poses if wall > t_kill), 5), "no stop"
                with w.lock:
                    last = [c for c in w.cmds if c[0] <= t_kill + 0.05][-1]
                    off = next(p for p in w.poses if p[0] > last[0] and not p[2])
                # from the sim time the command arrived (eval chaos) and from its own stamp
                stops.append(((off[1] - last[1]) / 1e6, (off[1] - last[2]) / 1e6))
        finally:
            for s in w.subs:
                s.undeclare()
            session.close()
    arrived = sorted(a for a, _ in stops)
    stamped = [b for _, b in stops]
    # nominal: the trip at 150 ms, read by the world at its next tick, the pose every 20 ms: 160-180
    # (before: the trip a tick late and the watchdog counting from a tick after the command: 180-200)
    assert max(arrived) <= 200 and max(stamped) <= 200, stops
    assert arrived[len(arrived) // 2] <= 180, stops
    assert min(arrived) >= 145, stops  # the watchdog did not fire early either
