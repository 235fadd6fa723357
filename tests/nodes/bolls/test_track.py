"""§2.4 tracking on closed-form scenes: a textured plane with white discs warped by known homographies."""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from rowpilot.evals.scenes import bolls as S
from rowpilot.nodes.bolls.geometry import camera_info_from_params, heights_m
from rowpilot.nodes.bolls.params import BollsParams
from rowpilot.nodes.bolls.track import TrackState, apply_h, associate, step, to_message

W, H = 640, 360
DT_NS = 33_333_333


@pytest.fixture(scope="module")
def field():
    return S.make_field(2400, 700, 70, seed=7)


def H_true(k):
    """Field -> frame k: drift 12 px/frame along the field, a slow turn and a slight zoom."""
    a = np.radians(0.05 * k)
    s = 1.0 + 0.001 * k
    R = np.array([[s * np.cos(a), -s * np.sin(a), 0], [s * np.sin(a), s * np.cos(a), 0], [0, 0, 1]])
    return S.translation(W / 2, H / 2) @ R @ S.translation(-(300 + 12.0 * k), -350)


def run(field, frames, params, depth_mm=None, render=None):
    info = camera_info_from_params(W, H, params, camera_height_m=1.0)
    depth = np.full((H, W), 800, np.uint16) if depth_mm is None else depth_mm
    st = TrackState.empty()
    out = []
    for k in frames:
        img = render(k) if render else S.render(field, H_true(k), W, H)
        st, res = step(st, img, depth, info, k * DT_NS, params)
        out.append((k, res))
    return st, out


def ids_of_field_bolls(field, out, tol_px=2.0):
    """field boll index -> set of track ids observed on it (observed bolls only)."""
    seen: dict[int, set[int]] = {}
    for k, res in out:
        if not res.ok:
            continue
        truth = apply_h(H_true(k), field.bolls_xy)
        for b in res.bolls:
            if not b.observed or b.missed:
                continue
            u, v = b.uv_px
            if not (12 <= u < W - 12 and 12 <= v < H - 12):  # a disc cut by the border moves its centroid
                continue
            d = np.linalg.norm(truth - np.asarray(b.uv_px), axis=1)
            i = int(np.argmin(d))
            assert d[i] < tol_px, f"frame {k}: boll {b.id} at {b.uv_px} is {d[i]:.1f} px from any true boll"
            seen.setdefault(i, set()).add(b.id)
    return seen


def test_known_warp_gives_its_homography_and_keeps_every_id(field):
    st, out = run(field, range(40), BollsParams())
    assert all(res.ok for _, res in out)
    worst = []
    for k, res in out[1:]:
        Ht = H_true(k) @ np.linalg.inv(H_true(k - 1))
        corners = np.array([[0, 0], [W, 0], [0, H], [W, H]], np.float64)
        worst.append(np.linalg.norm(apply_h(res.homography, corners) - apply_h(Ht, corners), axis=1).max())
    # ORB on the half-size frame places keypoints to about a (full-size) pixel; the corners are the
    # homography's extrapolation, bounded by the 5 px RANSAC threshold (measured: max 3.2, median 0.84)
    assert max(worst) < BollsParams().ransac_threshold_px
    assert np.median(worst) < 1.0
    seen = ids_of_field_bolls(field, out)
    assert len(seen) >= 15
    assert {i: s for i, s in seen.items() if len(s) > 1} == {}, "a boll changed id"


def test_an_occluded_boll_is_remembered_and_keeps_its_id(field):
    hidden = field.without(range(len(field.bolls_xy)))  # every boll occluded in frames 10-14
    st, out = run(field, range(25), BollsParams(),
                  render=lambda k: S.render(hidden if 10 <= k < 15 else field, H_true(k), W, H))
    at9 = {b.id for b in out[9][1].bolls}
    for k in range(10, 15):
        res = out[k][1]
        assert res.ok and res.detections == 0
        assert {b.id for b in res.bolls} <= at9 and all(not b.observed for b in res.bolls)
    # remembered positions followed the homography: the bolls still in view come back under their id
    seen = ids_of_field_bolls(field, out)
    assert {i: s for i, s in seen.items() if len(s) > 1} == {}
    back = {b.id for b in out[16][1].bolls if b.observed}
    assert len(back & at9) >= 10


def test_a_boll_unseen_for_longer_than_max_missed_is_forgotten(field):
    hidden = field.without(range(len(field.bolls_xy)))
    st, out = run(field, range(12), BollsParams(max_missed=3),
                  render=lambda k: S.render(hidden if k >= 5 else field, H_true(k), W, H))
    assert len(out[7][1].bolls) > 0 and len(out[8][1].bolls) == 0


def test_bolls_entering_the_view_get_new_ids_in_order(field):
    st, out = run(field, range(30), BollsParams())
    new = [i for _, res in out for i in res.new_ids]
    assert new == list(range(1, len(new) + 1))
    assert len(new) == len(ids_of_field_bolls(field, out))


@pytest.mark.parametrize("predict", ["motion", "homography"])
def test_bad_frames_are_reported_and_tracks_survive_them(field, predict):
    def render(k):
        img = S.render(field, H_true(k), W, H)
        if k == 10:   # motion blur
            return cv2.blur(img, (25, 1))
        if k == 13:   # the rover's jerk: the view jumps 120 px sideways for one frame
            return S.render(field, S.translation(0, 120) @ H_true(k), W, H)
        if k == 16:   # nothing to match: another field (cross-checked matches, but < 20 consistent)
            return S.render(S.make_field(1200, 800, 10, seed=99), np.eye(3), W, H)
        return img

    st, out = run(field, range(25), BollsParams(predict=predict), render=render)
    reasons = {k: res.bad_reason for k, res in out if not res.ok}
    assert reasons == {10: "blur", 13: "jerk", 16: "few_features"}
    for k in (10, 13, 16):
        assert out[k][1].bolls == out[k - 1][1].bolls, f"bad frame {k} changed the bolls"
        assert out[k][1].new_ids == ()
    assert dict(st.bad_counts) == {"blur": 1, "few_features": 1, "jerk": 1}
    seen = ids_of_field_bolls(field, out)
    assert {i: s for i, s in seen.items() if len(s) > 1} == {}, "a bad frame broke a track"
    msg = to_message(out[13][1], BollsParams())
    assert msg.frame_ok is False and msg.bad_reason == "jerk" and msg.homography is None
    assert msg.camera_motion is None
    good = to_message(out[12][1], BollsParams())
    if predict == "motion":
        R = np.array(good.camera_motion[:9]).reshape(3, 3)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and len(good.camera_motion) == 12
    else:
        assert good.camera_motion is None


def test_a_featureless_frame_is_few_features():
    flat = np.full((H, W, 3), 100, np.uint8)
    flat[:, W // 2:] = 140
    field = S.make_field(1500, 600, 20, seed=2)
    params = BollsParams(blur_ratio=0.0)
    st, out = run(field, range(6), params,
                  render=lambda k: flat if k == 3 else S.render(field, H_true(k), W, H))
    assert [res.bad_reason for _, res in out] == [None, None, None, "few_features", None, None]


def test_height_is_the_moving_average_of_its_observations(field):
    params = BollsParams(height_gate_m=0.0)  # the depth below changes 15 mm a frame
    info = camera_info_from_params(W, H, params, camera_height_m=1.0)
    st = TrackState.empty()
    per_frame = []
    for k in range(8):
        depth = np.full((H, W), 700 + 15 * k, np.uint16)
        st, res = step(st, S.render(field, H_true(k), W, H), depth, info, k * DT_NS, params)
        per_frame.append({b.id: b.uv_px for b in res.bolls if b.observed})
    boll = next(b for b in res.bolls if b.observations == 8)
    hs = [heights_m(np.array([pf[boll.id]]), [(700 + 15 * k) / 1000], info, params)[0][0]
          for k, pf in enumerate(per_frame)]
    assert boll.height_count == 8
    assert boll.height_m() == pytest.approx(np.mean(hs), abs=1e-12)
    p3 = BollsParams(height_window=3, height_gate_m=0.0)
    st = TrackState.empty()
    for k in range(8):
        st, res = step(st, S.render(field, H_true(k), W, H), np.full((H, W), 700 + 15 * k, np.uint16), info,
                       k * DT_NS, p3)
    b3 = next(b for b in res.bolls if b.id == boll.id)
    assert b3.height_m(3) == pytest.approx(np.mean(hs[-3:]), abs=1e-3)


def test_association_needs_the_inverse_check_too():
    H = np.diag([2.0, 2.0, 1.0])  # a zoom: forward within 25 px but backward 12.5 px...
    prev = np.array([[100.0, 100.0]])
    assert associate(prev, np.array([[220.0, 200.0]]), H, 25.0) == [(0, 0)]   # fwd 20, back 10
    assert associate(prev, np.array([[230.0, 200.0]]), H, 25.0) == []         # fwd 30
    Hs = np.diag([0.5, 0.5, 1.0])  # a shrink: forward distances small, backward large
    assert associate(prev, np.array([[62.0, 50.0]]), Hs, 25.0) == [(0, 0)]    # fwd 12, back 24
    assert associate(prev, np.array([[64.0, 50.0]]), Hs, 25.0) == []          # fwd 14 < 25, back 28 > 25


def test_one_detection_feeds_one_boll():
    prev = np.array([[100.0, 100.0], [104.0, 100.0]])
    assert sorted(associate(prev, np.array([[103.0, 100.0]]), np.eye(3), 25.0)) == [(1, 0)]


def test_a_boll_above_the_ground_keeps_its_id_through_an_occlusion_by_its_parallax():
    """The background moves by the homography; one boll (nearer the camera) moves 18 px/frame more.
    Hidden for 3 frames, the paper's propagation (H alone) loses it by 3 x 18 px > gate; with its
    own parallax it comes back under its id."""
    field = S.make_field(2400, 700, 0, seed=5)

    def render(k):
        img = S.render(field, H_true(k), W, H)
        if not 6 <= k < 9:
            u = 600 - (12 + 18) * k  # the field drifts 12 px/frame to the left, the boll 18 more
            cv2.circle(img, (int(u), 180), 6, (250, 250, 250), -1)
        return img

    def ids(params):
        st, out = run(field, range(14), params, render=render)
        return {b.id for _, res in out for b in res.bolls if b.observed}

    assert ids(BollsParams(predict="homography", parallax_alpha=0.0)) == {1, 2}
    assert ids(BollsParams(predict="homography", parallax_alpha=0.5)) == {1}


def test_a_boll_nearer_the_camera_keeps_its_id_through_an_occlusion_by_the_camera_motion():
    """The same scene with depths that explain it: the field at 0.8 m moves 12 px/frame, the boll at
    0.32 m moves 12 x 0.8 / 0.32 = 30 px/frame. Hidden for 3 frames, the homography loses it; its 3-D
    centre carried by the camera motion (PnP on the field's keypoints) finds it under its id, from
    its first frame on (no parallax to learn)."""
    field = S.make_field(2400, 700, 0, seed=5)

    def frame(k):
        img = S.render(field, H_true(k), W, H)
        depth = np.full((H, W), 800, np.uint16)
        if not 6 <= k < 9:
            u = 600 - 30 * k
            cv2.circle(img, (int(u), 180), 6, (250, 250, 250), -1)
            cv2.circle(depth, (int(u), 180), 8, 320 - 4, -1)   # the surface, 4 mm before the centre
        return img, depth

    def ids(params):
        info = camera_info_from_params(W, H, params, camera_height_m=1.0)
        st, seen = TrackState.empty(), set()
        for k in range(14):
            img, depth = frame(k)
            st, res = step(st, img, depth, info, k * DT_NS, replace(params, centre_offset_m=0.004))
            assert res.ok
            seen |= {b.id for b in res.bolls if b.observed}
        return seen

    assert ids(BollsParams(predict="homography")) == {1, 2}
    assert ids(BollsParams(predict="motion")) == {1}


def test_height_gate_refuses_a_detection_at_another_height(field):
    """Depth jumps by 30 cm at frame 5 (as if every blob were another boll further down): with the
    height gate no detection pairs with a stored boll, without it every id carries on."""
    params_gate = BollsParams(height_gate_m=0.05)
    info = camera_info_from_params(W, H, params_gate, camera_height_m=1.0)

    def run_gate(params):
        st, out = TrackState.empty(), []
        for k in range(7):
            depth = np.full((H, W), 800 if k < 5 else 1100, np.uint16)
            st, res = step(st, S.render(field, H_true(k), W, H), depth, info, k * DT_NS, params)
            out.append(res)
        return out

    gated, free = run_gate(params_gate), run_gate(BollsParams(height_gate_m=0.0))
    assert len(free[5].new_ids) <= 2 < len(gated[5].new_ids)
    assert all(not b.observed for b in gated[5].bolls if b.id not in gated[5].new_ids)
    assert len(gated[6].new_ids) <= 2   # the new bolls at the new height are then tracked


def test_a_boll_split_in_two_contours_is_one_boll_with_fragment_px_or_merge_m():
    """From frame 3 a dark twig cuts one boll in two halves 7 px apart (M = 5 keeps both, §4)."""
    field = S.make_field(2400, 700, 0, seed=5)

    def render(k):
        img = S.render(field, H_true(k), W, H)
        u = int(round(600 - 12 * k))
        cv2.circle(img, (u, 180), 7, (250, 250, 250), -1)
        if k >= 3:
            img[172:189, u - 1:u + 1] = (60, 70, 30)
        return img

    def ids(params):
        st, out = run(field, range(6), params, render=render)
        return {b.id for _, res in out for b in res.bolls}

    assert len(ids(BollsParams(fragment_px=0.0, merge_m=0.0))) == 2   # the paper: a new boll
    assert len(ids(BollsParams(merge_m=0.0))) == 1                    # by the pixel distance
    assert len(ids(BollsParams(fragment_px=0.0))) == 1                # by the 3-D distance (7 px at 0.8 m)


def test_after_max_consecutive_bad_frames_the_tracker_starts_again():
    field = S.make_field(2400, 700, 70, seed=7)
    flat = np.full((H, W, 3), 100, np.uint8)
    params = BollsParams(max_consecutive_bad=5, reidentify=False)   # the held bolls retired on the restart
    st, out = run(field, range(16), params, render=lambda k: flat if 3 <= k < 11 else S.render(field, H_true(k), W, H))
    flags = [(res.ok, res.bad_reason, res.reanchored) for _, res in out]
    assert flags[3:8] == [(False, "blur", False)] * 5          # five bad frames: tracks held
    assert flags[8] == (True, None, True) and out[8][1].bolls == ()  # the sixth: start again
    assert flags[9:11] == [(True, None, False)] * 2            # no keypoints: nothing to match, not bad
    assert all(ok for ok, _, _ in flags[11:])                  # texture back: tracking at once
    assert out[11][1].new_ids and out[12][1].homography is not None
    assert st.reanchors == 1
