"""The §2.5 turn path: eqs. (21)-(25), the CubicSpline join's tangents, R >= R_min everywhere,
the next row reached; §2.5.2 projection against cv2.projectPoints and rowpilot.sim's camera."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.evals.common import headland_rig
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.nodes.headland.path import (arc_angle_rad, arc_centre, beta_from_rows, project_path, radius_m,
                                          spline_join, turn_path)


def headings(P):
    d = np.diff(P, axis=0)
    return np.unwrap(np.arctan2(d[:, 1], d[:, 0]))


def curvature(P):
    h = headings(P)
    ds = np.hypot(*np.diff(P, axis=0).T)
    return np.abs(np.diff(h)) / ((ds[1:] + ds[:-1]) / 2)


@pytest.mark.parametrize("X,Z,rmin,R", [(0.3, 6.0, 5.0, 5.0), (7.0, 9.0, 5.0, 7.0), (-7.0, 9.0, 5.0, 7.0),
                                        (12.0, 6.0, 5.0, 6.0), (2.0, 3.0, 1.0, 2.0)])
def test_radius_is_the_shorter_coordinate_never_below_r_min(X, Z, rmin, R):
    assert radius_m(X, Z, rmin) == R


def test_centre_follows_eqs_22_to_24():
    assert arc_centre(3.0, 8.0, 3.0, +1) == (3.0, 5.0)      # (22), X_W > 0: left, Z_W - R ahead
    assert arc_centre(-3.0, 8.0, 3.0, -1) == (-3.0, 5.0)    # (22), X_W < 0
    assert arc_centre(9.0, 4.0, 4.0, +1) == (4.0, 0.0)      # (23), R = Z_W
    assert arc_centre(4.0, 4.0, 4.0, -1) == (-4.0, 0.0)     # (24), R = Z_W = |X_W|
    assert arc_centre(0.2, 3.0, 5.0, +1) == (5.0, 0.0)      # clamped R beyond Z_W: turn at once (ours)


def test_arc_angle_eq_25_and_beta_from_the_rows():
    assert arc_angle_rad(math.radians(60)) == pytest.approx(math.radians(60))
    assert arc_angle_rad(math.radians(-60)) == pytest.approx(math.radians(120))
    assert arc_angle_rad(beta_from_rows(0.0, +1)) == pytest.approx(math.pi / 2)     # rows straight ahead
    assert arc_angle_rad(beta_from_rows(math.radians(3), +1)) == pytest.approx(math.radians(93))


def test_spline_join_is_tangent_to_both_ends():
    P = spline_join(np.zeros(2), 0.0, np.array([5.0, 0.4]), 0.08, 0.001)
    h = headings(P)
    assert P[0] == pytest.approx([0, 0]) and P[-1] == pytest.approx([5.0, 0.4])
    assert h[0] == pytest.approx(0.0, abs=1e-3) and h[-1] == pytest.approx(0.08, abs=1e-3)


@pytest.mark.parametrize("spacing,pattern", [(1.1, "bulb"), (12.0, "u")])
@pytest.mark.parametrize("theta,offset", [(0.0, 0.0), (0.03, 0.05), (-0.02, -0.04)])
def test_turn_is_smooth_never_tighter_than_r_min_and_ends_in_the_next_row(spacing, pattern, theta, offset):
    p = HeadlandParams(row_spacing_m=spacing, path_step_m=0.05, turn="left")
    tp = turn_path((6.0, 0.1), theta, offset, p)
    assert tp.pattern == pattern and tp.R == 5.0 and tp.side == 1
    P = tp.points
    assert P[0] == pytest.approx([0.0, 0.0], abs=1e-9)
    h = headings(P)
    assert abs(h[0]) < 0.01                               # leaves along the vehicle's heading
    assert np.abs(np.diff(h)).max() < 0.05 / 5.0 * 1.5     # no kink: tangent continuous at every join
    assert curvature(P).max() <= 1 / 5.0 * 1.05            # R never below R_min
    # the last leg runs down the next row: on its centre line, against the row direction
    d, n = np.array([math.cos(theta), math.sin(theta)]), np.array([-math.sin(theta), math.cos(theta)])
    lateral = (P[-20:] - [0.0, offset]) @ n
    assert lateral == pytest.approx(np.full(20, spacing), abs=1e-6)
    assert (h[-1] - (theta + math.pi) + math.pi) % (2 * math.pi) - math.pi == pytest.approx(0.0, abs=1e-3)
    assert (P[-1] - [0.0, offset]) @ d < (np.array([6.0, 0.1]) - [0.0, offset]) @ d - p.entry_m + 1e-6


def test_u_turn_starts_with_the_papers_arc():
    p = HeadlandParams(row_spacing_m=12.0, path_step_m=0.02)
    tp = turn_path((8.0, 0.5), 0.0, 0.0, p)
    # eq. (22): R = max(min(0.5, 8), 5) = 5, O = (Z_W - R, R) = (3, 5); the arc runs through (3, 0)
    # and ends a quarter turn later at (8, 5)
    assert tp.centre_xy == (3.0, 5.0) and tp.alpha == pytest.approx(math.pi / 2)
    on_arc = np.abs(np.hypot(tp.points[:, 0] - 3.0, tp.points[:, 1] - 5.0) - 5.0) < 1e-3
    assert on_arc.sum() * 0.02 == pytest.approx(5.0 * math.pi / 2, rel=0.05)   # a quarter circle on O
    assert np.min(np.hypot(tp.points[:, 0] - 8.0, tp.points[:, 1] - 5.0)) < 0.02


def test_headland_behind_the_vehicle_is_refused():
    with pytest.raises(ShapeError, match="ahead"):
        turn_path((-1.0, 0.0))


def test_projection_is_cv2_project_points_with_distortion_and_agrees_with_the_sim_camera():
    rig = headland_rig()
    info = rig.info(0)
    K, D, T = info.K(), info.dist(), info.T()
    pts = np.c_[np.linspace(2.0, 9.0, 30), np.linspace(-1.0, 1.0, 30), np.zeros(30)]
    uv = project_path(pts, K, D, T, rig.width, rig.height)
    pc = (pts - T[:3, 3]) @ T[:3, :3]
    ref, _ = cv2.projectPoints(pc.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-9)
    sim_uv, _ = rig.project(pts)                              # the renderer's own projection
    np.testing.assert_allclose(uv, sim_uv, atol=1e-6)
    assert any(D) and np.abs(uv - project_path(pts, K, np.zeros(5), T, rig.width, rig.height)).max() > 1.0


def test_projection_drops_points_behind_and_clips_to_the_image():
    rig = headland_rig()
    info = rig.info(0)
    pts = np.array([[-3.0, 0.0, 0.0], [4.0, 0.0, 0.0], [4.0, 3.5, 0.0], [40.0, 0.0, 0.0]])
    uv = project_path(pts, info.K(), info.dist(), info.T(), rig.width, rig.height)
    assert len(uv) == 3                                       # the point behind the camera is gone
    assert uv[:, 0].min() >= 0 and uv[:, 0].max() <= rig.width - 1 and uv[:, 1].min() >= 0
    assert uv[1, 0] == 0.0                                    # 3.5 m to the left at 4 m: clipped to u = 0
