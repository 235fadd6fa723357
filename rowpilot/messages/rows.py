"""Messages of the rows part (see docs/ARCHITECTURE.md). Owned by that part."""
from __future__ import annotations

import msgspec

from rowpilot.messages import Count, Fraction, Message, Offset, Positive, register


class RowLine(msgspec.Struct, frozen=True, kw_only=True):
    """One detected crop row: the ground line y = offset_m + tan(heading_rad)·x in the vehicle frame,
    and its overlay in the image it was found in."""

    offset_m: Offset  # where the row crosses the vehicle's y axis (x = 0), + = left
    heading_rad: float  # row direction relative to the vehicle's +x, + = counter-clockwise
    polyline_px: list[list[float]] = msgspec.field(default_factory=list)  # [[u, v], ...] image pixels


@register(keys=("rows",))
class RowsMsg(Message, frozen=True):
    """The rows node's estimate for one camera frame, on key `rows` (stamp_ns = the frame's)."""

    method: str  # "depth-window" | "pattern" | "centreline" (+ variant, e.g. "pattern/pattern-hough")
    quality: str  # "good" | "moderate" | "none"
    confidence: Fraction
    nearest_row_offset_m: Offset | None = None  # lateral offset of the row nearest the vehicle origin
    centre_offset_m: Offset | None = None  # the line to follow: midway between the rows either side
    centre_heading_rad: float | None = None
    heading_rad: float | None = None  # of the rows relative to the vehicle, + = left
    row_spacing_m: Positive | None = None
    # where ahead (vehicle x) the rows were seen: the median ground x of their overlays. The offsets
    # above are extrapolated from there to x = 0 along the heading, so their error grows with this
    # lever arm times the heading's error; the line is best known here.
    seen_x_m: Offset | None = None
    rows: list[RowLine] = msgspec.field(default_factory=list)
    image_width_px: Count = 0
    image_height_px: Count = 0
    elapsed_ms: float = 0.0  # time the method took on this frame
    reason: str = ""  # why quality is "none" (or what limited it)
