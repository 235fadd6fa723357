"""The colour segmentation options of the pattern feature map and Pattern Hough's "excess" score.

Oracles: Gaussian tails for the noise threshold, a two-level image for Otsu's, the fold's own mean
for the null support; and the real BoniRob Kinect frames, where the beet preset's segmentation must
find the same three rows as the paper's TGI > 0.06.
"""
import numpy as np
import pytest
from scipy.stats import norm

from rowpilot.nodes.rows.params import RowsParams
from rowpilot.nodes.rows.pattern import (FeatureMap, _fold, _line_histogram, _null_support, _thetas, detect_pattern,
                                         pattern_hough, segment_colour, tgi)


def grey_noise(sigma: float, shape=(360, 640), seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(np.rint(rng.normal(150, sigma, (*shape, 3))), 0, 255).astype(np.uint8)


def test_fixed_threshold_is_the_papers_tgi():
    bgr = grey_noise(6.0)
    g, thr, floor = segment_colour(bgr, RowsParams())
    assert thr == 0.06 and floor == 0.0
    assert np.array_equal(g, tgi(bgr))


def test_noise_threshold_passes_the_gaussian_tail():
    # grey soil with independent colour noise σ = 6 counts per channel: TGI = G − 0.39 R − 0.61 B is
    # Gaussian with σ = 6/255·√(1 + 0.39² + 0.61²); median + 3 robust σ passes the 3σ tail, 0.135 %
    # (the paper's fixed 0.06 passes 2.1σ of it: 1.8 % of the soil, and more the noisier the camera)
    bgr = grey_noise(6.0)
    g, thr, floor = segment_colour(bgr, RowsParams(colour_threshold="noise", colour_noise_k=3.0))
    sigma = 6 / 255 * np.sqrt(1 + 0.39 ** 2 + 0.61 ** 2)
    assert thr == pytest.approx(floor + 3 * sigma, rel=0.05)
    assert np.mean(g > thr) == pytest.approx(norm.sf(3), rel=0.25)
    assert np.mean(g > 0.06) == pytest.approx(norm.sf(0.06 / sigma), rel=0.1)


def test_smoothing_divides_the_noise():
    # a Gaussian of σ = 1 px averages noise over 4π σ² ≈ 12.6 pixels: the index's σ falls ~3.5×
    raw = segment_colour(grey_noise(6.0), RowsParams(colour_threshold="noise"))
    smooth = segment_colour(grey_noise(6.0), RowsParams(colour_threshold="noise", colour_smooth_px=1.0))
    ratio = (raw[1] - raw[2]) / (smooth[1] - smooth[2])
    assert 3.0 < ratio < 4.2


def test_otsu_splits_two_levels():
    bgr = np.full((100, 200, 3), (150, 150, 150), np.uint8)
    bgr[:, 120:] = (60, 200, 80)  # 40 % green
    for index in ("tgi", "exg", "exgr", "cive"):
        g, thr, _ = segment_colour(bgr, RowsParams(colour_index=index, colour_threshold="otsu"))
        assert np.array_equal(g > thr, np.broadcast_to(np.arange(200) >= 120, g.shape)), index


def test_null_support_is_the_mean_over_offsets():
    rng = np.random.default_rng(1)
    fm = FeatureMap(rng.uniform([0, -2.5], [6, 2.5], (500, 2)), rng.uniform(0.1, 3, 500), 0.01)
    p = RowsParams(hough_score="excess")
    thetas = _thetas(p)
    h, r0 = _line_histogram(fm, thetas, p.offset_res_m)
    for s in (33, 47, 62):
        H = _fold(h, s, int(round(r0 / p.offset_res_m)) % s)
        assert np.allclose(H.mean(axis=1), _null_support(fm, s, p))
    assert _null_support(fm, 47, RowsParams()) == 0.0


def test_excess_stops_the_finest_comb_winning_on_noise():
    # three rows 0.47 m apart among uniform noise ten times as heavy: the support alone grows as the
    # comb gets finer (more noise on more lines) and takes s− = 0.32; the excess finds the rows
    rng = np.random.default_rng(2)
    t = rng.uniform(1.5, 6, (3, 40))
    rows = np.concatenate([np.column_stack([t[i], np.full(40, -0.47 + 0.47 * i) + rng.normal(0, 0.01, 40)])
                           for i in range(3)])
    noise = rng.uniform([1.5, -2.5], [6, 2.5], (1200, 2))
    fm = FeatureMap(np.concatenate([rows, noise]), np.ones(120 + 1200), 0.01)
    base = dict(expected_spacing_m=0.475, theta_range_deg=20.0)
    assert pattern_hough(fm, RowsParams(**base)).s == pytest.approx(0.33, abs=0.015)
    p = pattern_hough(fm, RowsParams(hough_score="excess", **base))
    assert p.s == pytest.approx(0.47, abs=0.015) and abs(np.rad2deg(p.theta) - 90) < 1.5


def test_beet_preset_segmentation_finds_the_papers_rows_on_bonirob(bonirob_dir):
    from rowpilot.evals.common import ROWS_AUTO
    from tests.nodes.rows.test_pattern_bonirob import PARAMS, frames, kinect_camera

    chosen, _ = ROWS_AUTO["beet"]
    cam = kinect_camera()
    for bgr, _ in frames(bonirob_dir):
        paper = detect_pattern(cam, RowsParams(**PARAMS), bgr=bgr)
        ours = detect_pattern(cam, RowsParams(**dict(chosen, **PARAMS)), bgr=bgr)
        assert ours.quality == "good" and len(ours.rows) == 3, ours.reason
        assert ours.spacing_m == pytest.approx(paper.spacing_m, abs=0.011)
        assert np.allclose([r.offset_m for r in ours.rows], [r.offset_m for r in paper.rows], atol=0.011)
        assert abs(np.rad2deg(ours.heading_rad)) < 5


def test_lsq_refinement_recovers_the_angle_of_wide_rows():
    # four rows 0.9 m apart, canopies 0.5 m wide seen 1.5 m long (cotton under the seed 000 camera),
    # turned 6°: the Hough's best 1-cm bin rides a diagonal through the blobs, the weighted centre
    # lines do not
    from rowpilot.nodes.rows.pattern import refine_pattern

    rng = np.random.default_rng(4)
    th_true, s_true, o_true = np.deg2rad(96.0), 0.9, 0.3
    pts = []
    for n in range(-2, 2):
        t = rng.uniform(0.5, 2.0, 900)
        r = n * s_true + o_true + rng.uniform(-0.25, 0.25, 900)
        x0, y0 = r * np.cos(th_true), r * np.sin(th_true)
        pts.append(np.column_stack([x0 + t * np.sin(th_true), y0 - t * np.cos(th_true)]))  # along the line
    xy = np.concatenate(pts)
    fm = FeatureMap(xy, rng.uniform(0.5, 1.0, len(xy)), 0.01)
    p = RowsParams(expected_spacing_m=0.9, theta_range_deg=20.0, pattern_refine="lsq")
    pat = pattern_hough(fm, p)
    ref = refine_pattern(pat, fm, p)
    assert abs(np.rad2deg(pat.theta - th_true)) > 2  # the Hough's (98.5°, s = 0.85 m)
    assert abs(np.rad2deg(ref.theta - th_true)) < 1
    assert ref.s == pytest.approx(s_true, abs=0.01) and ref.o == pytest.approx(o_true % s_true, abs=0.03)
    assert abs(np.rad2deg(ref.theta - th_true)) <= abs(np.rad2deg(pat.theta - th_true))
