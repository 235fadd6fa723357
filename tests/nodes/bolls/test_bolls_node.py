"""The bolls node in a real graph: a synthetic camera source and the tracker as separate processes."""
from __future__ import annotations

import numpy as np

from rowpilot.messages.bolls import BollsMsg
from rowpilot.testing import BusProbe, launch_graph

GRAPH = """\
namespace: rover/1
nodes:
  - name: camera
    run: rowpilot.evals.scenes.bolls_camera
    params: {rate_hz: 10, drift_px: 8.0}
    outputs: [rgb, depth, info]
  - name: bolls
    run: rowpilot.nodes.bolls
    params: {M: 5}
    inputs: {rgb: rgb, depth: depth, info: info}
    outputs: [bolls]
"""


def test_bolls_node_tracks_the_drifting_field_and_keeps_ids(tmp_path):
    with launch_graph(GRAPH, tmp_path) as g, BusProbe(g.hub, g.namespace, ["bolls"]) as probe:
        ok = lambda m: isinstance(m, BollsMsg) and m.frame_ok and m.homography is not None  # noqa: E731
        first = probe.wait("bolls", timeout_s=30, where=ok)
        later = probe.wait("bolls", timeout_s=30, count=6, where=ok)
        for m in (first, later):
            H = np.asarray(m.homography).reshape(3, 3)
            # the field slides 8 px per frame to the left (frames may be skipped: latest-only inputs)
            dx = H[0, 2] / H[2, 2]
            assert -8.0 * 4 - 2 < dx < -8.0 + 2, f"homography x shift {dx:.1f} px"
            assert abs(H[1, 2] / H[2, 2]) < 2.0
            assert m.matches >= 20 and m.bad_reason is None
        ids_first = {b.id for b in first.bolls if b.observed}
        ids_later = {b.id for b in later.bolls if b.observed}
        assert ids_first & ids_later, "no boll kept its id between the two messages"
        b = next(b for b in later.bolls if b.observed and b.height_count)
        # flat depth 1.2 m under a camera 1.9 m up, 81.9 deg down: heights between 0.5 and 0.85 m
        assert 0.5 < b.height_above_ground_m < 0.85
        # its vehicle-frame position is this frame's measurement: within 0.5 m under the camera
        assert b.z_m is not None and abs(b.z_m - b.height_above_ground_m) < 0.15
        assert abs(b.x_m) < 1.5 and abs(b.y_m) < 1.5
