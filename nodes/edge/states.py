"""Start- and end-of-crop detection: detect-start → guidance → end.

Kneip, Fleischmann, Berns: "Crop edge detection based on stereo vision",
Robotics and Autonomous Systems 123 (2020) 103323. §7.4, Fig. 9.

Readings:
- A grid row is empty when at least empty_ratio (90 %) of its cells are ground. "The maximum number
  of cells in this row" we take as the cells holding a height; a row where fewer than
  min_row_coverage of the cells hold one is unseen, neither empty nor not (a hole is not ground).
- Start: scanning the seen rows outward from the vehicle, the crop starts at the first non-empty row
  (after the empty rows before it, if any). Detect-start turns into guidance once a start is seen.
- End: in guidance, the crop ends after the last non-empty row when only empty rows follow it; that
  distance is reported while it lies inside the grid. The state turns to end when no seen row is
  non-empty any more, i.e. the end has passed the grid's near edge and the guidance has nothing to
  follow.
- End stays end until a start is seen again (the next pass), which turns it into guidance.
Departure (ours): a change of state needs confirm_frames consecutive frames that agree.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.nodes.edge.params import EdgeParams

DETECT_START, GUIDANCE, END = "detect_start", "guidance", "end"
UNSEEN, EMPTY, FILLED = 0, 1, 2


def row_status(labels: np.ndarray, observed: np.ndarray, p: EdgeParams) -> np.ndarray:
    """(gh,) int8: UNSEEN, EMPTY (≥ empty_ratio ground) or FILLED, per grid row."""
    n = observed.sum(axis=1)
    ground = (observed & (labels == 0)).sum(axis=1)
    seen = n >= p.min_row_coverage * p.gw
    empty = ground >= p.empty_ratio * np.maximum(n, 1)
    return np.where(~seen, UNSEEN, np.where(empty, EMPTY, FILLED)).astype(np.int8)


@dataclass(frozen=True)
class CropExtent:
    """Where the standing crop starts and ends ahead, from one frame's rows (m, vehicle x).

    start_found: a non-empty row is seen; start_x: the near edge of the first one (None when the
    crop already reaches the grid's near edge). end_x: the far edge of the last non-empty row when
    only empty rows follow it (None when crop continues out of view or nothing is seen).
    no_crop: rows are seen but none is non-empty.
    """

    start_found: bool
    start_x: float | None
    end_x: float | None
    no_crop: bool


def crop_extent(status: np.ndarray, p: EdgeParams) -> CropExtent:
    seen = np.nonzero(status != UNSEEN)[0]
    filled = np.nonzero(status == FILLED)[0]
    if seen.size == 0:
        return CropExtent(False, None, None, False)
    if filled.size == 0:
        return CropExtent(False, None, None, True)
    first, last = int(filled[0]), int(filled[-1])
    start_x = p.ox + first * p.ch if np.any(status[seen] == EMPTY) and seen[0] < first else None
    end_x = p.ox + (last + 1) * p.ch if seen[-1] > last else None
    return CropExtent(True, start_x, end_x, False)


@dataclass(frozen=True)
class Machine:
    """The state of §7.4's machine, with the count of frames agreeing on a change."""

    state: str = DETECT_START
    pending: int = 0


def advance(machine: Machine, extent: CropExtent, p: EdgeParams) -> Machine:
    """One frame of Fig. 9's machine."""
    if machine.state in (DETECT_START, END):
        want = extent.start_found
        target = GUIDANCE
    else:
        want = extent.no_crop
        target = END
    if not want:
        return Machine(machine.state, 0)
    pending = machine.pending + 1
    if pending >= p.confirm_frames:
        return Machine(target, 0)
    return Machine(machine.state, pending)
