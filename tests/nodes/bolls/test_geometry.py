"""Height above ground: closed forms for the extrinsics form and for eqs. (5)-(7)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rowpilot.nodes.bolls.detect import detect
from rowpilot.geometry import back_project, camera_to_vehicle
from rowpilot.nodes.bolls.geometry import boll_depth_m, camera_info_from_params, eq5_theta_rad, heights_m, ray_at_height
from rowpilot.nodes.bolls.params import BollsParams

W, H = 1280, 720


def plane_depth_mm(info, a_m, s, float_out=False):
    """Depth along the optical axis of every pixel for the ground z = a + s * x (vehicle frame)."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    rays = np.stack(((u - info.cx) / info.fx, (v - info.cy) / info.fy, np.ones_like(u)), axis=-1)
    T = info.T()
    d = rays @ T[:3, :3].T
    o = T[:3, 3]
    # o_z + Z d_z = a + s (o_x + Z d_x)
    Z = (a_m + s * o[0] - o[2]) / (d[..., 2] - s * d[..., 0])
    return Z if float_out else np.round(Z * 1000).astype(np.uint16)


@pytest.mark.parametrize("slope", [0.0, 0.1, -0.2])
def test_tilted_plane_of_known_slope_gives_known_heights(slope):
    p = BollsParams(height_method="extrinsics", centre_offset_m=0.0)
    info = camera_info_from_params(W, H, p, camera_height_m=1.1)
    Z = plane_depth_mm(info, 0.3, slope, float_out=True)
    rng = np.random.default_rng(3)
    uv = np.column_stack((rng.uniform(0, W, 200), rng.uniform(0, H, 200)))
    z = Z[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    uv = np.floor(uv)  # the depth was sampled at integer pixels
    h, p_vehicle = heights_m(uv, z, info, p)
    np.testing.assert_allclose(h, 0.3 + slope * p_vehicle[:, 0], atol=1e-9)
    assert np.ptp(h) >= 0.5 * abs(slope)  # the slope shows in the heights (the view spans > 0.5 m in x)


def test_extrinsics_form_recovers_the_plane_through_uint16_millimetres_within_1mm():
    p = BollsParams(centre_offset_m=0.0)
    info = camera_info_from_params(W, H, p, camera_height_m=1.1)
    D = plane_depth_mm(info, 0.25, 0.15)
    v, u = np.mgrid[0:H:37, 0:W:53]
    uv = np.column_stack((u.ravel(), v.ravel())).astype(np.float64)
    h, pv = heights_m(uv, D[v.ravel(), u.ravel()] / 1000.0, info, p)
    # 0.5 mm depth rounding over a ray at most ~50 deg from the vertical: < 1 mm of height
    assert np.max(np.abs(h - (0.25 + 0.15 * pv[:, 0]))) < 1e-3


def test_eq5_corrected_theta_is_the_rays_angle_from_the_vertical_at_bottom_middle_top():
    p = BollsParams()  # mu = 81.9, Phi = 54
    th = np.degrees(eq5_theta_rad(np.array([H, H / 2, 0.0]), H, p))
    np.testing.assert_allclose(th, [81.9 + 27 - 90, 90 - 81.9, 90 - 81.9 + 27], atol=1e-12)


def test_eq5_as_printed_puts_the_optical_axis_at_45_9_degrees():
    th = np.degrees(eq5_theta_rad(np.array([H / 2]), H, BollsParams(eq5_reading="printed")))
    np.testing.assert_allclose(th, [27 + 18.9], atol=1e-12)


@pytest.mark.parametrize("v", [0.0, H / 2, float(H - 1)])
def test_eq7_with_range_depth_is_exact_on_a_level_plane_at_the_rows_eq5_maps_exactly(v):
    # On the centre column, the pinhole angle equals eq. (5)'s linear one at the top, middle and bottom
    p = BollsParams(height_method="eq7", eq7_depth="range", camera_height_m=1.1, centre_offset_m=0.0)
    info = camera_info_from_params(W, H, p, camera_height_m=1.1)
    Z = plane_depth_mm(info, 0.4, 0.0, float_out=True)
    vv = v if v != H - 1 else H  # the bottom edge of the image
    uv = np.array([[info.cx, vv]])
    z = back_project(uv, [1.0], info.K(), info.dist())  # ray with Z = 1
    T = info.T()
    dz = (z @ T[:3, :3].T)[0, 2]
    depth = (0.4 - 1.1) / dz  # Z where the ray meets z = 0.4
    h, _ = heights_m(uv, [depth], info, p)
    assert h[0] == pytest.approx(0.4, abs=1e-9)
    if vv == H / 2:
        assert Z[int(H / 2), int(info.cx)] == pytest.approx(depth, rel=1e-9)


def test_eq7_between_those_rows_is_within_its_linear_angle_error():
    # max |linear - pinhole| angle over the image for Phi = 54 deg, and the height error it gives
    p = BollsParams(height_method="eq7", eq7_depth="range", camera_height_m=1.1, centre_offset_m=0.0)
    info = camera_info_from_params(W, H, p, camera_height_m=1.1)
    v = np.arange(0, H + 1, 8, dtype=np.float64)
    uv = np.column_stack((np.full_like(v, info.cx), v))
    rays = back_project(uv, np.ones(len(v)), info.K(), info.dist()) @ info.T()[:3, :3].T
    depth = (0.4 - 1.1) / rays[:, 2]
    h, _ = heights_m(uv, depth, info, p)
    rng_m = depth * np.linalg.norm(back_project(uv, np.ones(len(v)), info.K(), info.dist()), axis=1)
    theta_true = np.arccos(-rays[:, 2] / np.linalg.norm(rays, axis=1))
    theta_eq5 = eq5_theta_rad(v, H, p)
    bound = rng_m * np.abs(np.cos(theta_eq5) - np.cos(theta_true)) + 1e-9
    assert np.all(np.abs(h - 0.4) <= bound)
    assert np.max(np.abs(h - 0.4)) > 1e-3  # and the error is real, not zero


def test_boll_depth_is_the_median_over_the_contour_despite_holes_and_outliers():
    img = np.full((60, 80, 3), 80, np.uint8)
    img[10:20, 10:20] = 250
    depth = np.full((60, 80), 1500, np.uint16)
    depth[10:20, 10:20] = 800
    depth[10:12, 10:20] = 1490   # 20 px of leaf edge behind the boll
    depth[15, 10:15] = 0          # no return
    det = detect(img, BollsParams())
    z, ok = boll_depth_m(depth, det)
    assert ok.tolist() == [True] and z[0] == pytest.approx(0.8)
    depth[10:20, 10:20] = 0
    z, ok = boll_depth_m(depth, det)
    assert ok.tolist() == [False]


def test_ray_at_height_inverts_the_back_projection():
    p = BollsParams()
    info = camera_info_from_params(W, H, p, camera_height_m=1.1)
    uv = np.array([[100.0, 50.0], [640.0, 360.0], [1200.0, 700.0]])
    pv = camera_to_vehicle(back_project(uv, [0.7, 0.8, 0.9], info.K(), info.dist()), info.T())
    np.testing.assert_allclose(ray_at_height(uv, pv[:, 2], info), pv, atol=1e-12)


def test_camera_rig_matches_the_papers_tilt():
    info = camera_info_from_params(W, H, BollsParams(), camera_height_m=1.0)
    axis = info.T()[:3, 2]
    assert math.degrees(math.asin(-axis[2])) == pytest.approx(81.9)
    assert axis[0] > 0  # looking forward


def test_centre_offset_moves_the_point_along_its_ray():
    p0 = BollsParams(centre_offset_m=0.0)
    p = BollsParams(centre_offset_m=0.014)
    info = camera_info_from_params(W, H, p, camera_height_m=1.9)
    uv = np.array([[640.0, 360.0], [50.0, 700.0]])
    h0, pv0 = heights_m(uv, [1.0, 1.2], info, p0)
    h, pv = heights_m(uv, [1.0, 1.2], info, p)
    np.testing.assert_allclose(np.linalg.norm(pv - pv0, axis=1), 0.014, atol=1e-12)
    cam = info.T()[:3, 3]
    u0 = (pv0 - cam) / np.linalg.norm(pv0 - cam, axis=1, keepdims=True)
    np.testing.assert_allclose(pv - pv0, 0.014 * u0, atol=1e-12)   # away from the camera
    assert np.all(h < h0)


def test_camera_info_from_params_encodes_as_a_message():
    from rowpilot.messages import decode, encode
    from rowpilot.messages.camera import CameraInfo

    info = camera_info_from_params(W, H, BollsParams(), camera_height_m=1.9)
    assert decode(encode(info), CameraInfo) == info


def test_eq7_range_is_the_same_along_an_image_row_of_a_level_camera():
    # the image x axis is horizontal: on a level plane every pixel of a row has the same Z and height
    p = BollsParams(height_method="eq7", eq7_depth="range", camera_height_m=1.1, centre_offset_m=0.0)
    info = camera_info_from_params(W, H, p, camera_height_m=1.1)
    Z = plane_depth_mm(info, 0.4, 0.0, float_out=True)
    uv = np.array([[0.0, 0.0], [info.cx, 0.0], [W - 1.0, 0.0]])
    h, _ = heights_m(uv, Z[0, [0, int(info.cx), W - 1]], info, p)
    assert np.ptp(h) < 1e-3 and h[1] == pytest.approx(0.4, abs=2e-3)
