"""The node base in-process, on a real Zenoh session (the launcher's hub opened by the test)."""
import re
import threading
import time

import pytest

from rowpilot.bus import BusConfig, free_port, open_session
from rowpilot.errors import ConfigError
from rowpilot.messages.common import Log
from rowpilot.node import Node
from rowpilot.spec import InputSpec, NodeSpec


def make(bus, name, inputs=None, outputs=None, **kw):
    spec = NodeSpec(name=name, namespace="rover/1", bus=bus,
                    inputs={k: InputSpec(key=f"rover/1/{v}", **kw) for k, v in (inputs or {}).items()},
                    outputs={k: f"rover/1/{v}" for k, v in (outputs or {}).items()})
    return Node(spec)


def test_inputs_with_a_timeout_yield_none_when_nothing_comes(hub):
    node = make(hub, "a", inputs={"x": "x"})
    try:
        t0 = time.monotonic()
        it = node.inputs("x", timeout_s=0.2)
        assert next(it) is None
        assert 0.15 < time.monotonic() - t0 < 1.0
    finally:
        node.close()


def publish_ten_once_routed(src, sink, routed):
    """Publish "hello" until routed(sink) says the route exists, then ten numbered messages; waits
    until the sink has received all ten."""
    deadline = time.monotonic() + 10
    while not routed(sink) and time.monotonic() < deadline:
        src.publish("x", Log(stamp_ns=0, node="src", level="info", text="hello"))
        time.sleep(0.05)
    before = sink.health()
    for i in range(10):
        src.publish("x", Log(stamp_ns=i + 1, node="src", level="info", text=str(i)))
    while sink.health().received < before.received + 10 and time.monotonic() < deadline:
        time.sleep(0.02)
    return before


def test_a_full_fifo_drops_its_oldest_and_counts_it(hub):
    sink = make(hub, "sink", inputs={"x": "x"}, depth=3)
    src = make(hub, "src", outputs={"x": "x"})
    try:
        publish_ten_once_routed(src, sink, lambda n: n.health().received > 0)
        h = sink.health()
        assert h.dropped >= 7  # 3 kept of everything that came
        kept = [m.text for m in (next(sink.inputs("x")) for _ in range(3))]
        assert kept == ["7", "8", "9"]
    finally:
        src.close()
        sink.close()


def test_an_input_read_only_through_latest_drops_nothing_and_counts_what_it_read(hub):
    # the steer driver reads its commands with latest() from a loop of its own: a superseded command
    # is not a drop, and each new one it reads is one processed (health showed 408/0/308)
    sink = make(hub, "sink", inputs={"x": "x"}, depth=3)
    src = make(hub, "src", outputs={"x": "x"})
    try:
        before = publish_ten_once_routed(src, sink, lambda n: n.latest("x") is not None)
        assert sink.latest("x").text == "9" and sink.latest("x").text == "9"
        h = sink.health()
        assert h.dropped == 0
        assert h.processed == before.processed + 1  # the newest, read twice, counts once
    finally:
        src.close()
        sink.close()


def test_stopped_while_waiting_for_a_calibration_ends_main_as_a_normal_stop(hub):
    # `Camera.from_info(node.wait_for("info"))` got None when a graph stopped before the camera
    # came up, and the rows node died with an AttributeError traceback
    node = make(hub, "a", inputs={"info": "info"})
    assert node.wait_for("info", timeout_s=0.1) is None  # a timeout still returns None
    seen = []

    def main(n):
        seen.append(n.wait_for("info"))  # never returns: the stop ends main here

    threading.Timer(0.3, node.request_stop).start()
    try:
        assert node.run(main) == 0
        assert seen == []
    finally:
        node.close()


def test_publishing_an_undeclared_output_is_refused_and_counted(hub):
    node = make(hub, "a", outputs={"ok": "ok"})
    try:
        with pytest.raises(ConfigError, match=r"nodes.a.outputs.steer: node publishes 'steer', but the graph declares only: ok"):
            node.publish("steer", Log(stamp_ns=0, node="a", level="info", text="x"))
        assert node.health().counters["refused_undeclared_output"] == 1
    finally:
        node.close()


def test_an_oversized_message_is_refused_and_counted_where_it_is_put(hub):
    """Issue 20: a 50 MB put was dropped by Zenoh without any counter moving. The default limit
    (bus.max_message_bytes, 1 MiB) refuses it at the publisher: an error in health, the node goes on
    and the next message of normal size arrives."""
    src = make(hub, "src", outputs={"x": "x"})
    sink = make(hub, "sink", inputs={"x": "x"})
    try:
        assert src.spec.bus.max_message_bytes == 1 << 20
        publish_ten_once_routed(src, sink, lambda n: n.health().received > 0)
        before = sink.health().received
        src.publish("x", b"\0" * (50 << 20))
        src.publish("x", Log(stamp_ns=1, node="src", level="info", text="y" * (2 << 20)))  # a Message too
        src.publish("x", Log(stamp_ns=2, node="src", level="info", text="after"))
        deadline = time.monotonic() + 10
        while sink.health().received < before + 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.3)
        assert sink.health().received == before + 1  # the small one only
        h = src.health()
        assert h.counters["refused_oversized"] == 2 and h.errors == 2
        assert re.search(r"rover/1/x: a \d+-byte message is over bus.max_message_bytes \(1048576\): not published",
                         h.last_error), h.last_error
    finally:
        src.close()
        sink.close()


def test_stop_ends_a_node_blocked_on_its_inputs(hub):
    node = make(hub, "a", inputs={"x": "x"})
    done = threading.Event()

    def loop():
        for _ in node.inputs("x"):
            pass
        done.set()

    threading.Thread(target=loop, daemon=True).start()
    time.sleep(0.2)
    node.request_stop()
    assert done.wait(1.0)
    node.close()


def test_rowpilot_run_says_it_waits_for_the_hub_and_then_connects():
    """A node started by hand before its graph: one clear line, then it runs once the hub is up."""
    import subprocess
    import sys

    port = free_port()
    p = subprocess.Popen([sys.executable, "-m", "rowpilot", "run", "rowpilot.drivers.demo.source",
                          "--hub", f"tcp/127.0.0.1:{port}", "--output", "count=demo/count"],
                         stderr=subprocess.PIPE, text=True)
    try:
        line = p.stderr.readline()
        assert f"waiting for the graph's hub at tcp/127.0.0.1:{port}" in line
        bus = BusConfig(hub=f"tcp/127.0.0.1:{port}")
        s = open_session(bus, hub=True)
        got = threading.Event()
        sub = s.declare_subscriber("rover/1/demo/count", lambda sample: got.set())
        assert got.wait(20), "the node did not publish after the hub came up"
        sub.undeclare()
        s.close()
    finally:
        p.terminate()
        p.wait(10)
