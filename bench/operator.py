"""Operator stop latency: from an `operator/cmd` stop's publication to the stop bytes on the serial link.

    python bench/operator.py [--runs 40] [--hub tcp/127.0.0.1:PORT]

A real graph (`rowpilot launch`, wall clock): the steer driver on a pty pair, its commands from this
process at 20 Hz (steer on, 2 deg, 1.5 m/s: a pilot driving). Each run puts an OperatorCmd stop on
`operator/cmd` (as `rowpilot stop` does, from this process's own Zenoh session) and timestamps the
put; a reader thread timestamps every PGN 254 frame on the pty's master end. Latency = the first
frame with steer off and speed 0 after the put - the put (one host, one monotonic clock). Then a
resume that names the stop, and driving frames again, before the next run (a random 0-100 ms more,
so that the stop's phase against the driver's 5 ms loop and 10 Hz frames sweeps).
Also `held_ok`: every frame in the 300 ms after each stop was a stop, though the commands kept coming.
Last line: `summary: stop_ms_p50=<x> stop_ms_p99=<x> stop_ms_max=<x> runs=<n> held_ok=<n>`.
"""
from __future__ import annotations

import argparse
import math
import os
import random
import select
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

from rowpilot import messages
from rowpilot import operator as op
from rowpilot.bus import BusConfig, open_session
from rowpilot.keys import full_key
from rowpilot.drivers.steer import protocol
from rowpilot.messages.operator import OperatorCmd
from rowpilot.messages.steer import SteerCmd
from rowpilot.testing import free_port

NS = "bench/operator"
GRAPH = """namespace: {ns}
bus: {{hub: "{hub}", shared_memory: false}}
nodes:
  - name: steer
    run: rowpilot.drivers.steer
    nice: -5
    params: {{port: "{port}"}}
    inputs: {{cmd: steer/cmd}}
    outputs: {{status: steer/status}}
"""


class Frames:
    """Every PGN 254 frame the driver writes, with its arrival time (monotonic s)."""

    def __init__(self, master: int):
        self.master, self.frames, self.cond, self.done = master, [], threading.Condition(), False
        threading.Thread(target=self.run, daemon=True).start()

    def run(self):
        state = protocol.ParserState()
        while not self.done:
            r, _, _ = select.select([self.master], [], [], 0.1)
            if r:
                t = time.monotonic()
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    return
                state, got, _ = protocol.parse(state, data)
                with self.cond:
                    self.frames += [(t, f) for f in got if isinstance(f, protocol.SteerData)]
                    self.cond.notify_all()

    def first(self, after: float, cond, timeout_s: float = 2.0):
        end = time.monotonic() + timeout_s
        with self.cond:
            while True:
                for t, f in self.frames:
                    if t >= after and cond(f):
                        return t
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self.cond.wait(left)

    def between(self, a: float, b: float):
        with self.cond:
            return [f for t, f in self.frames if a <= t <= b]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python bench/operator.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--hub", default=None, help="the graph's hub (default: a free port on 127.0.0.1)")
    a = ap.parse_args(argv)
    hub = a.hub or f"tcp/127.0.0.1:{free_port()}"
    tmp = Path(tempfile.mkdtemp(prefix="rowpilot-bench-operator-"))
    master, slave = os.openpty()
    tty.setraw(slave)
    link = tmp / "ttySTEER"
    os.symlink(os.ttyname(slave), link)
    (tmp / "graph.yaml").write_text(GRAPH.format(ns=NS, hub=hub, port=link))
    log = open(tmp / "launch.log", "wb")
    launcher = subprocess.Popen([sys.executable, "-m", "rowpilot", "launch", str(tmp / "graph.yaml")],
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    frames = Frames(master)
    session = open_session(BusConfig(hub=hub, shared_memory=False))
    stop_pilot = threading.Event()
    cmd_pub = session.declare_publisher(full_key(NS, "steer/cmd"))
    op_pub = session.declare_publisher(full_key(NS, "operator/cmd"))

    def pilot():
        k = 0
        while not stop_pilot.wait(0.05):
            k += 1
            c = SteerCmd(stamp_ns=time.time_ns(), seq=k, steer_angle_rad=math.radians(2.0), speed_mps=1.5, steer_on=True)
            cmd_pub.put(messages.encode(c), encoding=messages.encoding_for(SteerCmd))

    threading.Thread(target=pilot, daemon=True).start()
    rng = random.Random(0)
    lat, held_ok, lost = [], 0, 0
    try:
        if frames.first(time.monotonic(), lambda f: f.steer_on, timeout_s=60) is None:
            print(f"the steer driver never drove (see {tmp / 'launch.log'})", file=sys.stderr)
            return 1
        for _ in range(a.runs):
            time.sleep(0.2 + rng.uniform(0.0, 0.1))  # driving, at a random phase
            stop = op.new_command("stop", "bench@operator", "latency run", via="bench")
            payload = messages.encode(stop)
            t0 = time.monotonic()
            op_pub.put(payload, encoding=messages.encoding_for(OperatorCmd))
            t = frames.first(t0, lambda f: not f.steer_on and f.speed_kmh == 0.0)
            if t is None:
                lost += 1
            else:
                lat.append((t - t0) * 1e3)
                time.sleep(0.3)
                held = frames.between(t, t + 0.3)
                held_ok += bool(held) and all(not f.steer_on for f in held)
            resume = op.new_command("resume", "bench@operator", clears=[stop.id], via="bench")
            t1 = time.monotonic()
            op_pub.put(messages.encode(resume), encoding=messages.encoding_for(OperatorCmd))
            if frames.first(t1, lambda f: f.steer_on) is None:
                print("the driver did not drive again after a resume", file=sys.stderr)
                return 1
    finally:
        stop_pilot.set()
        frames.done = True
        session.close()
        launcher.terminate()
        try:
            launcher.wait(10)
        except subprocess.TimeoutExpired:
            launcher.kill()
        log.close()
        os.close(master)
        os.close(slave)
    if not lat:
        print("no stop reached the pty", file=sys.stderr)
        return 1
    lat.sort()
    p99 = statistics.quantiles(lat, n=100, method="inclusive")[98] if len(lat) > 1 else lat[0]
    print(f"operator stop -> stop bytes on the pty: median {statistics.median(lat):.1f} ms, "
          f"min {lat[0]:.1f}, max {lat[-1]:.1f} (n={len(lat)}, {lost} never arrived)")
    print(f"held: {held_ok} of {len(lat)} stops had only stop frames for 300 ms while the commands kept coming")
    print(f"summary: stop_ms_p50={statistics.median(lat):.1f} stop_ms_p99={p99:.1f} stop_ms_max={lat[-1]:.1f} "
          f"runs={len(lat)} held_ok={held_ok}")
    return 0 if not lost else 1


if __name__ == "__main__":
    sys.exit(main())
