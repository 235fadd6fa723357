"""§5.2, §6 and the whole step: a step-shaped cloud with a known edge gives that edge."""
import numpy as np
import pytest

from rowpilot.errors import ShapeError
from rowpilot.evals.scenes.edge import StepScene, camera_info, render_depth, step_cloud
from rowpilot.nodes.edge.belief import bayes_update
from rowpilot.nodes.edge.candidates import scanline_candidates, step_correlation
from rowpilot.geometry import cloud_from_depth
from rowpilot.nodes.edge.elevation import Mixture
from rowpilot.nodes.edge.params import EdgeParams
from rowpilot.nodes.edge.track import EdgeTrack, step

P = EdgeParams()


def test_step_correlation_is_pearsons_r_and_peaks_at_the_edge():
    labels = np.zeros((P.gh, P.gw), np.uint8)
    labels[:, 32:] = 1  # crop from column 32 (left side)
    labels[0, 50] = 0  # one misclassified cell
    observed = np.ones((P.gh, P.gw), bool)
    observed[1, :10] = False
    r = step_correlation(labels, observed, P)
    for row in (0, 1):
        for d in (15, 32, 60):
            g = (np.arange(P.gw) >= d)[observed[row]]
            assert r[row, d - 1] == pytest.approx(np.corrcoef(g, labels[row][observed[row]])[0, 1])
    c = scanline_candidates(labels, observed, P)
    assert c.valid.all()
    assert c.y == pytest.approx(np.full(P.gh, P.oy + 32 * P.cw))
    assert c.r_max[2] == pytest.approx(1.0)
    assert c.x == pytest.approx(P.ox + (np.arange(P.gh) + 0.5) * P.ch)


def test_scan_lines_all_crop_all_ground_or_wrong_way_round_are_invalid():
    labels = np.zeros((P.gh, P.gw), np.uint8)
    labels[1] = 1
    labels[2, :30] = 1  # crop on the right of the step, the model wants it on the left
    labels[3, 30:] = 1
    c = scanline_candidates(labels, np.ones((P.gh, P.gw), bool), P)
    assert c.valid[:4].tolist() == [False, False, False, True]
    flipped = scanline_candidates(labels, np.ones((P.gh, P.gw), bool), EdgeParams(crop_side="right"))
    assert flipped.valid[:4].tolist() == [False, False, True, False]
    assert flipped.y[2] == pytest.approx(P.oy + 30 * P.cw)


def test_bayes_filter_needs_consecutive_evidence_to_flip_a_cell():
    mix = Mixture((0.5, 0.5), (0.04, 0.6), (0.03 ** 2, 0.03 ** 2))
    L = np.full((P.gh, P.gw), -P.logodds_max)  # sure it is ground
    crop = np.full((P.gh, P.gw), 0.6)
    flips = []
    for _ in range(4):
        L, belief, labels = bayes_update(L, crop, mix, P)
        flips.append(int(labels[0, 0]))
    # from −6 by +4 a frame: −2, 2 (belief 0.88 ≥ b = 0.8), 6, 6
    assert flips == [0, 1, 1, 1]
    assert belief[0, 0] == pytest.approx(1 - 1 / (1 + np.exp(P.logodds_max)))
    # a height above the crop mean is crop, whatever the ground's width
    wide = Mixture((0.5, 0.5), (0.04, 0.6), (0.06 ** 2, 0.015 ** 2))
    _, _, labels = bayes_update(np.zeros((P.gh, P.gw)), np.full((P.gh, P.gw), 1.5), wide, P)
    assert labels.all()


@pytest.mark.parametrize("b, heading_deg, side", [(4.03, 3.0, "left"), (5.23, -5.0, "left"),
                                                  (3.55, 1.0, "right")])
def test_a_step_shaped_cloud_gives_its_edge(b, heading_deg, side):
    rng = np.random.default_rng(1)
    p = EdgeParams(crop_side=side)
    scene = StepScene(b=b, m=np.tan(np.radians(heading_deg)), crop_side=side)
    track = EdgeTrack.empty(p)
    for _ in range(5):
        track, edge = step(track, step_cloud(scene, 60000, rng, noise_m=0.03), p)
    assert edge.quality == "ok" and edge.state == "guidance"
    # candidates sit on cell boundaries (cw = 0.1 m); the fit over 50 rows averages that down
    assert edge.line.b == pytest.approx(b, abs=0.03)
    assert np.degrees(edge.line.heading_rad) == pytest.approx(heading_deg, abs=0.3)
    assert edge.mixture.mu == pytest.approx((0.03, 0.6), abs=0.01)
    assert edge.confidence.correlation > 0.95 and edge.confidence.valid == 1.0


def test_a_rendered_depth_image_gives_the_edge_through_the_whole_pipeline():
    info = camera_info()
    scene = StepScene(b=4.0, m=np.tan(np.radians(-2.0)))
    depth = render_depth(scene, info, noise_m=0.02, rng=np.random.default_rng(2))
    track = EdgeTrack.empty(P)
    for _ in range(3):
        track, edge = step(track, cloud_from_depth(depth, info), P)
    # the crop's wall (seen face-on from the camera) raises the medians of the cells it crosses,
    # which pulls the edge up to one cell towards the ground side
    assert edge.line.b == pytest.approx(4.0, abs=0.07)
    assert np.degrees(edge.line.heading_rad) == pytest.approx(-2.0, abs=0.5)
    msg = edge.to_message(stamp_ns=123)
    assert msg.state == "guidance" and msg.quality == "ok"
    assert msg.lateral_offset_m == pytest.approx(edge.line.b)
    assert len(msg.candidates_x_m) == len(msg.candidates_y_m) == len(msg.candidates_inlier) > 20


def test_a_gated_out_edge_is_held_then_dropped_then_reacquired():
    rng = np.random.default_rng(4)
    p = EdgeParams(reacquire_frames=3)
    track = EdgeTrack.empty(p)
    for _ in range(3):
        track, edge = step(track, step_cloud(StepScene(b=4.0, m=0.0), 40000, rng), p)
    assert edge.line.b == pytest.approx(4.0, abs=0.06)
    # a tramline: the edge jumps 1.3 m (§8 second field), outside γ = 0.5 m
    jumped = StepScene(b=2.7, m=0.0)
    qualities = []
    for _ in range(8):
        track, edge = step(track, step_cloud(jumped, 40000, rng), p)
        qualities.append(edge.quality)
    assert qualities[:4] == ["ok", "held", "held", "none"]  # the filter lags one frame
    assert qualities[-1] == "ok" and edge.line.b == pytest.approx(2.7, abs=0.06)


def test_nothing_to_see_is_an_answer_with_a_reason():
    track, edge = step(EdgeTrack.empty(P), np.zeros((0, 3), np.float32), P)
    assert edge.quality == "none" and edge.line is None and "candidates" in edge.reason
    assert edge.holes == P.gh * P.gw
    with pytest.raises(ShapeError, match="EdgeTrack.empty"):
        step(track, np.zeros((0, 3)), EdgeParams(gh=40))


def test_refined_candidates_find_an_edge_inside_a_cell_that_the_faithful_ones_round():
    rng = np.random.default_rng(9)
    scene = StepScene(b=4.02, m=0.0)  # cell [3.95, 4.05) (oy = 0.25, cw = 0.1) holds 30 % crop
    out = {}
    for method in ("faithful", "refined"):
        p = EdgeParams(line_method=method)
        track = EdgeTrack.empty(p)
        for _ in range(3):
            track, edge = step(track, step_cloud(scene, 150000, rng, noise_m=0.02), p)
        out[method] = edge.line.b
    assert out["faithful"] == pytest.approx(4.05, abs=1e-6)  # eq. (7): on the nearest boundary
    # 40 points a cell: the crop share of the boundary cell is 0.3 ± 0.07, averaged over 50 rows
    assert out["refined"] == pytest.approx(4.02, abs=0.005)


def test_a_ramp_of_smeared_heights_behind_the_crops_end_does_not_move_the_end():
    rng = np.random.default_rng(12)
    scene = StepScene(b=4.0, m=0.0, crop_m=0.9, ground_m=0.1, x_end=12.0)
    ends = {}
    for sigmas in (0.0, 2.0):
        p = EdgeParams(end_sigmas=sigmas)
        track = EdgeTrack.empty(p)
        for _ in range(4):
            pts = step_cloud(scene, 80000, rng, noise_m=0.02)
            # depth smears the end: heights fall from the crop's to the ground's over 2 m behind it
            ramp = (pts[:, 0] >= 12.0) & (pts[:, 0] < 14.0) & (pts[:, 1] > 4.0)
            pts[ramp, 2] = 0.9 - 0.8 * (pts[ramp, 0] - 12.0) / 2.0
            track, edge = step(track, pts, p)
        ends[sigmas] = edge.extent.end_x
    # the ramp's cells widen the crop class (EM fits them too), so the 2σ test still takes the
    # ramp's top metre; the labels alone take crop down to the classes' midpoint and beyond (the
    # Bayes filter holds a cell's crop belief for a frame or two)
    assert 12.0 <= ends[2.0] <= 13.0
    assert ends[0.0] >= ends[2.0] + 0.5
