"""The scoring of `rowpilot eval bolls`, and the pipeline's heights on simulated cotton."""
from __future__ import annotations

import numpy as np
import pytest

from rowpilot.evals import bolls as E
from rowpilot.nodes.bolls.detect import Detections


class T:  # the fields of rowpilot.messages.sim.TruthBoll that the scoring reads
    def __init__(self, u, v, depth_m, diameter_m=0.04):
        self.u_px, self.v_px, self.depth_m, self.diameter_m = u, v, depth_m, diameter_m


def dets(*uv):
    n = len(uv)
    return Detections(np.asarray(uv, float).reshape(-1, 2), np.full(n, 20), np.zeros((n, 4), np.int64),
                      tuple(np.ones((1, 1), bool) for _ in range(n)), np.zeros((4, 4), np.uint8))


def test_truth_matching_is_nearest_first_one_to_one_within_the_projected_disc():
    # diameter 0.04 m at 1 m with fx 576 px: radius 11.5 px
    truth = [T(100, 100, 1.0), T(110, 100, 1.0), T(300, 300, 1.0)]
    pairs = E._truth_to_detections(truth, dets((108, 100), (101, 100), (330, 300)), 576.0)
    assert sorted(pairs) == [(0, 1), (1, 0)]   # (300, 300) is 30 px from its detection: unmatched


def test_depth_gate_refuses_a_detection_of_another_boll_at_the_same_pixel():
    truth = [T(100, 100, 1.0), T(102, 100, 1.4)]
    refused = []
    pairs = E._truth_to_detections(truth, dets((101, 100)), 576.0, np.array([1.38]), refused)
    assert pairs == [(1, 0)] and [tuple(map(int, r)) for r in refused] == [(0, 0)]


def test_injected_bad_frames_only_when_hard():
    assert [E.injected_bad_frame(k, "default") for k in range(40)] == [None] * 40
    hard = [E.injected_bad_frame(k, "hard") for k in range(40)]
    assert [k for k, b in enumerate(hard) if b == "blur"] == [7, 22, 37]
    assert [k for k, b in enumerate(hard) if b == "jerk"] == [13, 33]


def test_params_overrides_are_checked():
    from rowpilot.errors import ConfigError

    assert E.params_with(["M=15", "height_method=eq7"]).M == 15
    with pytest.raises(ConfigError, match=r"--param colour=1: expected NAME=VALUE"):
        E.params_with(["colour=1"])


def test_heights_of_simulated_bolls_match_the_truth_frame_by_frame():
    """Three frames of the seed 000 plot at 1.04 km/h: every boll the tracker sees, against the
    simulator's centre height. Measured 11 mm median, 1 of 278 beyond 5 cm (sim of 14 Dec)."""
    from rowpilot.nodes.bolls.detect import detect
    from rowpilot.nodes.bolls.geometry import boll_depth_m, heights_m
    from rowpilot.sim.camera import rig_preset
    from rowpilot.sim.render import Pose, render
    from rowpilot.sim.truth import visible_bolls

    field = E.paper_field(0)
    rig = rig_preset("seed000")
    info = rig.info()
    xs = E.pass_poses(1.04, E.FPS, field)
    p = E.BollsParams()
    errs = []
    for k in (45, 50, 55):
        pose = Pose(xs[k], 0.0, 0.0)
        rgb, depth = render(field, pose, rig, seed=k)
        truth = visible_bolls(field, pose, rig)
        det = detect(rgb, p, "bgr8")
        z, ok = boll_depth_m(depth, det, p.depth_percentile)
        h, _ = heights_m(det.centroid_px, np.where(ok, z, 1.0), info, p)
        for ti, dj in E._truth_to_detections(truth, det, rig.fx, np.where(ok, z, np.nan)):
            if ok[dj]:
                errs.append(h[dj] - truth[ti].height_above_ground_m)
    errs = np.abs(errs)
    assert len(errs) >= 5
    assert np.median(errs) < 0.02   # seed 000 §3.2: 11-17 mm RMSE standing


def test_clear_mot_keeps_last_frames_correspondence_while_it_passes_the_gate():
    """A boll split into two contours: the nearer one changes, the kept pair does not (no switch)."""
    truth = [T(100, 100, 1.0)]
    d = dets((104, 100), (100, 101))
    assert E._truth_to_detections(truth, d, 576.0) == [(0, 1)]                 # nearest first
    assert E._truth_to_detections(truth, d, 576.0, keep={0: 0}) == [(0, 0)]    # CLEAR-MOT step 1
    far = dets((130, 100), (100, 101))                                           # kept one out of the disc
    assert E._truth_to_detections(truth, far, 576.0, keep={0: 0}) == [(0, 1)]


def test_a_detection_matches_a_boll_only_inside_its_projected_disc():
    # diameter 0.04 m at 1 m, fx 576 px: radius 11.5 px
    truth = [T(100, 100, 1.0)]
    assert E._truth_to_detections(truth, dets((111, 100)), 576.0) == [(0, 0)]
    assert E._truth_to_detections(truth, dets((113, 100)), 576.0) == []


def test_detectable_needs_M_pixels_over_the_threshold_inside_the_disc():
    from rowpilot.nodes.bolls.params import BollsParams

    import cv2

    img = np.full((60, 120, 3), 90, np.uint8)
    cv2.circle(img, (30, 30), 3, (250, 250, 250), -1)     # 29 saturated pixels
    cv2.circle(img, (90, 30), 8, (230, 230, 230), -1)     # lint in shade: under 240
    truth = [T(30, 30, 1.0), T(90, 30, 1.0)]
    truth[0].id, truth[1].id = 1, 2
    flags = np.zeros(2, bool)
    E._mark_detectable(truth, img, 576.0, BollsParams(M=5), {1: 0, 2: 1}, flags)
    assert flags.tolist() == [True, False]
    flags[:] = False
    E._mark_detectable(truth, img, 576.0, BollsParams(M=40), {1: 0, 2: 1}, flags)
    assert flags.tolist() == [False, False]
