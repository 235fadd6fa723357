"""The evaluation's truth against the simulator's own, where the two must agree."""
import math

import numpy as np
import pytest

from rowpilot.evals.edge import HEADER_HALF_M, path, truth_at
from rowpilot.nodes.edge.params import EdgeParams
from rowpilot.sim import make_field, truth

P = EdgeParams()


@pytest.mark.parametrize("yaw_deg", [0.0, 2.5, -4.0])
def test_on_a_straight_edge_the_line_truth_is_the_simulators_edge_at_the_vehicle(yaw_deg):
    field = make_field("harvest", seed=3, edge_curve_amplitude_m=0.0)
    pose = (30.0, float(field.edge_y_m(30.0)) - 4.2, math.radians(yaw_deg))
    t = truth_at(field, pose, P)
    s = truth(field, pose)
    assert t.lateral_offset_m == pytest.approx(s.edge_offset_m, abs=1e-6)
    assert t.heading_rad == pytest.approx(s.edge_heading_rad, abs=1e-6)
    assert t.sim_offset_m == s.edge_offset_m and t.crop_end_x_m is None


def test_the_crop_end_distance_is_where_the_end_line_crosses_the_edge():
    field = make_field("harvest", seed=3, edge_curve_amplitude_m=0.0, crop_end_x_m=60.0)
    x0 = 60.0 - 10.0
    t = truth_at(field, (x0, float(field.edge_y_m(x0)) - 4.0, 0.0), P)
    assert t.crop_end_x_m == pytest.approx(10.0)
    # the truth line covers only the crop: 6 .. 10 m ahead
    assert t.lateral_offset_m == pytest.approx(4.0, abs=1e-6)


def test_the_path_keeps_the_edge_about_half_a_header_to_the_left():
    field = make_field("harvest", seed=0)
    poses = path(field, speed_mps=7 / 3.6, rate_hz=10.0, seed=0)
    offsets = np.array([truth_at(field, q, P).lateral_offset_m or np.nan for q in poses[::25]])
    assert np.nanmean(offsets) == pytest.approx(HEADER_HALF_M, abs=0.3)
    assert np.nanmax(np.abs(offsets - HEADER_HALF_M)) < 1.0
    assert np.all(np.diff(poses[:, 0]) == pytest.approx(7 / 3.6 / 10.0))
