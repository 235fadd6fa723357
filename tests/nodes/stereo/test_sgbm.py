"""Host stereo: closed form on a shifted texture, the simulator's pair against its true depth."""
import cv2
import numpy as np
import pytest

from rowpilot.messages.camera import CameraInfo
from rowpilot.nodes.stereo.params import StereoParams
from rowpilot.nodes.stereo.sgbm import depth_mm, disparity_range, matcher, rectification


def ideal_info(w=320, h=240, f=300.0, baseline=0.12):
    return CameraInfo(stamp_ns=0, width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2, baseline_m=baseline)


def test_texture_shifted_by_d_pixels_gives_depth_f_b_over_d():
    rng = np.random.default_rng(3)
    texture = (rng.random((240, 400)) * 255).astype(np.uint8)
    d = 24
    left, right = texture[:, 20:340], texture[:, 20 + d:340 + d]  # right sees the scene shifted left by d
    info = ideal_info()
    depth, _ = depth_mm(left, right, rectification(info, None), matcher(StereoParams(num_disparities=64)))
    inner = depth[20:-20, 80:-20]
    expected_mm = 300.0 * 0.12 / d * 1000
    assert np.count_nonzero(inner) > 0.95 * inner.size
    assert np.median(inner[inner > 0]) == pytest.approx(expected_mm, rel=0.01)


def test_rectifying_an_ideal_pair_from_two_infos_keeps_focal_and_baseline():
    left = ideal_info()
    T = np.eye(4)
    T[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # looking forward
    Tr = T.copy()
    Tr[:3, 3] = T[:3, 0] * 0.12  # 12 cm to the camera's right
    left = CameraInfo(**{**{f: getattr(left, f) for f in left.__struct_fields__}, "T_vehicle_camera": list(T.ravel())})
    right = CameraInfo(**{**{f: getattr(left, f) for f in left.__struct_fields__}, "T_vehicle_camera": list(Tr.ravel())})
    rect = rectification(left, right)
    assert rect.baseline_m == pytest.approx(0.12, rel=1e-6)
    assert rect.f_px == pytest.approx(300.0, rel=0.02)
    assert np.allclose(rect.info.T(), T, atol=1e-6)


def test_depth_of_the_simulators_pair_matches_its_true_depth():
    from rowpilot import sim

    field = sim.make_field("soybean", seed=2)
    rig = sim.rig_preset("seed002", 640, 480)
    left, right, truth_mm = sim.render_pair(field, field.start_pose(), rig, seed=1)
    info = rig.info(0)
    rect = rectification(info, rig.right().info(0), rectify=False)
    depth, _ = depth_mm(left, right, rect, matcher(StereoParams(method="sgbm")))
    both = (depth > 0) & (truth_mm > 0)
    assert both.mean() > 0.6
    rel = np.abs(depth[both].astype(float) - truth_mm[both]) / truth_mm[both]
    assert np.median(rel) < 0.03


def looking_down_info(height_m=2.0, w=320, h=240, f=300.0, baseline=0.12):
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [-1, 0, 0], [0, 0, -1]]  # optical z down, x right = vehicle -y
    T[2, 3] = height_m
    return CameraInfo(stamp_ns=0, width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2,
                      baseline_m=baseline, T_vehicle_camera=list(T.ravel()))


def test_disparity_range_of_a_camera_looking_down_spans_ground_to_crop_top():
    # straight down from 2 m every pixel's optical depth is its height drop: ground at Z = 2 m
    # (d = f·B/2 = 18 px), crop tops 1 m up at Z = 1 m (d = 36 px); 2 px margin each way -> 16..38
    assert disparity_range(looking_down_info(), 300.0, 0.12, crop_height_m=1.0, max_depth_m=20.0) == (16, 32)
    assert disparity_range(looking_down_info(height_m=0.9), 300.0, 0.12, 1.0, 20.0) is None  # camera below the crop


@pytest.fixture(scope="module")
def pair_640x480():
    """The simulator's 640x480 pair (seed 2), fully rectified, with its true depth where the depth is."""
    from rowpilot import sim

    field = sim.make_field("soybean", seed=2)
    rig = sim.rig_preset("seed002", 640, 480)
    left, right, truth_mm = sim.render_pair(field, field.start_pose(), rig, seed=1)
    rect = rectification(rig.info(0), rig.right().info(0))
    return left, right, cv2.remap(truth_mm, *rect.map_left, cv2.INTER_NEAREST), rect


def test_fast_methods_range_holds_every_true_disparity_of_the_simulators_pair(pair_640x480):
    _, _, truth_mm, rect = pair_640x480
    m = matcher(StereoParams(method="fast"), rect)
    d_true = rect.f_px * rect.baseline_m * 1000 / truth_mm[truth_mm > 0]
    assert m.row_step == 2 and m.num_disparities < 128
    assert m.min_disparity <= d_true.min() and d_true.max() < m.min_disparity + m.num_disparities


def test_fast_method_on_the_simulators_pair_is_within_3_percent_of_the_truth(pair_640x480):
    left, right, truth_mm, rect = pair_640x480
    depth, _ = depth_mm(left, right, rect, matcher(StereoParams(), rect))  # fast: the default
    both = (depth > 0) & (truth_mm > 0)
    assert both.sum() > 0.8 * (truth_mm > 0).sum()  # SGBM's full search covers ~72 %
    rel = np.abs(depth[both].astype(float) - truth_mm[both]) / truth_mm[both]
    assert np.median(rel) < 0.03
    assert np.percentile(rel, 90) < 0.10
