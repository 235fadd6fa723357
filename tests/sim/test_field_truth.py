"""Field geometry from the seeds and the ground truth in the vehicle frame."""
import math

import numpy as np
import pytest

from rowpilot.errors import ConfigError
from rowpilot.sim import make_field, truth


def test_soybean_ridges_follow_seed_002_fig_2b():
    f = make_field("soybean", seed=0)
    p = f.params
    # seed 002 §2.1: three rows on the ridge platform, 0.225 m either side of its centre line;
    # ridge bottom 1.100 m, platform 0.700 m, height 0.250 m
    assert (p.rows_per_ridge, p.row_spacing_m, p.ridge_base_m, p.ridge_top_m, p.ridge_height_m) == (3, 0.225, 1.1, 0.7, 0.25)
    x = 10.0
    c = float(f.row_shift_m(x))
    g = f.ground_height_m(np.full(5, x), c + np.array([0.0, 0.34, 0.36, 0.55, 0.56]))
    assert g[0] == pytest.approx(0.25) and g[1] == pytest.approx(0.25)
    assert 0 < g[2] < 0.25 and g[3] == pytest.approx(0.0, abs=1e-9)
    rows = np.sort(f.row_y0_m[:3])
    assert np.diff(rows) == pytest.approx([0.225, 0.225])
    # the truth says the rows grow on the ridge tops
    assert all(r.ground_z_m == pytest.approx(0.25) for r in truth(f, f.start_pose()).rows)


def test_cotton_geometry_is_within_the_issue_ranges_for_many_seeds():
    for seed in range(1, 5):
        f = make_field("cotton", seed=seed, row_length_m=20.0)
        assert 0.76 <= f.row_spacing_m <= 1.02
        assert f.bolls.ids.size > 300 and np.unique(f.bolls.ids).size == f.bolls.ids.size
        assert 0.03 <= f.bolls.diameter_m.min() and f.bolls.diameter_m.max() <= 0.05
        h = f.plants_xyz_m[:, 2]
        assert 0.6 <= h.min() and h.max() <= 1.2
    assert make_field("cotton", seed=0).row_spacing_m == 0.914        # seed 000 §2.5: 91.4 cm


def test_beet_plants_and_spacing():
    f = make_field("beet", seed=2)
    assert 0.45 <= f.row_spacing_m <= 0.50
    lo, hi = f.params.plant_width_m
    assert (lo, hi) == (0.01, 0.05)


def test_same_seed_same_field_and_hard_is_harder():
    a, b = make_field("beet", 4), make_field("beet", 4)
    assert np.array_equal(a.prim_xy_m, b.prim_xy_m) and np.array_equal(a.prim_bgr, b.prim_bgr)
    h = make_field("beet", 4, difficulty="hard")
    assert h.params.weeds_per_m2 > a.params.weeds_per_m2 and h.params.curve_amplitude_m > a.params.curve_amplitude_m
    with pytest.raises(ConfigError, match="row_spacing: unknown field parameter"):
        make_field("beet", 0, row_spacing=0.5)
    with pytest.raises(ConfigError, match="kind: expected one of"):
        make_field("maize")


def test_patches_agree_where_they_overlap():
    f = make_field("cotton", seed=3)
    a = f.patch(5.0, -1.0, 6.0, 0.0)
    b = f.patch(5.4, -0.6, 6.4, 0.4)
    k = int(round(0.4 / f.params.texel_m))
    # the same texels (float rounding of the noise lattice coordinates aside), away from the border
    # where the stones' blur sees different neighbours
    m = slice(40, -40)
    assert np.allclose(a.height_m[k:, k:][m, m], b.height_m[:-k, :-k][m, m], atol=1e-5)
    # lighting is computed per patch (shadows near a border may differ): compare away from borders
    d = np.abs(a.bgr[k:, k:][m, m].astype(int) - b.bgr[:-k, :-k][m, m].astype(int))
    assert np.mean(d <= 2) > 0.97


def test_truth_rows_offsets_and_headland_in_the_vehicle_frame():
    f = make_field("cotton", seed=0, curve_amplitude_m=0.0)
    s = f.row_spacing_m
    t = truth(f, (10.0, 0.0, 0.0))
    assert t.centre_offset_m == pytest.approx(0.0, abs=1e-9)
    assert abs(t.nearest_row_offset_m) == pytest.approx(s / 2)
    assert t.headland_distance_m == pytest.approx(f.headland_x_m - 10.0)
    # 0.1 m to the left and turned 5° left: rows appear 0.1 m further right, heading -5°
    psi = math.radians(5)
    t = truth(f, (10.0, 0.1, psi))
    assert t.centre_offset_m == pytest.approx(-0.1 / math.cos(psi), abs=1e-9)
    assert t.centre_heading_rad == pytest.approx(-psi)
    assert t.headland_distance_m == pytest.approx((f.headland_x_m - 10.0) / math.cos(psi))
    offs = [r.offset_m for r in t.rows]
    assert np.allclose(np.diff(offs), s / math.cos(psi))
    # a row's sampled points ahead lie on the line with that heading
    r = t.rows[0]
    pts = np.array(r.points_m)
    assert np.allclose(pts[:, 1], r.offset_m + pts[:, 0] * math.tan(r.heading_rad), atol=1e-4)


def test_truth_edge_and_crop_state_on_a_harvest_field():
    f = make_field("harvest", seed=1, edge_curve_amplitude_m=0.0, edge_y_m=2.0)
    t = truth(f, (-3.0, 0.0, 0.0))
    assert t.crop_state == "before_crop" and t.edge_offset_m == pytest.approx(2.0)
    t = truth(f, (50.0, -1.0, 0.0))
    assert t.crop_state == "in_crop" and t.edge_offset_m == pytest.approx(3.0) and t.rows == []
    assert t.headland_distance_m == pytest.approx(f.params.crop_end_x_m - 50.0)


def _ground_reach_m(rig):
    """Distance ahead of the lens (vehicle x) where the bottom and top centre pixels meet flat ground."""
    T, rays = rig.T(), rig.rays()
    out = []
    for v in (rig.height - 1, 0):
        d = T[:3, :3] @ rays[v, rig.width // 2].astype(np.float64)
        t = -T[2, 3] / d[2]
        out.append(t * d[0])
    return out


def test_seed002_rigs_the_issue_reading_and_the_papers_eqs_16_18():
    from rowpilot.sim import rig_preset
    # the issue's words "2 m high, 60°" read as 60° below the horizontal: rows 0.3-2.5 m ahead
    near, far = _ground_reach_m(rig_preset("seed002"))
    assert 0.25 < near < 0.4 and 2.3 < far < 2.7
    # seed 002 §2.5 eq. (18) rotates the camera by 30° about X_W, 2 m up; the 4:3 colour sensor
    # (69° x 54.5°) then sees the ground from 1.3 m to ~45 m: Table 4's 1-10 m headlands are in view
    r = rig_preset("seed002-headland")
    assert (r.width, r.height) == (1280, 960) and r.T()[2, 3] == pytest.approx(2.0)
    axis = r.T()[:3, 2]
    assert math.degrees(math.asin(-axis[2])) == pytest.approx(30.0)
    near, far = _ground_reach_m(r)
    assert 1.1 < near < 1.4 and far > 10.0
    vfov = 2 * math.degrees(math.atan(r.height / 2 / r.fy))
    assert vfov == pytest.approx(54.5, abs=0.5)


def test_harvest_crop_ends_in_a_ragged_wall_and_the_headland_is_stubble():
    """The standing crop stops within a few cm (a wall of crop height), a few stems stand beyond."""
    f = make_field("harvest", seed=2, crop_end_x_m=40.0, edge_curve_amplitude_m=0.0, edge_y_m=0.0)
    p = f.params
    P = f.patch(38.0, 0.5, 42.0, 4.5)   # inside the crop lane, across the end (no tramline here)
    x = P.x0_m + (np.arange(P.height_m.shape[1]) + 0.5) * P.texel_m
    tall = P.height_m > 0.5 * p.crop_height_m
    share = tall.mean(axis=0)
    assert share[x < 39.6].min() > 0.97                        # standing crop up to the end
    assert share[(x > 40.45) & (x < 40.6)].max() < 0.05        # stray stems only, half a metre on
    assert share[x > 40.7].max() == 0.0
    # the wall: from 90 % to 10 % of the rows standing within 0.3 m (ragged rows), not a 2 m ramp
    x90, x10 = x[np.argmax(share < 0.9)], x[np.argmax(share < 0.1)]
    assert 39.7 < x90 < x10 < 40.4 and x10 - x90 < 0.3
    # the top of the wall has the crop's height; beyond it, stubble of stubble_height_m
    top = np.median(P.height_m[:, (x > 39.0) & (x < 39.6)])
    stub = np.median(P.height_m[:, x > 41.0])
    assert top == pytest.approx(p.crop_height_m, rel=0.15)
    assert stub == pytest.approx(p.stubble_height_m * 0.875, rel=0.25)
    # the crop start is a wall too, with stubble in the headland before it
    Q = f.patch(-2.0, 0.5, 2.0, 4.5)
    xq = Q.x0_m + (np.arange(Q.height_m.shape[1]) + 0.5) * Q.texel_m
    sq = (Q.height_m > 0.5 * p.crop_height_m).mean(axis=0)
    assert sq[xq > 0.4].min() > 0.97 and sq[xq < -0.6].max() < 0.02
    assert np.median(Q.height_m[:, xq < -1.0]) > 0.5 * p.stubble_height_m


def test_hard_scales_every_variation_and_the_sensor_noise_for_every_kind():
    for kind in ("cotton", "soybean", "beet", "harvest"):
        d, h = make_field(kind, 0, row_length_m=4.0).params, make_field(kind, 0, "hard", row_length_m=4.0).params
        assert h.difficulty == "hard"
        # plant size variation: the ranges widen (harvest: the standing crop's height)
        if kind == "harvest":
            assert h.crop_height_variation > d.crop_height_variation
        else:
            assert np.ptp(h.plant_height_m) > np.ptp(d.plant_height_m)
            assert np.ptp(h.plant_width_m) > np.ptp(d.plant_width_m)
        # gaps (harvest: thin and flattened patches), weeds
        if kind == "harvest":
            assert h.crop_thin_per_ha > d.crop_thin_per_ha and h.flattened_patches > d.flattened_patches
        else:
            assert h.gap_probability > d.gap_probability
        assert h.weeds_per_m2 > d.weeds_per_m2
        # soil colour: darker and more varied; light: a lower sun, darker shadows
        assert sum(h.soil_bgr) < sum(d.soil_bgr) and h.soil_contrast > d.soil_contrast
        assert h.sun_elevation_deg < d.sun_elevation_deg and h.shadow_strength > d.shadow_strength
        # sensor noise
        assert h.exposure_sigma > d.exposure_sigma and h.color_noise_sigma > d.color_noise_sigma
        assert h.depth_noise_scale > d.depth_noise_scale


def test_hard_harvest_crop_height_varies_more_and_has_thin_patches():
    def heights(difficulty):
        f = make_field("harvest", 0, difficulty)
        y = float(f.edge_y_m(60.0))
        P = f.patch(20.0, y + 2.0, 120.0, y + 5.0, 0.08)    # a lane inside the crop (no tramline)
        return P.height_m[P.height_m > 0.3]
    d, h = heights("default"), heights("hard")
    assert np.std(h) > 1.4 * np.std(d)
    # thin patches stand 0.5-0.77 m (wheat); flattened ones lie at 0.25-0.35 m in both
    thin = lambda z: np.mean((z > 0.4) & (z < 0.65))  # noqa: E731
    assert thin(h) > 0.01 > 0.001 > thin(d)
