"""§7.4: the start/end-of-crop state machine on a scripted sequence of grids."""
import numpy as np
import pytest

from rowpilot.nodes.edge.params import EdgeParams
from rowpilot.nodes.edge.states import (DETECT_START, EMPTY, END, FILLED, GUIDANCE, UNSEEN, Machine,
                                        advance, crop_extent, row_status)

P = EdgeParams()


def grid(crop_rows=(), crop_cols=slice(40, 75), seen_rows=slice(0, 50)):
    """labels and observed for crop in the given rows (and columns), ground elsewhere."""
    labels = np.zeros((P.gh, P.gw), np.uint8)
    for r in crop_rows:
        labels[r, crop_cols] = 1
    observed = np.zeros((P.gh, P.gw), bool)
    observed[seen_rows] = True
    return labels, observed


def test_a_row_is_empty_at_ninety_percent_ground():
    labels = np.zeros((P.gh, P.gw), np.uint8)
    labels[0, :8] = 1   # 67 of 75 ground = 89 %: not empty
    labels[1, :7] = 1   # 68 of 75 = 90.7 %: empty
    observed = np.ones((P.gh, P.gw), bool)
    observed[2, :40] = False  # 35 of 75 seen: under min_row_coverage
    s = row_status(labels, observed, P)
    assert s[:3].tolist() == [FILLED, EMPTY, UNSEEN]


def test_scripted_run_goes_detect_start_guidance_end_with_distances():
    # the vehicle approaches a field whose crop starts 6 m ahead, drives through it, and leaves it
    script = []
    for start_row in (40, 38, 36):  # crop from row start_row to the far edge
        script.append(grid(range(start_row, 50)))
    script += [grid(range(0, 50))] * 3  # in the field
    for end_row in (30, 20, 10):  # the crop ends end_row rows ahead
        script.append(grid(range(0, end_row)))
    script += [grid(())] * 4  # headland: nothing but ground
    m = Machine()
    states, starts, ends = [], [], []
    for labels, observed in script:
        ext = crop_extent(row_status(labels, observed, P), P)
        m = advance(m, ext, P)
        states.append(m.state)
        starts.append(ext.start_x)
        ends.append(ext.end_x)
    c = P.confirm_frames
    assert states[:c - 1] == [DETECT_START] * (c - 1)
    assert states[c - 1:9] == [GUIDANCE] * (10 - c)
    assert states[9:9 + c - 1] == [GUIDANCE] * (c - 1) and states[-1] == END
    assert starts[:3] == pytest.approx([P.ox + 40 * P.ch, P.ox + 38 * P.ch, P.ox + 36 * P.ch])
    assert starts[3] is None  # the crop reaches the grid's near edge
    assert ends[6:9] == pytest.approx([P.ox + 30 * P.ch, P.ox + 20 * P.ch, P.ox + 10 * P.ch])
    assert ends[3:6] == [None] * 3


def test_unseen_far_rows_are_not_an_end_of_crop():
    labels, observed = grid(range(0, 30), seen_rows=slice(0, 30))  # no depth beyond row 30
    ext = crop_extent(row_status(labels, observed, P), P)
    assert ext.start_found and ext.end_x is None


def test_a_bare_patch_inside_the_crop_is_not_an_end():
    labels, observed = grid(list(range(0, 20)) + list(range(25, 50)))
    ext = crop_extent(row_status(labels, observed, P), P)
    assert ext.end_x is None and not ext.no_crop


def test_one_frame_of_no_crop_does_not_end_guidance():
    m = Machine(GUIDANCE)
    empty = crop_extent(row_status(*grid(()), P), P)
    full = crop_extent(row_status(*grid(range(50)), P), P)
    for ext in [empty] * (P.confirm_frames - 1) + [full]:
        m = advance(m, ext, P)
    assert m == Machine(GUIDANCE, 0)


def test_end_returns_to_guidance_when_the_next_pass_starts():
    m = Machine(END)
    full = crop_extent(row_status(*grid(range(20, 50)), P), P)
    for _ in range(P.confirm_frames):
        m = advance(m, full, P)
    assert m.state == GUIDANCE
