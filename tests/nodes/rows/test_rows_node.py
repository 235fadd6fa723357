"""The rows node in a real graph: the simulator's camera in, RowsMsg on `rows` out, against sim/truth."""
import pytest

from rowpilot.messages.rows import RowsMsg
from rowpilot.testing import BusProbe, launch_graph

GRAPH = """
namespace: rover/rows-test
clock: driven
nodes:
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    params: {{kind: beet, seed: 2, link: {tmp}/steer, rate: 1.0}}
    outputs: {{clock: clock, pose: sim/pose}}
  - name: sim_camera
    run: rowpilot.drivers.sim_camera
    params: {{kind: beet, seed: 2, width: 640, height: 360, rate_hz: 2}}
    inputs: {{pose: sim/pose}}
    hang_timeout_s: 15
    outputs: {{rgb: camera/rgb, depth: camera/depth, info: camera/info, truth: sim/truth}}
  - name: rows
    run: rowpilot.nodes.rows
    params: {{method: pattern, expected_spacing_m: 0.475}}
    inputs: {{rgb: camera/rgb, depth: camera/depth, info: camera/info}}
    outputs: [rows]
"""


@pytest.mark.slow
def test_rows_node_publishes_the_simulated_beet_rows(tmp_path):
    with launch_graph(GRAPH.format(tmp=tmp_path), tmp_path) as g:
        with BusProbe(g.hub, g.namespace, ["rows", "sim/truth"]) as probe:
            msg = probe.wait("rows", timeout_s=60)
            assert isinstance(msg, RowsMsg), f"{msg!r}\n{g.output()[-3000:]}"
            truth = probe.wait("sim/truth", timeout_s=10, where=lambda t: t.stamp_ns == msg.stamp_ns)
            assert msg.method == "pattern/pattern-hough" and msg.quality == "good", msg.reason
            assert msg.row_spacing_m == pytest.approx(truth.row_spacing_m, abs=0.02)
            # the nearest row where the simulator says it is, within seed 004's 10 cm success bound
            assert msg.nearest_row_offset_m == pytest.approx(truth.nearest_row_offset_m, abs=0.10)
            assert abs(msg.heading_rad - truth.nearest_row_heading_rad) < 0.05
            assert msg.rows and all(len(r.polyline_px) >= 2 for r in msg.rows)
            assert msg.image_width_px == 640 and msg.elapsed_ms > 0
