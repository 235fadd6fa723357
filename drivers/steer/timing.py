"""Measure the steer driver's watchdog and rate on a pty pair, where a controller would see them.

    python -m rowpilot.drivers.steer.timing [--runs 15] [--watchdog-s 0.15]

Each run: a SteerLink on the slave end gets commands at 20 Hz for 0.2 s, then none; the master end
timestamps the bytes. Prints the delay from the last command to the first steer-off frame and the
interval between the stops that follow, then `summary: watchdog_stop_ms_p50=<x> ... stop_period_ms_p50=<x>`.
"""
from __future__ import annotations

import argparse
import math
import os
import select
import statistics
import sys
import threading
import time
import tty

from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.drivers.steer import protocol
from rowpilot.drivers.steer.link import SteerLink
from rowpilot.drivers.steer.watchdog import WatchdogParams
from rowpilot.messages.steer import SteerCmd


def one_run(watchdog: WatchdogParams) -> tuple[float, list[float]]:
    master, slave = os.openpty()
    tty.setraw(slave)
    port = ReconnectingPort(os.ttyname(slave), 38400, read_timeout_s=0.0)
    link = SteerLink(port, watchdog)
    box = {"cmd": None, "stop": False}
    th = threading.Thread(target=link.run, daemon=True, kwargs=dict(
        latest_cmd=lambda: box["cmd"], now_ns=time.monotonic_ns, sleep=time.sleep,
        stopping=lambda: box["stop"]))
    th.start()
    frames, state = [], protocol.ParserState()

    def drain(until: float) -> None:
        nonlocal state
        while (left := until - time.monotonic()) > 0:
            r, _, _ = select.select([master], [], [], left)
            if r:
                t = time.monotonic()
                state, got, _ = protocol.parse(state, os.read(master, 4096))
                frames.extend((t, f) for f in got)

    last = 0.0
    for k in range(4):
        box["cmd"] = SteerCmd(stamp_ns=time.monotonic_ns(), seq=k + 1, steer_angle_rad=math.radians(2.0),
                              speed_mps=1.0, steer_on=True)
        last = time.monotonic()
        drain(last + 0.05)
    drain(time.monotonic() + 0.7)
    box["stop"] = True
    th.join(2)
    os.close(master)
    os.close(slave)
    stops = [t for t, f in frames if t > last and not f.steer_on]
    return stops[0] - last, [b - a for a, b in zip(stops, stops[1:])]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rowpilot.drivers.steer.timing", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--watchdog-s", type=float, default=0.15,
                    help="the steer driver's watchdog_s (default: the default graph's, 0.15)")
    a = ap.parse_args(argv)
    delays, periods = [], []
    for _ in range(a.runs):
        d, gaps = one_run(WatchdogParams(watchdog_s=a.watchdog_s))
        delays.append(d * 1e3)
        periods += [g * 1e3 for g in gaps]
    delays.sort()
    q = statistics.quantiles(delays, n=100) if len(delays) > 1 else delays * 99
    print(f"watchdog stop after last command: median {statistics.median(delays):.1f} ms, "
          f"min {delays[0]:.1f}, max {delays[-1]:.1f} (n={len(delays)})")
    print(f"stop frames every {statistics.median(periods):.1f} ms (median of {len(periods)})")
    print(f"summary: watchdog_stop_ms_p50={statistics.median(delays):.1f} watchdog_stop_ms_p99={q[98]:.1f} "
          f"stop_period_ms_p50={statistics.median(periods):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
