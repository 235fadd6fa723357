"""The recorder as a node of a real launched graph (rowpilot launch, demo source, real Zenoh)."""
from __future__ import annotations

from rowpilot.recorder.reader import McapReader
from rowpilot.testing import BusProbe, launch_graph


def test_recorder_node_records_a_running_graph_and_closes_the_file_on_shutdown(tmp_path, demo_graph):
    out = tmp_path / "graph.mcap"
    graph = demo_graph({"output": str(out), "keys": ["rover/1/**"]})
    with launch_graph(graph, tmp_path) as g:
        probe = BusProbe(g.hub, g.namespace, ["count", "node/recorder/health"])
        # its health counts what it wrote (and what it dropped: nothing)
        h = probe.wait("node/recorder/health", timeout_s=30, where=lambda h: h.counters.get("written", 0) >= 60)
        assert h.counters.get("dropped", 0) == 0 and h.counters.get("seq_gaps", 0) == 0
        probe.session.close()
        assert g.stop() == 0, g.output()[-3000:]
    with McapReader(out) as rd:
        s = rd.require_summary()
        topics = {c.topic: rd.schemas[c.schema_id].name if c.schema_id else None for c in s.channels.values()}
        seqs = [m.sequence for m in rd.messages(topics={"rover/1/count"})]
    assert topics["rover/1/count"] == "Log"
    assert "rover/1/node/source/health" in topics and topics["rover/1/node/source/health"] == "Health"
    assert len(seqs) >= 20  # 60 written messages: count + health + log keys
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # nothing lost while recording
