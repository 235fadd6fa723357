"""The gnss node in a real graph: `rowpilot launch` in a subprocess, NMEA into a pty, fixes on Zenoh."""
from __future__ import annotations

import time
from pathlib import Path

import pytest

from rowpilot.messages.gnss import Fix
from rowpilot.messages.common import Health
from rowpilot.testing import BusProbe, launch_graph

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"
pytestmark = pytest.mark.skipif(not F9P.is_file(), reason=f"no {F9P} (../shared/data/nmea/nmea_navsat_driver)")



def test_gnss_node_publishes_fixes_counts_bad_lines_and_reconnects(tmp_path, linked_pty, graphs):
    lines = F9P.read_bytes().splitlines(keepends=True)
    epochs = [lines[i] + lines[i + 1] for i in range(0, len(lines), 2)]
    with launch_graph(graphs.yaml("test/gnss", graphs.gnss(port=linked_pty.path, baud=115200)), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["gnss/fix", "node/gnss/health"]) as probe:
        # "starting" until its first fix (a source is not running before its first output)
        probe.wait("node/gnss/health", timeout_s=30, where=lambda h: isinstance(h, Health) and h.state == "starting")
        # one epoch at a time until the node (which opens the port on its own schedule) picks them up
        k = 0
        deadline = time.monotonic() + 20
        while not probe.received["gnss/fix"] and time.monotonic() < deadline:
            linked_pty.write(epochs[k % 20])
            k += 1
            time.sleep(0.1)
        fix = probe.wait("gnss/fix", timeout_s=5)
        assert isinstance(fix, Fix) and fix.quality == "rtk-fixed"
        assert fix.time.startswith("2020-04-20T09:") and abs(fix.lat_deg - 48.7733) < 1e-3
        assert fix.stamp_ns > 1.6e18 and fix.seq >= 1  # stamped by the runtime clock, sequenced

        # garbage and a bad checksum: counted in health, and the node keeps answering
        linked_pty.write(b"\xb5\x62garbage$GNGGA,1,2,3*00\r\n" + epochs[30])
        probe.wait("node/gnss/health", timeout_s=10,
                   where=lambda h: isinstance(h, Health) and h.counters.get("bad_checksum", 0) >= 1
                   and h.state == "running")
        n = len(probe.received["gnss/fix"])
        linked_pty.write(epochs[31])
        probe.wait("gnss/fix", timeout_s=5, count=n + 1)

        # the receiver goes away and comes back under the same link
        linked_pty.unplug()
        probe.wait("node/gnss/health", timeout_s=10,
                   where=lambda h: isinstance(h, Health) and h.counters.get("port_losses", 0) == 1)
        linked_pty.plug()
        n = len(probe.received["gnss/fix"])
        deadline = time.monotonic() + 15
        k = 40
        while len(probe.received["gnss/fix"]) <= n and time.monotonic() < deadline:
            linked_pty.write(epochs[k])
            k += 1
            time.sleep(0.1)
        last = probe.wait("gnss/fix", timeout_s=5, count=n + 1)
        assert last.quality == "rtk-fixed"
        h = probe.wait("node/gnss/health", timeout_s=10,
                       where=lambda h: isinstance(h, Health) and h.counters.get("port_opens", 0) == 2)
        assert h.state == "running"


def test_gnss_node_replays_a_log_file_at_the_receivers_pace(tmp_path, graphs):
    with launch_graph(graphs.yaml("test/gnssfile", graphs.gnss(file=F9P)), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["gnss/fix"]) as probe:
        probe.wait("gnss/fix", timeout_s=30, count=4)
        got = list(probe.received["gnss/fix"])
    # the subscriber may join after the first fixes; those it saw are consecutive 2 Hz epochs
    steps_receiver = {b.time_ns - a.time_ns for a, b in zip(got, got[1:])}
    steps_sent = [(b.stamp_ns - a.stamp_ns) / 1e9 for a, b in zip(got, got[1:])]
    assert steps_receiver == {500_000_000}
    assert all(0.4 < s < 0.7 for s in steps_sent), steps_sent
