"""Messages of the edge part (see docs/ARCHITECTURE.md). Owned by that part."""
from __future__ import annotations

import msgspec

from rowpilot.messages import Fraction, Message, NonNegative, Offset, register


@register(keys=("edge",))
class EdgeMsg(Message, frozen=True):
    """The crop edge ahead, on key `edge` (nodes/edge, seed 003).

    The edge is the line y = lateral_offset_m + tan(heading_rad)·x in the vehicle frame (x forward,
    y left, origin on the ground under the rear axle): lateral_offset_m is where it passes the vehicle,
    heading_rad its direction relative to the vehicle's x axis (counter-clockwise positive).
    quality: "ok" (fitted this frame), "low" (fitted, but its confidence is below the node's
    min_confidence: do not steer on it), "held" (no fit this frame: the last smoothed line), or
    "none" (no line; `reason` says why, and the line fields are None).
    state: "detect_start" | "guidance" | "end" (§7.4).
    """

    state: str
    quality: str
    reason: str = ""
    lateral_offset_m: Offset | None = None
    heading_rad: float | None = None
    lateral_offset_std_m: NonNegative | None = None  # 1σ of lateral_offset_m (the line's covariance)
    heading_std_rad: NonNegative | None = None  # 1σ of heading_rad
    crop_height_m: float | None = None  # EM crop class mean, vehicle frame z
    ground_height_m: float | None = None  # EM ground class mean
    confidence: Fraction = 0.0  # eq. (11)
    confidence_model_compliance: float = 0.0  # eq. (12)
    confidence_correlation: float = 0.0  # eq. (13)
    confidence_valid: float = 0.0  # eq. (14)
    crop_start_x_m: float | None = None  # where the crop starts ahead, when seen
    crop_end_x_m: float | None = None  # where the crop ends ahead, when seen
    # crop-edge candidates for overlays, vehicle frame: one per valid scan line
    candidates_x_m: list[float] = msgspec.field(default_factory=list)
    candidates_y_m: list[float] = msgspec.field(default_factory=list)
    candidates_inlier: list[bool] = msgspec.field(default_factory=list)  # passed the gate, eq. (10)
    filled_cells: int = 0  # holes filled from the cells' buffers this frame (§5)
    holes: int = 0  # cells with no height at all this frame
