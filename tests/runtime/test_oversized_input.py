"""A 50 MB put on a graph key (issue 20): what Zenoh delivers of it is refused by size before it is
copied or decoded, and counted (`refused_oversized`, an error naming the size) where a node receives.

A put with Zenoh's default congestion control (drop) of a message that big is dropped inside the
putting process whenever its fragments do not leave within max_wait_before_drop_fragments (50 ms),
a partial chain of fragments reaches the subscribers and is discarded there without a word; a
blocking put arrives whole. Nothing in another process can count the first; this counts the second.
"""
import zenoh

from rowpilot.messages.common import Health
from rowpilot.testing import BusProbe, launch_graph

GRAPH = """
namespace: big/1
nodes:
  - name: sink
    run: rowpilot.drivers.demo.sink
    inputs: {count: demo/count}
"""


def test_a_50mb_put_is_refused_and_counted_where_a_node_receives_it(tmp_path):
    with launch_graph(GRAPH, tmp_path) as g, BusProbe(g.hub, g.namespace, ["node/sink/health"]) as probe:
        probe.wait("node/sink/health", timeout_s=30, where=lambda h: isinstance(h, Health) and h.state != "starting")
        probe.session.put(f"{g.namespace}/demo/count", b'{"pad": "' + b"x" * (50 << 20) + b'"}',
                          encoding="application/json;Text", congestion_control=zenoh.CongestionControl.BLOCK)
        h = probe.wait("node/sink/health", timeout_s=15,
                       where=lambda h: isinstance(h, Health) and h.counters.get("refused_oversized", 0) >= 1)
        assert h.errors >= 1 and "52428811-byte message is over bus.max_message_bytes" in h.last_error, h.last_error
        assert h.state in ("running", "waiting"), h.state  # the node goes on
        # a message under the limit still arrives as before
        probe.session.put(f"{g.namespace}/demo/count", b'{"pad": "' + b"x" * 1000 + b'"}', encoding="application/json")
        h = probe.wait("node/sink/health", timeout_s=10, where=lambda h: isinstance(h, Health) and h.received >= 1)
        assert h.counters.get("refused_oversized") == 1, h.counters
