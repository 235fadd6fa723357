"""The coarse-to-fine Pattern Hough search returns the exhaustive search's maximum (seed 004 §IV-C).

`pattern_hough` (branch and bound over θ blocks) against `pattern_hough_exhaustive` (every θ, s, o):
the same (θ, o, s), support and contrast, on the real BoniRob Kinect frames, on simulated fields and
on random feature maps with integer weights, whose many exact ties check the tie-breaking too.
"""
import dataclasses

import numpy as np
import pytest

from rowpilot.nodes.rows.params import HOUGH_SCORES, RowsParams
from rowpilot.nodes.rows.pattern import (FeatureMap, feature_map_colour, feature_map_depth, pattern_hough,
                                         pattern_hough_exhaustive)


def assert_same(fm, params):
    stats = {}
    fast = pattern_hough(fm, params, stats)
    full = pattern_hough_exhaustive(fm, params)
    assert (fast.theta, fast.o, fast.s) == (full.theta, full.o, full.s)
    assert fast.support == full.support and fast.contrast == full.contrast
    return stats


def test_same_maximum_on_the_bonirob_frames(bonirob_dir):
    from tests.nodes.rows.test_pattern_bonirob import PARAMS, frames, kinect_camera

    cam = kinect_camera()
    for block in (4, 16, 64):
        params = RowsParams(hough_theta_block=block, **PARAMS)
        for bgr, depth in frames(bonirob_dir):
            stats = assert_same(feature_map_colour(bgr, cam, params), params)
            # the point of the bound: most (block, s) pairs are never folded exactly
            assert stats["exact_folds"] < 0.5 * stats["block_pairs"]
            assert_same(feature_map_depth(depth, cam, params), params)


@pytest.mark.parametrize("score", HOUGH_SCORES)
@pytest.mark.parametrize("seed", range(24))
def test_same_maximum_and_ties_on_random_maps(seed, score):
    rng = np.random.default_rng(seed)
    n_noise, n_rows = rng.integers(0, 300), rng.integers(0, 5)
    s, th, o = rng.uniform(0.35, 0.65), rng.uniform(0, np.pi), rng.uniform(0, 0.3)
    pts = [rng.uniform([0, -2.5], [6, 2.5], (n_noise, 2))]
    for n in range(n_rows):
        t = rng.uniform(-3, 3, 60)
        r = n * s + o + rng.normal(0, 0.01, 60)
        pts.append(np.column_stack([r * np.cos(th) - t * np.sin(th), r * np.sin(th) + t * np.cos(th)]))
    xy = np.concatenate(pts)
    if len(xy) == 0:
        xy = np.array([[1.0, 0.0]])
    w = rng.integers(1, 4, len(xy)).astype(np.float64)  # small integers: exact ties everywhere
    params = RowsParams(expected_spacing_m=0.5, hough_theta_block=int(rng.choice([1, 3, 16, 50])),
                        theta_range_deg=float(rng.choice([180.0, 30.0])), hough_score=score)
    assert_same(FeatureMap(xy, w, 0.01), params)


def test_same_maximum_on_simulated_fields():
    from rowpilot import sim
    from rowpilot.geometry import Camera

    for kind, rig, k in (("beet", "seed004", 3), ("cotton", "seed000", 3), ("soybean", "seed002", 2)):
        field = sim.make_field(kind, seed=1)
        r = sim.rig_preset(rig, 320, 180)
        cam = Camera.from_info(r.info(0))
        x = 20.0
        pose = (x, float(field.row_y0_m[k] + field.row_shift_m(x) + 0.1), 0.05)
        bgr, depth = sim.render(field, pose, r, seed=3)
        params = RowsParams(expected_spacing_m=float(field.row_spacing_m))
        assert_same(feature_map_colour(bgr, cam, params), params)
        assert_same(feature_map_depth(depth, cam, params), params)
        assert_same(feature_map_colour(bgr, cam, params), dataclasses.replace(params, theta_range_deg=20.0))
        beet = dict(colour_smooth_px=1.0, colour_threshold="noise", keep_colour=1.0, hough_score="excess")
        p = dataclasses.replace(params, **beet)
        assert_same(feature_map_colour(bgr, cam, p), p)


def test_exhaustive_is_selectable():
    xs = np.arange(0.5, 5.0, 0.05)
    xy = np.concatenate([np.column_stack([xs, np.full_like(xs, y)]) for y in (0.205, 0.705, 1.205)])
    fm = FeatureMap(xy, np.ones(len(xy)), 0.01)
    # three rows along x at y = 0.205, 0.705, 1.205: θ within a bin of 90°, s = 0.5, o = 0.205 (the bin
    # [0.20, 0.21)); the grid's θ nearest 90° is 90.06°, which tilts the far cells out of the bin
    for search in ("exhaustive", "branch-and-bound"):
        p = pattern_hough(fm, RowsParams(hough_search=search))
        assert abs(np.rad2deg(p.theta) - 90) < 0.6 and p.s == pytest.approx(0.5) and p.o == pytest.approx(0.205)
        assert p.support >= 0.95 * len(xy)
