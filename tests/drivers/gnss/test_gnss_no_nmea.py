"""A port that carries no NMEA is an error in health (issue 20: a stale pty link wired the gnss driver
to the steering pty, and it showed "running" with 0 errors for 10-40 s without a fix)."""
from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from rowpilot.drivers.gnss.source import StreamWatch
from rowpilot.drivers.steer import protocol
from rowpilot.messages.common import Health
from rowpilot.sim.world import open_linked_pty
from rowpilot.testing import BusProbe, launch_graph

DATA = Path(__file__).resolve().parents[3] / ".." / "shared" / "data"
F9P = DATA / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"

S = 1_000_000_000


def test_the_watch_says_silence_and_garbage_once_per_episode():
    w = StreamWatch("p", silence_s=3, garbage_s=2)
    assert w(0, {"accepted": 1}) is None
    assert w(2 * S, {"accepted": 1}) is None
    assert w(3 * S, {"accepted": 1}) == "p: no NMEA for 3 s"
    assert w(4 * S, {"accepted": 1}) is None and w.bad  # said once
    assert w(5 * S, {"accepted": 2}) is None and not w.bad  # NMEA again
    assert w(6 * S, {"accepted": 2, "skipped_bytes": 40}) is None  # 1 s of junk: not yet
    problem = w(7 * S, {"accepted": 2, "skipped_bytes": 80})
    assert problem.startswith("p: the stream is not NMEA (80 bytes") and w.episodes == 2


def test_the_sim_link_is_replaced_atomically_and_removed_by_its_own_port_only(tmp_path):
    link = tmp_path / "gnss"
    a = open_linked_pty(str(link))
    b = open_linked_pty(str(link))  # a restarted simulator
    assert os.readlink(link) == b.path != a.path
    a.close()  # the old one leaves the new link alone
    assert os.readlink(link) == b.path
    b.close()
    assert not link.is_symlink()  # no stale link left for the next run's driver
    assert [p.name for p in tmp_path.iterdir()] == []  # nor a temporary one


GRAPH = """
namespace: test/gnss
nodes:
  - name: gnss
    run: rowpilot.drivers.gnss
    params: {{port: "{port}", silence_s: 2.0, garbage_s: 1.0}}
    outputs: {{fix: gnss/fix}}
"""


@pytest.mark.skipif(not F9P.is_file(), reason=f"no {F9P} (../shared/data/nmea/nmea_navsat_driver)")
def test_a_link_to_the_steering_pty_is_an_error_and_the_replaced_link_is_followed(tmp_path):
    link = tmp_path / "gnss"
    wrong = open_linked_pty(str(link))  # a stale link: another device's pty
    lines = F9P.read_bytes().splitlines(keepends=True)
    with launch_graph(GRAPH.format(port=link), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["gnss/fix", "node/gnss/health"]) as probe:
        deadline = time.monotonic() + 30
        steer = protocol.encode_status(0.01)  # what sim_steer writes: PGN 253
        while time.monotonic() < deadline:
            wrong.write(steer)
            if any(isinstance(h, Health) and h.state == "no-nmea" for h in probe.received["node/gnss/health"]):
                break
            time.sleep(0.1)
        h = probe.wait("node/gnss/health", timeout_s=1, where=lambda h: isinstance(h, Health) and h.state == "no-nmea")
        assert h.errors >= 1 and "the stream is not NMEA" in h.last_error and str(link) in h.last_error
        right = open_linked_pty(str(link))  # the simulator (re)starts: the link now points at the receiver
        k, deadline = 0, time.monotonic() + 20
        while not probe.received["gnss/fix"] and time.monotonic() < deadline:
            right.write(lines[k % 40] + lines[k % 40 + 1])
            wrong.write(steer)
            k += 2
            time.sleep(0.1)
        probe.wait("gnss/fix", timeout_s=5)
        h = probe.wait("node/gnss/health", timeout_s=5, where=lambda h: isinstance(h, Health) and h.state == "running")
        right.close()
    wrong.close()
