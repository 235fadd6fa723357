"""What the rows node puts in its message besides the detector's numbers."""
import numpy as np
import pytest

from rowpilot import sim
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.geometry import Row, summarise
from rowpilot.nodes.rows.node import seen_x_m, to_message
from rowpilot.nodes.rows.params import RowsParams


def test_seen_x_is_the_median_ground_x_of_the_overlays():
    # seed 000's rig looks down at 81.9 deg from 0.9 m ahead: rows drawn from x = 1.0 to 1.6 m on the
    # ground were seen 1.3 m ahead, not at the axle where the offsets are given
    cam = Camera.from_info(sim.rig_preset("seed000", 640, 360).info(0))
    xs = np.linspace(1.0, 1.6, 7)
    rows = []
    for y0 in (-0.45, 0.45):
        uv, ok = cam.ground_to_pixels(np.column_stack([xs, y0 + 0.02 * xs]))
        assert ok.all()
        rows.append(Row(y0, np.arctan(0.02), uv))
    result = summarise(rows, "good", 0.9)
    assert seen_x_m(result, cam) == pytest.approx(1.3, abs=1e-6)
    msg = to_message(result, RowsParams(), 0, 0.01, 640, 360, cam)
    assert msg.seen_x_m == pytest.approx(1.3, abs=1e-6)
    assert to_message(summarise([], "none", 0.0), RowsParams(), 0, 0.01, 640, 360, cam).seen_x_m is None
