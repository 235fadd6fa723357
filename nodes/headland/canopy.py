"""The row end of a tall crop (cotton) from canopy height: `crop_feature: height`.

Why (the default graph's cotton field, the seed002-headland rig at 320×240): the §2.4.1 green mask
sees 9 % of a cotton canopy's pixels near the vehicle and almost none beyond ~6 m (the leaves are
dark and partly senescent), so with `crop_feature: green` the crop behind a plant gap reads as
bare ground and the gap as the row end: 13 of 57 frames along the row report an end 1-51 m before
the true one (nodes/headland/README.md, "Cotton").

What a headland is, and a gap is not (seed 003 §7.4's height grid, applied per crop row):

1. Every pixel with depth goes to its 3-D point (eqs. 1-3, vehicle frame). A point at least
   `crop_min_height_m` above the ground is canopy; one below `bare_max_height_m` is ground (bare
   soil or the headland's stubble). A hole is neither (seed 003 §7.4: "a hole is not ground").
2. The rows: the heading whose lateral profile of canopy points is sharpest (row_lines on the
   canopy points); the rows are the profile's peaks, the followed line runs between the two rows
   either side of the vehicle (the rover straddles no row: seed 000 drives between two).
3. Along each row's corridor (±`canopy_halfwidth_m`), cells of `cell_m`: FILLED (at least
   `cell_fill_frac` of the cell's points canopy: 0.5, the cell's median height, robust to the
   depth noise that grows with Z²), EMPTY (seen, not FILLED) or UNSEEN; crop is FILLED cells in
   runs of at least `crop_run_m` (a plant's canopy; single cells are noise or weeds). A row ends at
   the last crop cell when at least `before_m` of crop lies before it, no crop follows it for
   `gap_max_m` (the field kind's longest gap in a row: more than any gap's bare length; cotton seed
   0: 3.5 m between canopies), that stretch inside the depth's reach (UNSEEN allowed: the last
   plants hide the row right behind them), ground is seen (EMPTY) somewhere beyond it, and only a
   little crop follows up to the reach (seed 003 §7.4: "only empty rows follow"). A gap has
   crop again within gap_max_m: it is no end.
4. A headland ends all rows at one line across them; a gap is in one row. The headland line is the
   median of the rows' ends that agree within `agree_m`; at least `min_rows` rows and
   `rows_agree_frac` of the rows seen must agree (two of them at least, and with
   `early_rows_agree` a row that ends before the line counts: its last plants are missing; on
   the field's outer pass only three rows are in view and one short row hid every headland).
5. The end of a row is the farthest canopy point of its last crop run (the truth,
   rowpilot.sim `Field.headland_x_m`, is the far edge of the last canopies, median over the rows).
"""
from __future__ import annotations

import math

import numpy as np

from rowpilot.nodes.headland.detect import Calib, Detection, RowLines, geometry, row_lines
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.geometry import vehicle_to_camera

UNSEEN, EMPTY, FILLED = 0, 1, 2


def points(depth_mm: np.ndarray, calib: Calib, stride: int = 1):
    """The 3-D points (N, 3) vehicle frame of the pixels with depth (every stride-th), and their
    pixel coordinates v, u (N,)."""
    g = geometry(calib)
    d = depth_mm[::stride, ::stride]
    vv, uu = np.nonzero(d > 0)
    Z = d[vv, uu].astype(np.float64) * 1e-3
    q = g.t[None, :] + Z[:, None] * g.rays_v[::stride, ::stride][vv, uu].astype(np.float64)
    return q, vv * stride, uu * stride


def rows_agree(d: np.ndarray, seen_rows: int, p: HeadlandParams) -> np.ndarray | None:
    """Which of the rows' ends d (m along the rows) make the headland line (step 4), or None.

    The line: the farthest of the ends with the most others within agree_m. A row whose last
    plants are missing ends before it (bare ground follows): with early_rows_agree it supports the
    line; a row whose crop goes on past it found no end. Two ends at least must agree."""
    votes = (np.abs(d[:, None] - d[None, :]) <= p.agree_m).sum(axis=1)
    best = np.nonzero(votes == votes.max())[0]
    ref = d[best[np.argmax(d[best])]]
    agree = np.abs(d - ref) <= p.agree_m
    support = int(agree.sum()) + (int(np.sum(d < ref - p.agree_m)) if p.early_rows_agree else 0)
    if agree.sum() < 2 or support < max(p.min_rows, math.ceil(p.rows_agree_frac * seen_rows)):
        return None
    return agree


def cell_status(x: np.ndarray, tall: np.ndarray, x0: float, n_cells: int, p: HeadlandParams) -> np.ndarray:
    """(n_cells,) int8 UNSEEN / EMPTY / FILLED for the corridor points x (M,) (tall: canopy),
    cells of p.cell_m from x0."""
    i = np.floor((x - x0) / p.cell_m).astype(np.int64)
    ok = (i >= 0) & (i < n_cells)
    n = np.bincount(i[ok], minlength=n_cells)
    t = np.bincount(i[ok], weights=tall[ok].astype(np.float64), minlength=n_cells)
    seen = n >= p.cell_min_points
    filled = seen & (t >= p.cell_fill_frac * n) & (t >= 2)
    return np.where(~seen, UNSEEN, np.where(filled, FILLED, EMPTY)).astype(np.int8)


def row_end(status: np.ndarray, reach_cell: int, p: HeadlandParams) -> int | None:
    """The last FILLED cell that ends the row (see module doc, 3.), or None: a row running on (to
    the reach or past a gap) or too little of it seen."""
    nb = max(1, int(round(p.before_m / p.cell_m)))
    na = max(1, int(math.ceil(p.gap_max_m / p.cell_m)))
    run = max(1, int(math.ceil(p.crop_run_m / p.cell_m - 1e-9)))
    # crop: FILLED cells in runs of at least `run` (a plant's canopy); shorter runs are noise or weeds
    f = (status == FILLED).astype(np.int64)
    starts = np.convolve(f, np.ones(run, np.int64), mode="valid") == run   # a run of `run` starts here
    crop = np.zeros(status.size, bool)
    for k in range(run):
        crop[k:k + starts.size] |= starts
    filled = np.nonzero(crop)[0]
    if filled.size == 0:
        return None
    for j in filled[::-1]:
        j = int(j)
        if j + 1 < status.size and crop[j + 1]:
            continue                              # not the last cell of its run
        if j + na > reach_cell:
            continue                              # the stretch after it is beyond the depth's reach
        after = crop[j + 1:j + 1 + na]
        rest = status[j + 1:reach_cell + 1]
        # no crop for gap_max_m after it (right behind the last plants the row is hidden: unseen
        # is allowed), and ground seen beyond it somewhere before the reach (a row whose far part
        # is all hidden has not been seen to end)
        if np.any(after) or not np.any(rest == EMPTY):
            continue
        if np.sum(crop[j + 1:reach_cell + 1]) > p.rest_max_frac * max(1, np.sum(rest != UNSEEN)):
            continue
        before = status[max(0, j - nb + 1):j + 1]
        seen = before[before != UNSEEN]
        if seen.size == 0 or np.mean(seen == FILLED) < 0.5:
            continue
        return j
    return None


def _between_rows_offset(centres: list[float], pitch_m: float | None) -> float:
    """The followed line's offset: midway between the nearest rows either side of the vehicle's
    axis; with a row on one side only, half a row pitch from it."""
    c = np.asarray(sorted(centres))
    left, right = c[c > 0], c[c <= 0]
    if left.size and right.size:
        return float((left.min() + right.max()) / 2)
    if pitch_m is None:
        return 0.0
    if left.size:
        return float(left.min() - pitch_m / 2)
    return float(right.max() + pitch_m / 2)


def detect_canopy(bgr: np.ndarray, depth_mm: np.ndarray, calib: Calib, p: HeadlandParams) -> Detection:
    """The headland from canopy height (crop_feature "height"): bgr (H, W, 3) uint8 (not used for
    the row end), depth_mm (H, W) uint16 aligned, calib. Returns a Detection like detect()."""
    stride = max(1, calib.width // 320)
    q, vv, uu = points(depth_mm, calib, stride)
    lat = np.abs(q[:, 1]) <= p.band_m + 0.5
    q, vv, uu = q[lat], vv[lat], uu[lat]
    tall = q[:, 2] >= p.crop_min_height_m
    low = q[:, 2] < p.bare_max_height_m
    if tall.sum() < 200:
        return Detection(False, reason=f"no canopy in view ({int(tall.sum())} points above "
                                       f"{p.crop_min_height_m} m)", rows_seen=bool(tall.sum() > 20))
    # row_lines on the canopy points: a mask image of them
    H, W = depth_mm.shape
    mask = np.zeros((H, W), np.uint8)
    mask[vv[tall], uu[tall]] = 255
    if stride > 1:
        mask = np.repeat(np.repeat(mask[::stride, ::stride], stride, 0), stride, 1)[:H, :W]
    rows = row_lines(mask, depth_mm, calib, p)
    if rows is None or not rows.centres_m:
        return Detection(False, reason="no crop rows in the canopy", rows_seen=True)
    tan = math.tan(rows.heading_rad)
    x, yp = q[:, 0], q[:, 1] - q[:, 0] * tan
    keep = (x > 0) & (x <= p.canopy_reach_m)
    if not keep.any():
        return Detection(False, reason="no points ahead", rows_seen=True, rows=rows)
    # cells from the nearest point to canopy_reach_m; the depth's reach is the last cell that the
    # band still fills with points (a cell's worth in each of 4 rows), farther ones are unseen
    x0 = float(np.min(x[keep]))
    n_cells = max(1, int(math.ceil((p.canopy_reach_m - x0) / p.cell_m)))
    i_all = np.floor((x[keep & (tall | low)] - x0) / p.cell_m).astype(np.int64)
    per_cell = np.bincount(i_all[(i_all >= 0) & (i_all < n_cells)], minlength=n_cells)
    filled_band = np.nonzero(per_cell >= 4 * p.cell_min_points)[0]
    reach_cell = int(filled_band[-1]) if filled_band.size else 0
    # rows: the profile's peaks within the band, those closer than a canopy's width merged
    cs = sorted(c for c in rows.centres_m if abs(c) <= p.band_m)
    merged: list[float] = []
    for c in cs:
        if merged and c - merged[-1] < 2 * p.canopy_halfwidth_m:
            merged[-1] = (merged[-1] + c) / 2
        else:
            merged.append(c)
    pitch = float(np.median(np.diff(merged))) if len(merged) > 1 else None
    offset = _between_rows_offset(merged, pitch)
    rows = RowLines(rows.heading_rad, offset, len(merged), tuple(merged))
    ends, seen_rows = [], 0
    for c in merged:
        cor = keep & (np.abs(yp - c) <= p.canopy_halfwidth_m) & (tall | low)
        if cor.sum() < p.row_min_points:
            continue
        seen_rows += 1
        st = cell_status(x[cor], tall[cor], x0, n_cells, p)
        j = row_end(st, reach_cell, p)
        if j is None:
            continue
        last = cor & tall & (x >= x0 + j * p.cell_m) & (x < x0 + (j + 1) * p.cell_m)
        xe = float(np.max(x[last])) if last.any() else x0 + (j + 1) * p.cell_m
        ze = float(np.median(q[last, 2])) if last.any() else 0.0
        ends.append((xe, c + xe * tan, ze))
    if len(ends) < p.min_rows:
        return Detection(False, reason=f"{len(ends)} of {seen_rows} rows end in view (need {p.min_rows})",
                         rows_seen=True, rows=rows)
    E = np.asarray(ends)
    d = E[:, 0] + E[:, 1] * tan
    agree = rows_agree(d, seen_rows, p)
    if agree is None:
        return Detection(False, reason=f"too few of {seen_rows} rows end together (ends "
                                       f"{', '.join(f'{v:.2f}' for v in np.sort(d))} m; need {p.min_rows} "
                                       f"and {p.rows_agree_frac:.0%})", rows_seen=True, rows=rows)
    dist = float(np.median(d[agree]))
    z = float(np.median(E[agree, 2]))
    p_vehicle = np.array([dist - offset * tan, offset, z])
    p_camera = vehicle_to_camera(p_vehicle[None, :], calib.T)[0]
    beyond = (x > dist) & (x < dist + p.gap_max_m)
    if beyond.any():
        bbox_px = (float(uu[beyond].min()), float(vv[beyond].min()), float(uu[beyond].max()),
                   float(vv[beyond].max()))
    else:
        bbox_px = (0.0, 0.0, float(W - 1), float(H - 1))
    conf = float(agree.sum() / max(seen_rows, 1))
    return Detection(True, confidence=conf, distance_m=dist, p_vehicle=p_vehicle, p_camera=p_camera,
                     ends_vehicle=E[agree], bbox_px=bbox_px, rows=rows, rows_seen=True)
