"""The base station stops every rover, or one: `rowpilot base` reads `stop | pause | resume [ROVER|all]
[REASON]` on its standard input, each rover's launcher confirms, and its line shows who, when, why."""
from __future__ import annotations

import subprocess
import sys
import threading
import time

from rowpilot.messages.common import LaunchStatus
from rowpilot.swarm.base import parse_command
from rowpilot.testing import BusProbe, launch_graph

ROVER = """
namespace: rover/{k}
nodes:
  - {{name: source, run: rowpilot.drivers.demo.source, outputs: [count]}}
"""


def test_commands_typed_at_the_base_name_every_rover_or_one():
    assert parse_command("stop all fence down") == ("stop", None, "fence down")
    assert parse_command("pause 2") == ("pause", "rover/2", "")
    assert parse_command("resume rover/3 clear now") == ("resume", "rover/3", "clear now")
    assert parse_command("stop") == ("stop", None, "")
    assert parse_command("hello") is None


class Lines:
    def __init__(self, proc):
        self.lines, self.cond = [], threading.Condition()
        threading.Thread(target=self.pump, args=(proc.stdout,), daemon=True).start()

    def pump(self, stream):
        for line in stream:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()

    def wait(self, pred, timeout_s=15.0):
        end = time.monotonic() + timeout_s
        with self.cond:
            while True:
                found = [x for x in self.lines if pred(x)]
                if found:
                    return found[-1]
                if time.monotonic() > end:
                    raise TimeoutError("\n".join(self.lines[-30:]))
                self.cond.wait(0.1)


def test_the_base_station_stops_every_rover_then_resumes_one(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with launch_graph(ROVER.format(k=1), tmp_path / "a") as r1:
        # rover 2 links to rover 1's hub (as rovers link to a router): the base reaches both through it
        with launch_graph(ROVER.format(k=2) + f"bus: {{connect: [{r1.hub}]}}\n", tmp_path / "b") as r2:
            r1.wait_output("every node is up", 30)
            r2.wait_output("every node is up", 30)
            base = subprocess.Popen([sys.executable, "-m", "rowpilot", "base", "--connect", r1.hub, "--picture", "",
                                     "--every", "0.3", "--operator", "ann@base"],
                                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            out = Lines(base)
            try:
                out.wait(lambda x: x.startswith("rover/2: joined"))
                out.wait(lambda x: x.startswith("rover/1: joined"))
                base.stdin.write("stop all fence down\n")
                base.stdin.flush()
                for k in (1, 2):
                    line = out.wait(lambda x, k=k: x.startswith(f"rover/{k}: STOPPED (held by stop by ann@base"))
                    assert "(base): fence down" in line and "confirmed by launch" in line, line
                r1.wait_output("operator: stop latched", 5)
                r2.wait_output("operator: stop latched", 5)
                base.stdin.write("resume 2 clear\n")
                base.stdin.flush()
                out.wait(lambda x: x.startswith("rover/2: running"))
                # rover 1 stays stopped, and the base's status line says by whom
                line = out.wait(lambda x: x.startswith("rover/1: joined, no state yet STOPPED: stop by ann@base"))
                assert line.endswith("(base): fence down"), line
                with BusProbe(r1.hub, "rover/1", ["launch/status"]) as p1:
                    st = p1.wait("launch/status", where=lambda s: isinstance(s, LaunchStatus))
                    assert st.operator.mode == "stop" and st.operator.holds[0].via == "base"
                with BusProbe(r2.hub, "rover/2", ["launch/status"]) as p2:
                    st = p2.wait("launch/status", where=lambda s: isinstance(s, LaunchStatus))
                    assert st.operator.mode == "run" and st.operator.last.startswith("resume by ann@base")
            finally:
                base.stdin.close()
                base.terminate()
                base.wait(10)
