"""Bad frames: which frames the tracker must not learn from, and why.

Seed 000 §2.4 names the rover's "jerk" and "bad rectified image frames"; detecting them is ours:
"blur" (sharpness below blur_ratio of its running reference), "few_features" (too few
keypoints, matches or inliers), "jerk" (inlier ratio below 20 %, a scale change, or image motion
far from the motion the last good pair predicts). A bad frame changes no boll: the stored
centroids stay in the last good frame's pixels, and the next frame is matched against that last
good frame, so tracks survive a bad frame. After max_consecutive_bad bad frames in a row the
tracker starts again from the next bad one (reanchored): the bolls held are retired, its
detections are new bolls.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from rowpilot.nodes.bolls.motion import Features, apply_h
from rowpilot.nodes.bolls.params import BollsParams

if TYPE_CHECKING:
    from rowpilot.nodes.bolls.track import TrackState


BAD_REASONS = ("blur", "few_features", "jerk")


def check_frame(feat: Features, state: TrackState, H: np.ndarray | None, matches: int, inliers: int,
                stamp_ns: int, image_size: tuple[int, int], params: BollsParams) -> str | None:
    """Why this frame is bad ("blur", "few_features", "jerk"), or None for a good frame."""
    if state.sharpness_ref is not None and feat.sharpness < params.blur_ratio * state.sharpness_ref:
        return "blur"
    if state.ref is None:
        return None
    if H is None or matches < params.min_matches or inliers < params.min_matches:
        return "few_features"
    if inliers < params.min_inlier_ratio * matches:
        return "jerk"
    det = float(np.linalg.det(H[:2, :2] / H[2, 2]))
    if det <= 0 or abs(math.sqrt(det) - 1.0) > params.max_scale_change:
        return "jerk"
    if state.velocity_px_s is not None:
        w, h = image_size
        c = np.array([[w / 2.0, h / 2.0]])
        motion = apply_h(H, c)[0] - c[0]
        dt = (stamp_ns - state.ref_stamp_ns) * 1e-9
        expected = np.asarray(state.velocity_px_s) * dt
        if float(np.hypot(*(motion - expected))) > params.jerk_px:
            return "jerk"
    return None


def check_frame_motion(feat: Features, state: TrackState, motion: tuple[np.ndarray, np.ndarray] | None,
                       stamp_ns: int, params: BollsParams) -> str | None:
    """check_frame for predict="motion": the same blur test; "few_features" when the camera motion
    has no estimate (under min_matches PnP inliers); "jerk" when it turns by more than jerk_deg or
    moves more than jerk_m away from the motion its running velocity predicts (ours)."""
    if state.sharpness_ref is not None and feat.sharpness < params.blur_ratio * state.sharpness_ref:
        return "blur"
    if state.ref is None:
        return None
    if motion is None:
        return "few_features"
    R, t = motion
    if math.degrees(float(np.linalg.norm(cv2.Rodrigues(R)[0]))) > params.jerk_deg:
        return "jerk"
    if state.motion_rate_m_s is not None and state.ref_stamp_ns is not None:
        expected = np.asarray(state.motion_rate_m_s) * (stamp_ns - state.ref_stamp_ns) * 1e-9
        if float(np.linalg.norm(t - expected)) > params.jerk_m:
            return "jerk"
    return None
