"""The pilot obeys the operator in a launched graph, and a pilot killed after a stop comes back stopped."""
from __future__ import annotations

import os
import signal
import subprocess
import sys

from rowpilot.messages.common import Health
from rowpilot.messages.steer import SteerCmd
from rowpilot.testing import BusProbe, launch_graph

GRAPH = """
namespace: test/pilot-op
nodes:
  - name: pilot
    run: rowpilot.nodes.pilot
    inputs: {state: state}
    outputs: {cmd: steer/cmd}
    restart: {policy: on-failure, backoff_s: 0.2}
"""


def cli(command, hub):
    return subprocess.run([sys.executable, "-m", "rowpilot", command, "--hub", hub, "--rover", "test/pilot-op",
                           "--operator", "ann@test", "--reason", "why"], capture_output=True, text=True, timeout=30)


def test_a_pilot_restarted_after_a_stop_commands_the_stop_from_its_first_command(tmp_path):
    with launch_graph(GRAPH, tmp_path) as g, BusProbe(g.hub, g.namespace, ["steer/cmd", "node/pilot/health"]) as probe:
        first = probe.wait("steer/cmd", timeout_s=30, where=lambda c: isinstance(c, SteerCmd))
        assert first.reason == "no-state"  # no state: it stops on its own, for its own reason
        r = cli("stop", g.hub)
        assert r.returncode == 0, r.stdout + r.stderr
        probe.wait("steer/cmd", timeout_s=5, where=lambda c: isinstance(c, SteerCmd) and c.reason == "operator-stop")
        h = probe.wait("node/pilot/health", timeout_s=5, where=lambda h: isinstance(h, Health)
                       and h.counters.get("operator_stop") == 1)
        os.kill(h.pid, signal.SIGKILL)
        g.wait_output("pilot: restarting", timeout_s=10)
        n = len(probe.received["steer/cmd"])
        probe.wait("node/pilot/health", timeout_s=30, where=lambda x: isinstance(x, Health) and x.pid != h.pid)
        again = probe.wait("steer/cmd", timeout_s=10, count=n + 5)
        after = [c for c in probe.received["steer/cmd"][n:] if isinstance(c, SteerCmd)]
        assert after and all(c.reason == "operator-stop" and not c.steer_on for c in after), [c.reason for c in after]
        assert again.reason == "operator-stop"
        r = cli("resume", g.hub)
        assert r.returncode == 0, r.stdout + r.stderr
        m = len(probe.received["steer/cmd"])
        probe.wait("steer/cmd", timeout_s=5, count=m + 1, where=lambda c: isinstance(c, SteerCmd) and c.reason == "no-state")
