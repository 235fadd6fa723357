"""The default graph's cotton field (rowpilot.sim cotton seed 0, the front camera: seed002-headland
rig at 320×240): plant gaps mid-row are no row ends, the row end is found, and row ends confirm
only where they stay put in the field frame."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rowpilot.nodes.headland.canopy import EMPTY, FILLED, UNSEEN, row_end, rows_agree
from rowpilot.nodes.headland.detect import Calib, Detection, HeadlandTrack, detect, track_step
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.sim import make_field, render, rig_preset, truth

# the default graph's headland node on cotton (nodes/headland/README.md, "Cotton")
COTTON = HeadlandParams(row_spacing_m=1.828, crop_feature="height")


@pytest.fixture(scope="module")
def cotton():
    field = make_field("cotton", 0)
    rig = rig_preset("seed002-headland", 320, 240)
    return field, rig, Calib.from_info(rig.info(0))


def on_pass(field, X):
    """The rover between the two middle rows (the default graph's pass), along the rows."""
    return X, float(field.row_shift_m(X)), float(math.atan(field.row_slope(X)))


def stem_gaps(field, y0, lo, hi, min_m=0.9):
    P = np.asarray(field.plants_xyz_m)
    xs = np.sort(P[np.abs(P[:, 1] - y0 - field.row_shift_m(P[:, 0])) < 0.2, 0])
    g = np.diff(xs)
    return [(float(xs[i]), float(g[i])) for i in np.nonzero((g > min_m) & (xs[:-1] > lo) & (xs[:-1] < hi))[0]]


# rover x in the field: plant gaps of 0.9-1.8 m in the rows beside the pass 1.5-8 m ahead
GAP_FRAMES = [28.5, 31.0, 31.5, 37.0, 39.0]


def gap_frame(field, rig, X):
    gaps = [g for y0 in (-1.371, -0.457, 0.457, 1.371) for g in stem_gaps(field, y0, X + 1.5, X + 8)]
    assert gaps, "the scene must have a plant gap in view"
    assert field.headland_x_m - X > 20          # the true row end is far out of the depth's reach
    return render(field, on_pass(field, X), rig, seed=3)


@pytest.mark.parametrize("X", GAP_FRAMES)
def test_plant_gaps_mid_row_are_no_row_end(cotton, X):
    field, rig, calib = cotton
    bgr, depth = gap_frame(field, rig, X)
    det = detect(bgr, depth, calib, COTTON)
    assert not det.detected, f"a row end {det.distance_m:.2f} m ahead, {field.headland_x_m - X:.1f} m before it"
    assert det.rows_seen and det.reason


def test_the_green_mask_takes_those_gaps_for_row_ends(cotton):
    """crop_feature green (§2.4.1, the faithful variant, still selectable) sees little of the dark
    canopy beyond a gap: on these frames it reports row ends 4-11 m ahead, 20-30 m before the end
    (what the default graph's headland node did before crop_feature height)."""
    field, rig, calib = cotton
    green = HeadlandParams(row_spacing_m=1.828)
    false = [X for X in GAP_FRAMES if detect(*gap_frame(field, rig, X), calib, green).detected]
    assert len(false) >= 2, false


@pytest.mark.parametrize("X", [55.0, 57.0])
def test_the_row_end_is_found_within_25_cm_with_the_rows(cotton, X):
    field, rig, calib = cotton
    pose = on_pass(field, X)
    bgr, depth = render(field, pose, rig, seed=3)
    t = truth(field, pose, rig)
    det = detect(bgr, depth, calib, COTTON)
    assert det.detected, det.reason
    # the truth: Field.headland_x_m, the rows' far canopy edge (median over the rows)
    assert det.distance_m == pytest.approx(t.headland_distance_m, abs=0.25)
    assert det.distance_m <= t.headland_distance_m + 0.05   # the canopy's far rim is hidden: short, never long
    assert len(det.ends_vehicle) >= 3                        # three of the four rows in view end there
    # the followed line runs between the rows: offset ~0 (the rows at ±0.457 m), heading ~0
    assert abs(det.rows.offset_m) < 0.08
    assert abs(math.degrees(det.rows.heading_rad - t.nearest_row_heading_rad)) < 1.0
    assert det.p_vehicle[1] == pytest.approx(det.rows.offset_m)


def cells(s: str) -> np.ndarray:
    return np.array([{".": UNSEEN, "-": EMPTY, "#": FILLED}[c] for c in s], np.int8)


def end_of(s: str, p: HeadlandParams) -> int | None:
    """row_end of a strip of cells that the depth reaches to its last cell."""
    return row_end(cells(s), len(s) - 1, p)


def test_row_end_needs_gap_max_m_without_crop_after_it():
    p = HeadlandParams(crop_feature="height", cell_m=0.25, gap_max_m=1.0, before_m=0.5)
    # crop, a 0.75 m gap, crop again, then 2 m of ground: the end is the last crop cell, not the gap
    assert end_of("######---####--------", p) == 12
    # a 0.75 m gap with the crop running on to the reach: the cell before the gap is no end
    assert end_of("######---####", p) is None
    # the row runs on to the reach: no end
    assert end_of("########---#########", p) is None
    # right behind the last plants the row is hidden: unseen is fine, ground seen beyond it
    assert end_of("########....----", p) == 7
    # ... but all of it unseen is no evidence of an end
    assert end_of("########........", p) is None
    # the bare stretch must fit inside the depth's reach
    assert end_of("########---", p) is None


def test_a_row_whose_last_plants_are_missing_does_not_hide_the_headland():
    """The field's outer pass sees three rows; one ends 1.4 m early (its last plants missing, bare
    ground after it): the two that agree make the line, as long as early_rows_agree is on. A row
    that ends 1.4 m later contradicts it, and one end alone is never a headland."""
    p = HeadlandParams(crop_feature="height")
    agree = rows_agree(np.array([10.0, 10.2, 8.6]), 3, p)
    assert agree is not None and agree.tolist() == [True, True, False]
    assert rows_agree(np.array([10.0, 10.2, 8.6]), 3, HeadlandParams(crop_feature="height", early_rows_agree=False)) is None
    assert rows_agree(np.array([10.0, 10.2, 11.6]), 3, p) is None
    assert rows_agree(np.array([10.0, 8.0, 6.0]), 3, p) is None


def test_row_ends_confirm_only_where_they_stay_in_the_field_frame():
    p = HeadlandParams(confirm_frames=2, confirm_m=1.0)
    tr = HeadlandTrack.empty()
    d = Detection(True, distance_m=5.0, rows_seen=True)
    # ends that jump 3 m in the field frame between frames (gaps, noise) never confirm
    for x in (10.0, 13.0, 10.0, 14.0):
        tr, ok = track_step(tr, d, p, np.array([x, 0.0]))
        assert not ok
    # one that stays put (the rover drives, the headland does not) confirms on its second frame
    tr, ok = track_step(tr, d, p, np.array([14.3, 0.1]))
    assert ok and tr.hits == 2
    # without a pose, as before: any two frames in a row
    tr2, ok1 = track_step(HeadlandTrack.empty(), d, p)
    tr2, ok2 = track_step(tr2, d, p)
    assert (ok1, ok2) == (False, True)
