"""bench/graph.py's bookkeeping: the graph it launches, a node's own time per frame, and how a camera
frame is followed to the steering bytes by stamps and arrivals (the bench itself takes minutes)."""
from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from rowpilot.drivers.steer.protocol import SteerData
from rowpilot.graph import load_graph

REPO = Path(__file__).resolve().parents[1]
MS = 1_000_000


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_graph", REPO / "bench" / "graph.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_vehicle_profile_less_its_hardware_sources(bench, tmp_path):
    f = bench.derived_graph("vehicle", {"camera": None, "gnss": None, "steer": {"params": {"port": "/dev/pts/99"}}},
                            {"namespace": "bench/t", "bus": {"hub": "tcp/127.0.0.1:7659"}}, tmp_path / "g.yaml")
    g = load_graph(f, "bench", check_modules=False)
    names = {d.name for d in g.nodes}
    assert "camera" not in names and "gnss" not in names
    assert {"rows", "bolls", "edge", "headland", "fuser", "pilot", "steer", "recorder", "monitor"} <= names
    steer = g.node("steer")
    assert steer.params["port"] == "/dev/pts/99" and steer.params["baud"] == 38400   # merged, not replaced
    assert g.namespace == "bench/t" and g.bus.hub == "tcp/127.0.0.1:7659"
    assert g.node("headland").inputs["rgb"].key == "bench/t/camera/rgb"   # the vehicle profile's one camera


def test_own_time_starts_when_both_the_frame_and_the_node_are_there(bench):
    published = {100 * MS: 100 * MS, 200 * MS: 200 * MS, 300 * MS: 300 * MS}
    # frame 100 done at 150 (50 own); frame 200 done at 260 (60); frame 300 started when the node was
    # free (the previous output at 260 < 300, so at 300), done at 310 (10); an unknown stamp is skipped
    outs = [(150 * MS, 100 * MS), (260 * MS, 200 * MS), (310 * MS, 300 * MS), (400 * MS, 999)]
    assert bench.own_times_ms(outs, published) == [50.0, 60.0, 10.0]
    # a node busy past the next frame's publish (250 > 200): its own time counts from its previous output
    assert bench.own_times_ms([(250 * MS, 100 * MS), (330 * MS, 200 * MS)], published) == [150.0, 80.0]


def cmd(stamp, angle_deg, on=True):
    return SimpleNamespace(stamp_ns=stamp, steer_angle_rad=-math.radians(angle_deg), steer_on=on)


def wire(t, angle_deg, on=True):
    return (t, SteerData(speed_kmh=3.0, steer_on=on, status=0, steer_angle_deg=angle_deg, xte_cm=None, sections=0))


def test_a_frame_followed_to_the_wire(bench):
    rows = [(120 * MS, 100 * MS, None), (400 * MS, 380 * MS, None), (700 * MS, 650 * MS, None)]
    states = [(110 * MS, 90 * MS, None), (125 * MS, 100 * MS, None), (405 * MS, 395 * MS, None),
              (705 * MS, 650 * MS, None)]
    cmds = [(130 * MS, 90 * MS, cmd(90 * MS, 1.0)),      # the tick before the state arrived: not it
            (150 * MS, 100 * MS, cmd(100 * MS, 2.5)),    # the state's: its bytes at 151
            (450 * MS, 395 * MS, cmd(395 * MS, 3.0)),    # its bytes never came: the next command's did (501)
            (500 * MS, 395 * MS, cmd(395 * MS, 3.5)),
            (750 * MS, 650 * MS, cmd(650 * MS, 0.0, on=False))]   # steering off: not followed
    # 460: an older command's angle (2.0), not one that had arrived by then from 450 on
    w = [wire(131 * MS, 1.0), wire(151 * MS, 2.5), wire(460 * MS, 2.0), wire(501 * MS, 3.5), wire(751 * MS, 0.0, False)]
    lat, lost, hops = bench.steer_latency_ms(rows, states, cmds, w)
    assert lat == [51.0, 121.0]
    assert lost == 1
    assert hops["frame->rows"] == [20.0, 20.0] and hops["rows->state"] == [5.0, 5.0]
    assert hops["state->cmd"] == [25.0, 45.0] and hops["cmd->wire"] == [1.0, 51.0]


def test_bytes_written_before_this_script_saw_the_command(bench):
    # the driver has the command (and writes it) a little before this script's subscriber sees it
    rows = [(120 * MS, 100 * MS, None)]
    states = [(125 * MS, 100 * MS, None)]
    cmds = [(100 * MS, 90 * MS, cmd(90 * MS, 1.0)), (150 * MS, 100 * MS, cmd(100 * MS, 2.5)),
            (200 * MS, 100 * MS, cmd(100 * MS, 3.0))]
    w = [wire(101 * MS, 1.0), wire(149 * MS, 2.5), wire(199 * MS, 3.0)]
    lat, lost, hops = bench.steer_latency_ms(rows, states, cmds, w)
    assert lat == [49.0] and lost == 0 and hops["cmd->wire"] == [-1.0]
