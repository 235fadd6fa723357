"""3-D position, seed 002 §2.3.3 eqs. (1)-(3) and the frames of §2.5.1 eqs. (20), (28)."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.geometry import camera_to_vehicle, vehicle_to_camera
from rowpilot.nodes.headland.position import (depth_from_disparity, paper_camera_from_world, paper_world_from_camera,
                                              point_camera)
from rowpilot.sim.camera import mount_transform

K = np.array([[465.9, 0, 319.5], [0, 465.9, 239.5], [0, 0, 1.0]])
D = np.array([-0.06, 0.03, 0.0, 0.0, 0.0])   # rowpilot.sim's seed002 lens


def test_depth_from_disparity_is_f_b_over_d_and_nan_without_a_match():
    Z = depth_from_disparity(np.array([10.0, 3.494, 0.0, -1.0]), 465.9, 0.075)
    assert Z[0] == pytest.approx(465.9 * 0.075 / 10.0, rel=1e-12)
    assert Z[1] == pytest.approx(10.0, rel=1e-3)
    assert np.isnan(Z[2]) and np.isnan(Z[3])


def test_pinhole_point_is_eqs_2_3():
    u, v, Z = np.array([100.0, 319.5, 600.0]), np.array([50.0, 239.5, 470.0]), np.array([2.0, 5.0, 9.5])
    p = point_camera(u, v, Z, K)
    np.testing.assert_allclose(p[:, 0], (u - 319.5) * Z / 465.9, rtol=1e-12)
    np.testing.assert_allclose(p[:, 1], (v - 239.5) * Z / 465.9, rtol=1e-12)
    np.testing.assert_allclose(p[:, 2], Z)


def test_distorted_pixels_come_back_to_the_point_cv2_projected():
    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-2, 2, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(2, 10, 50)]
    uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    uv = uv.reshape(-1, 2)
    back = point_camera(uv[:, 0], uv[:, 1], pts[:, 2], K, D)
    np.testing.assert_allclose(back, pts, atol=1e-6)


def test_vehicle_frame_round_trip_and_the_camera_axis_meets_the_ground_where_trigonometry_says():
    T = mount_transform(0.5, 0.0, 2.0, 30.0)
    axis = camera_to_vehicle(np.array([[0.0, 0.0, 4.0]]), T)[0]
    # 30 deg down from 2 m: the axis point at depth 4 m is 4 cos 30 ahead, 2 - 4 sin 30 = 0 high
    assert axis == pytest.approx([0.5 + 4 * math.cos(math.radians(30)), 0.0, 0.0], abs=1e-12)
    p = np.random.default_rng(1).normal(size=(10, 3))
    np.testing.assert_allclose(vehicle_to_camera(camera_to_vehicle(p, T), T), p, atol=1e-12)


def test_paper_eq_28_inverts_eq_20_and_its_forward_axis_is_ours():
    p = np.random.default_rng(2).uniform(-3, 3, (20, 3))
    np.testing.assert_allclose(paper_camera_from_world(paper_world_from_camera(p)), p, atol=1e-12)
    # Z_W (forward) of eq. (20) is our vehicle x for a camera rotated 30 deg, at the world origin
    T = mount_transform(0.0, 0.0, 2.0, 30.0)
    np.testing.assert_allclose(paper_world_from_camera(p)[:, 2], camera_to_vehicle(p, T)[:, 0], atol=1e-12)


def test_wrong_shapes_raise_with_both_shapes():
    with pytest.raises(ShapeError, match=r"\(4,\)"):
        camera_to_vehicle(np.zeros(4), np.eye(4))
    with pytest.raises(ShapeError, match="2 pixels but 3 depths"):
        point_camera([1.0, 2.0], [1.0, 2.0], [1.0, 2.0, 3.0], K)
