"""follow "edge": the harvester keeps edge_offset_m beside a crop edge that curves off a straight AB line.

Truth: the crop edge is y_e(x) = 2.10 + 0.30 sin(2 pi x / 60); the vehicle drives exactly 2.0 m to
its right (edge_offset_m = 2.0: half the working width), so the edge node sees it at y0 = +2.0 m,
phi = 0 (1 cm / 0.005 rad noise); RTK fixes and HDT; an AB line along y = 0. follow "edge" must
publish xte ~ 0 (on the line beside the edge), follow "line" the distance to the AB line.
"""
from __future__ import annotations

import numpy as np

from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.params import FuserParams

DATUM = Datum(49.4447, 7.7517, 240.0)
V = 0.83
OFFSET = 2.0


def edge_y(x):
    return 2.10 + 0.30 * np.sin(2 * np.pi * x / 60.0)


def edge_slope(x):
    return 0.30 * 2 * np.pi / 60.0 * np.cos(2 * np.pi * x / 60.0)


def drive(drive_ab, params, seconds=60.0, seed=0, rows_y0=None):
    """10 Hz GNSS and edge lines; returns [(t, Output, the vehicle's distance to the AB line)]."""
    def lines(t, rng):
        seen = [("edge", OFFSET + rng.normal(0, 0.01), rng.normal(0, 0.005))]
        return seen + ([("rows", rows_y0 + rng.normal(0, 0.01), 0.0)] if rows_y0 is not None else [])
    return drive_ab(params, DATUM, lambda x: edge_y(x) - OFFSET, edge_slope, lines, seconds, seed, V,
                    row_spacing_m=6.0, edge_offset_m=OFFSET, follow_max_offset_m=1.0)


def test_follow_edge_publishes_the_distance_to_the_line_beside_the_edge(drive_ab):
    edge = drive(drive_ab, FuserParams(follow="edge"))
    line = drive(drive_ab, FuserParams(follow="line"))
    late = [i for i, (t, _, _) in enumerate(edge) if t > 15.0]
    xte_edge = np.array([edge[i][1].xte_m for i in late])
    xte_line = np.array([line[i][1].xte_m for i in late])
    y_true = np.array([edge[i][2] for i in late])
    assert np.sqrt(np.mean(xte_edge**2)) < 0.03  # on the line beside the edge
    assert np.max(np.abs(xte_line)) > 0.25  # follow line: the AB line's distance, which the edge's curve makes large
    o = edge[late[-1]][1]
    assert o.follow == "edge" and o.row_offset_m is not None
    herr_edge = np.array([edge[i][1].heading_error_rad for i in late])
    herr_line = np.array([line[i][1].heading_error_rad for i in late])
    assert np.sqrt(np.mean(herr_edge**2)) < 0.5 * np.sqrt(np.mean(herr_line**2))  # along the edge, not the AB line


def test_follow_edge_is_not_moved_by_rows_lines(drive_ab):
    """Rows lines (another source, a row 0.3 m to the left of the vehicle) go into their own offset
    state: the followed line stays the one beside the edge."""
    out = drive(drive_ab, FuserParams(follow="edge"), seconds=30.0, rows_y0=0.3)
    late = np.array([o.xte_m for t, o, _ in out if t > 15.0])
    assert np.sqrt(np.mean(late**2)) < 0.03
