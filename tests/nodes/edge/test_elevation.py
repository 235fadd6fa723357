"""§3/§5/§5.1: point cloud, cell medians, circular buffers and hole filling, EM."""
import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.evals.scenes.edge import StepScene, camera_info, render_depth
from rowpilot.geometry import cloud_from_depth
from rowpilot.nodes.edge.elevation import Mixture, cell_medians, em_gmm, update_buffers
from rowpilot.nodes.edge.params import EdgeParams

P = EdgeParams()


def test_em_recovers_two_known_gaussians_from_a_poor_start():
    rng = np.random.default_rng(5)
    n = 3750  # one grid's cells
    crop = rng.random(n) < 0.35
    h = np.where(crop, rng.normal(0.62, 0.027, n), rng.normal(0.037, 0.028, n))  # Table 2, field B
    start = Mixture((0.5, 0.5), (0.2, 0.4), (0.05 ** 2, 0.05 ** 2))
    mix, _ = em_gmm(h, start, EdgeParams(em_iterations=200, em_tol=1e-10, sigma_min=0.005))
    # sampling error of a mean is σ/√n_k ≈ 0.001 m; of a σ, σ/√(2 n_k) ≈ 0.0006 m
    assert mix.crop_seen
    assert mix.pi[1] == pytest.approx(crop.mean(), abs=0.005)
    assert mix.mu[0] == pytest.approx(0.037, abs=0.003)
    assert mix.mu[1] == pytest.approx(0.62, abs=0.003)
    assert np.sqrt(mix.var[0]) == pytest.approx(0.028, abs=0.002)
    assert np.sqrt(mix.var[1]) == pytest.approx(0.027, abs=0.002)


def test_em_warm_start_converges_in_fewer_iterations_than_a_cold_one():
    rng = np.random.default_rng(6)
    h = np.concatenate([rng.normal(0.05, 0.02, 2000), rng.normal(0.5, 0.03, 1500)])
    p = EdgeParams(em_iterations=100, em_tol=1e-8)
    cold, it_cold = em_gmm(h, Mixture((0.5, 0.5), (0.2, 0.3), (0.1 ** 2, 0.1 ** 2)), p)
    warm, it_warm = em_gmm(h + rng.normal(0, 0.001, h.size), cold, p)
    assert it_warm < it_cold
    assert warm.mu == pytest.approx(cold.mu, abs=0.002)


def test_em_on_bare_ground_reports_no_crop_and_keeps_the_last_crop_class():
    rng = np.random.default_rng(7)
    prior = Mixture((0.6, 0.4), (0.04, 0.61), (0.03 ** 2, 0.02 ** 2))
    mix, _ = em_gmm(rng.normal(0.05, 0.02, 3000), prior, P)
    assert not mix.crop_seen
    assert mix.mu[0] == pytest.approx(0.05, abs=0.002)
    assert (mix.mu[1], mix.var[1]) == (0.61, 0.02 ** 2)


def test_cell_medians_equal_numpys_median_per_cell():
    rng = np.random.default_rng(8)
    pts = np.stack([rng.uniform(5, 20, 20000), rng.uniform(0, 8, 20000), rng.normal(0.3, 0.2, 20000)], 1)
    med, counts = cell_medians(pts, P)
    i = np.floor((pts[:, 0] - P.ox) / P.ch).astype(int)
    j = np.floor((pts[:, 1] - P.oy) / P.cw).astype(int)
    inside = (i >= 0) & (i < P.gh) & (j >= 0) & (j < P.gw)
    assert counts.sum() == inside.sum()
    for (a, b) in [(0, 0), (10, 37), (49, 74), (25, 3)]:
        sel = inside & (i == a) & (j == b)
        assert counts[a, b] == sel.sum()
        assert med[a, b] == pytest.approx(np.median(pts[sel, 2]), abs=1e-4)  # 0.1 mm sort key


def test_holes_are_filled_from_the_buffer_mean_then_drain():
    buf = np.full((3, 1, 2), np.nan)
    seen = np.array([[0.5, 0.1]])
    for h in (0.5, 0.6, 0.7):
        buf, rep, filled = update_buffers(buf, np.array([[h, 0.1]]))
        assert filled == 0
    assert buf[:, 0, 0].tolist() == [0.7, 0.6, 0.5]  # newest first
    hole = np.array([[np.nan, 0.1]])
    buf, rep, filled = update_buffers(buf, hole)
    assert filled == 1 and rep[0, 0] == pytest.approx(0.65)  # oldest (0.5) dropped, mean of the rest
    buf, rep, filled = update_buffers(buf, hole)
    assert filled == 1 and rep[0, 0] == pytest.approx(0.7)
    buf, rep, filled = update_buffers(buf, hole)
    assert filled == 0 and np.isnan(rep[0, 0])  # three frames unseen: a true hole
    assert rep[0, 1] == 0.1 and not np.any(np.isnan(seen))


def test_cloud_from_depth_puts_a_rendered_flat_field_at_its_height():
    info = camera_info(pitch_deg=25.0)
    scene = StepScene(b=100.0, m=0.0, ground_m=0.03)  # the crop's edge far away: all ground
    depth = render_depth(scene, info)
    cloud = cloud_from_depth(depth, info)
    assert cloud.shape == ((depth > 0).sum(), 3)
    # depth is rounded to 1 mm along the axis: height error ≤ 0.5 mm · (slant / depth) ≲ 1 mm
    assert np.max(np.abs(cloud[:, 2] - 0.03)) < 2e-3
    assert cloud[:, 0].min() > 1.0  # everything in front of the camera


def test_cloud_from_depth_places_the_crop_top_at_its_height_and_edge():
    info = camera_info()
    scene = StepScene(b=4.0, m=0.0, crop_m=0.7, ground_m=0.0)
    cloud = cloud_from_depth(render_depth(scene, info), info)
    top = cloud[cloud[:, 2] > 0.69]
    assert top.shape[0] > 1000 and np.all(top[:, 1] > 4.0 - 1e-2)


def test_cloud_from_depth_rejects_a_mismatched_image():
    info = camera_info()
    with pytest.raises(ShapeError, match="uint16"):
        cloud_from_depth(np.zeros((512, 640), np.float32), info)
    with pytest.raises(ShapeError, match="320x256 but its CameraInfo is for 640x512"):
        cloud_from_depth(np.zeros((256, 320), np.uint16), info)


def test_rays_with_distortion_match_the_simulators_independent_inversion():
    from rowpilot.geometry import _cloud_rays as _rays
    from rowpilot.sim import camera as sim_camera

    rig = sim_camera.rig_preset("seed003")  # k1 = -0.02
    info = rig.info()
    rays, t = _rays(info.width, info.height, info.fx, info.fy, info.cx, info.cy, tuple(info.D),
                    tuple(info.T_vehicle_camera), 1)
    ref = (rig.rays().reshape(-1, 3) @ rig.T()[:3, :3].T).reshape(info.height, info.width, 3)
    # float32 rays: 1e-6 of a unit ray is 0.02 mm at 20 m
    assert np.max(np.abs(rays.transpose(1, 2, 0) - ref)) < 1e-6
    assert t == pytest.approx(rig.T()[:3, 3])
