"""Messages of the bolls part: every tracked cotton boll, on key `bolls`. Owned by that part."""
from __future__ import annotations

from typing import Annotated

import msgspec

from rowpilot.messages import Message, register


class TrackedBoll(msgspec.Struct, frozen=True, kw_only=True):
    """One boll the tracker holds.

    Pixel centroid in the frame `BollsMsg.reference_stamp_ns` names (this frame, unless the frame was
    bad). Position in the vehicle frame (x forward, y left, z up, origin on the ground): measured
    when `observed`, otherwise the ray through the propagated centroid at the averaged height (None
    when the boll never had a depth). `height_above_ground_m` is the moving average of its heights
    over `height_count` observations (None until it has one).
    """

    id: int
    u_px: float
    v_px: float
    x_m: float | None
    y_m: float | None
    z_m: float | None
    height_above_ground_m: float | None
    height_count: int
    observations: int  # frames the boll was detected in
    observed: bool  # detected in the reference frame
    last_seen_ns: int


@register(keys=("bolls",))
class BollsMsg(Message, frozen=True):
    """The boll tracker's output for one colour+depth frame.

    homography: 3x3 row-major, maps the previous good frame's pixels to this frame's; None on the
    first frame and on bad frames. matches: RANSAC inliers of that homography.
    frame_ok False with bad_reason "blur" | "few_features" | "jerk": the frame changed no boll.
    """

    bolls: list[TrackedBoll]
    homography: Annotated[list[float], msgspec.Meta(min_length=9, max_length=9)] | None
    matches: int
    detections: int
    frame_ok: bool
    bad_reason: str | None = None
    reference_stamp_ns: int = 0
    new_ids: list[int] = msgspec.field(default_factory=list)
    reanchored: bool = False  # the tracker started again on this frame after too many bad frames
    reidentified: list[int] = msgspec.field(default_factory=list)  # on that restart, ids of held bolls
    # carried over it and matched again (the rest are still held, or retired)
    camera_motion: list[float] | None = None  # predict="motion": [R (9, row-major), t (3, m)] with
    # X_this = R X_previous_good + t in the camera frame; None when there is no estimate
