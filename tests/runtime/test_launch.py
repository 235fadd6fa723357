"""Real graphs in real processes over real Zenoh on loopback."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil
import pytest

from rowpilot.messages.common import Health, LaunchStatus
from rowpilot.testing import BusProbe, launch_graph

DEMO = """\
namespace: rover/1
nodes:
  - name: source
    run: rowpilot.drivers.demo.source
    params: {rate_hz: 20}
    outputs: [count]
  - name: sink
    run: rowpilot.drivers.demo.sink
    inputs: {count: count}
"""


def wait_until(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise TimeoutError(f"{what} not within {timeout_s} s")


def health_of(probe, node, where=None, timeout_s=15):
    return probe.wait(f"node/{node}/health", timeout_s, where=lambda h: isinstance(h, Health) and (where is None or where(h)))


def test_message_passes_end_to_end_and_sink_counts_it(tmp_path):
    with launch_graph(DEMO, tmp_path) as g, BusProbe(g.hub, g.namespace, ["count", "node/sink/health"]) as probe:
        msg = probe.wait("count", timeout_s=15)
        assert msg.node == "source" and int(msg.text) == msg.seq
        h = health_of(probe, "sink", where=lambda h: h.processed >= 5)
        assert h.state == "running" and h.errors == 0 and h.last_input_stamp_ns > 0
        assert 10 <= h.rate_hz <= 30
        # `ps` tells the nodes apart: each command line names its node and module
        assert psutil.Process(h.pid).cmdline()[-2:] == ["sink", "rowpilot.drivers.demo.sink"]


def test_node_killed_with_sigkill_is_restarted(tmp_path):
    with launch_graph(DEMO, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health", "count"]) as probe:
        first = health_of(probe, "source")
        os.kill(first.pid, signal.SIGKILL)
        t0 = time.monotonic()
        again = health_of(probe, "source", where=lambda h: h.pid != first.pid)
        assert time.monotonic() - t0 < 10
        g.wait_output("source: process %d ended (killed by SIGKILL)" % first.pid)
        g.wait_output("source: restarting in 0.5 s (restart 1)")
        n = len(probe.received["count"])
        probe.wait("count", count=n + 3, timeout_s=10)  # data flows again
        assert not psutil.pid_exists(first.pid) or psutil.Process(first.pid).status() == psutil.STATUS_ZOMBIE
        assert again.state in ("running", "starting")


def test_launcher_killed_with_sigkill_leaves_no_orphan(tmp_path):
    with launch_graph(DEMO, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health", "node/sink/health"]) as probe:
        pids = [health_of(probe, "source").pid, health_of(probe, "sink").pid]
        g.proc.send_signal(signal.SIGKILL)
        g.proc.wait()
        t0 = time.monotonic()
        wait_until(lambda: not any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE
                                   for p in pids), 5, "nodes exiting after the launcher died")
        assert time.monotonic() - t0 < 2.5


def test_sigterm_stops_every_node_within_5_s(tmp_path):
    with launch_graph(DEMO, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health", "node/sink/health"]) as probe:
        pids = [health_of(probe, "source").pid, health_of(probe, "sink").pid]
        t0 = time.monotonic()
        rc = g.stop(signal.SIGTERM)
        assert time.monotonic() - t0 < 5
        assert rc == 0
        assert not any(psutil.pid_exists(p) for p in pids)


def test_waiting_node_shows_waiting_not_failed(tmp_path):
    graph = DEMO.replace("inputs: {count: count}", "inputs: {count: nobody/publishes}")
    with launch_graph(graph, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/sink/health", "launch/status"]) as probe:
        h = health_of(probe, "sink", where=lambda h: h.state == "waiting")
        assert h.waiting_for == ["count"]
        status = probe.wait("launch/status", where=lambda s: isinstance(s, LaunchStatus) and
                            any(n.name == "sink" and n.state.startswith("waiting") for n in s.nodes))
        assert {n.name for n in status.nodes} == {"source", "sink"}
        g.wait_output("sink: waiting for count")


def test_hung_loop_shows_unhealthy_within_2_s(tmp_path):
    graph = DEMO.replace("params: {rate_hz: 20}", "params: {rate_hz: 20, hang_after: 10}")
    with launch_graph(graph, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health", "count"]) as probe:
        g.wait_output("hang_after=10 reached: hanging", timeout_s=20)
        t_hang = time.monotonic()
        h = health_of(probe, "source", where=lambda h: h.state == "hung")
        assert time.monotonic() - t_hang < 2.5
        assert psutil.pid_exists(h.pid)


def test_a_node_busy_in_a_long_computation_stops_on_the_second_signal(tmp_path):
    # the simulated camera building a field patch for seconds did not see the launcher's SIGINT and
    # was SIGKILLed; the SIGTERM that follows now breaks out of main, and the node closes cleanly
    graph = DEMO.replace("params: {rate_hz: 20}", "params: {rate_hz: 20, hang_after: 10}")
    with launch_graph(graph, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health"]) as probe:
        g.wait_output("hang_after=10 reached: hanging", timeout_s=20)
        pid = health_of(probe, "source").pid
        t0 = time.monotonic()
        assert g.stop(signal.SIGINT) == 0
        assert time.monotonic() - t0 < 4.5
        assert "did not stop on SIGINT/SIGTERM; killing it" not in g.output()
        assert not psutil.pid_exists(pid)


def test_restart_policy_gives_up_after_max_restarts(tmp_path):
    graph = DEMO.replace("params: {rate_hz: 20}", "params: {rate_hz: 50, crash_after: 3}\n    restart: "
                         "{policy: on-failure, max_restarts: 2, window_s: 60, backoff_s: 0.1}")
    with launch_graph(graph, tmp_path) as g:
        g.wait_output("source: restarted 2 times within 60 s; giving up", timeout_s=30)
        assert "RuntimeError: crash_after=3 reached (as asked)" in g.output()


def test_cmd_node_in_another_program_speaks_the_same_keys(tmp_path):
    """A `cmd:` node reads its spec from $ROWPILOT_NODE and talks plain Zenoh + JSON, no rowpilot import."""
    script = tmp_path / "foreign.py"
    script.write_text(textwrap.dedent("""\
        import json, os, time, zenoh
        spec = json.loads(os.environ["ROWPILOT_NODE"])
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([spec["bus"]["hub"]]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        s = zenoh.open(conf)
        pub = s.declare_publisher(spec["outputs"]["count"])
        for i in range(1, 100000):
            pub.put(json.dumps({"stamp_ns": time.time_ns(), "seq": i, "node": spec["name"], "level": "info",
                                "text": str(i)}))
            time.sleep(0.05)
        """))
    graph = DEMO.replace("run: rowpilot.drivers.demo.source", f"cmd: [{sys.executable}, {script}]") \
                .replace("    params: {rate_hz: 20}\n", "") \
                .replace("inputs: {count: count}", "inputs: {count: {key: count, type: Log}}")
    with launch_graph(graph, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/sink/health"]) as probe:
        h = health_of(probe, "sink", where=lambda h: h.processed >= 3)
        assert h.errors == 0  # plain JSON, decoded as the type the graph names for the input


def test_garbage_on_an_input_is_counted_and_the_node_keeps_going(tmp_path):
    with launch_graph(DEMO, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/sink/health"]) as probe:
        health_of(probe, "sink", where=lambda h: h.processed >= 2)
        pub = probe.publisher("count")
        time.sleep(0.5)  # let the new publisher's declaration reach the sink (no readiness signal exists for that)
        for _ in range(3):
            pub.put(b"\x00not json", encoding="application/json;Log")
        h = health_of(probe, "sink", where=lambda h: h.errors >= 3)
        assert "count" in h.last_error
        before = h.processed
        health_of(probe, "sink", where=lambda h: h.processed > before + 5)


def test_echo_and_hz_see_a_running_graph(tmp_path):
    with launch_graph(DEMO, tmp_path) as g, BusProbe(g.hub, g.namespace, ["count"]) as probe:
        probe.wait("count", timeout_s=15)
        echo = subprocess.run([sys.executable, "-m", "rowpilot.cli", "echo", "count", "-n", "2", "--hub", g.hub,
                               "--timeout", "15"], capture_output=True, text=True, timeout=30)
        assert echo.returncode == 0, echo.stderr
        lines = echo.stdout.strip().splitlines()
        assert len(lines) == 2 and lines[0].startswith("rover/1/count: {") and '"node":"source"' in lines[0]
        hz = subprocess.run([sys.executable, "-m", "rowpilot.cli", "hz", "count", "--duration", "2.5", "--hub", g.hub],
                            capture_output=True, text=True, timeout=30)
        assert hz.returncode == 0, hz.stderr
        rate = float(hz.stdout.strip().splitlines()[-1].split("rate ")[1].split(" Hz")[0])
        assert 15 < rate < 25
        nodes = subprocess.run([sys.executable, "-m", "rowpilot.cli", "nodes", "--hub", g.hub],
                               capture_output=True, text=True, timeout=30)
        assert nodes.returncode == 0 and "sink" in nodes.stdout and "running" in nodes.stdout


def test_the_launcher_gives_each_node_its_nice_and_refuses_one_out_of_range(tmp_path):
    graph = DEMO.replace("    outputs: [count]\n", "    outputs: [count]\n    nice: 7\n", 1)
    with launch_graph(graph, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health", "node/sink/health"]) as probe:
        assert psutil.Process(health_of(probe, "source").pid).nice() == 7
        assert psutil.Process(health_of(probe, "sink").pid).nice() == psutil.Process().nice()
    bad = tmp_path / "bad.yaml"
    bad.write_text(DEMO.replace("    outputs: [count]\n", "    outputs: [count]\n    nice: 30\n", 1))
    r = subprocess.run([sys.executable, "-m", "rowpilot.cli", "check", str(bad)], capture_output=True, text=True)
    assert r.returncode == 1 and "bad.yaml:7: nodes[0].nice" in r.stdout + r.stderr, r.stdout + r.stderr


def test_a_node_with_outputs_is_starting_until_its_first_output(tmp_path):
    # the sink declares an output it never publishes: it works (processes its input) but has not
    # produced anything, as a camera building its field before its first frame
    graph = DEMO.replace("    inputs: {count: count}\n", "    inputs: {count: count}\n    outputs: [never]\n", 1)
    with launch_graph(graph, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/source/health", "node/sink/health"]) as probe:
        assert health_of(probe, "sink", where=lambda h: h.processed >= 5).state == "starting"
        assert health_of(probe, "source", where=lambda h: h.processed >= 5).state == "running"
