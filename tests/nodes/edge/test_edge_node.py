"""The edge node in a real launched graph: a depth source, the node, a probe on Zenoh."""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from rowpilot.messages.edge import EdgeMsg
from rowpilot.testing import BusProbe, launch_graph

HERE = Path(__file__).resolve().parent


def test_edge_node_publishes_the_edge_of_a_depth_stream(tmp_path):
    graph = textwrap.dedent("""
        namespace: rover/1
        nodes:
          - name: camera
            run: edge_scene_source
            params: {b: 4.0, heading_deg: 2.0, rate_hz: 10.0}
            outputs: {depth: camera/depth, info: camera/info}
          - name: edge
            run: rowpilot.nodes.edge
            params: {beta: 0.5}
            inputs: {depth: camera/depth, info: camera/info}
            outputs: [edge]
    """)
    with launch_graph(graph, tmp_path, pythonpath=[HERE]) as g:
        probe = BusProbe(g.hub, g.namespace, ["edge", "node/edge/health"])
        with g.explained():
            msg = probe.wait("edge", timeout_s=60, where=lambda m: isinstance(m, EdgeMsg)
                             and m.state == "guidance" and m.quality == "ok")
        health = probe.wait("node/edge/health", timeout_s=30, where=lambda h: h.processed >= 5)
        probe.close()
        assert g.stop() == 0, g.output()[-3000:]
    # the closed-form scene: the crop's wall pulls the edge up to a cell (0.1 m) towards the ground
    assert msg.lateral_offset_m == pytest.approx(4.0, abs=0.07)
    assert math.degrees(msg.heading_rad) == pytest.approx(2.0, abs=0.5)
    assert msg.crop_height_m == pytest.approx(0.6, abs=0.02)
    assert 0.8 < msg.confidence <= 1.0
    assert len(msg.candidates_x_m) == len(msg.candidates_y_m) > 20
    assert health.errors == 0 and "filled_cells" in health.counters
