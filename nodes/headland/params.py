"""Parameters of the headland node, one frozen dataclass (README's table is generated from it).

Ren, Zhang, Li, Chen, Li, Ma: "Computer vision-based steering path visualization of headlands in
soybean fields", Front. Plant Sci. 16 (2025) 1673567 (seed 002): §2.3.3 3-D position, §2.4 crop
row centre lines, §2.5 arc turn path. The end-of-crop confirmation is seed 003 §7.4's machine
(Kneip et al. 2020), reused from nodes/edge/states.py. Values the papers do not print are "ours".
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from rowpilot.errors import ConfigError


@dataclass(frozen=True)
class HeadlandParams:
    detector: Literal["geometric", "onnx"] = "geometric"  # the paper's is a trained YOLO-PFL (§2.3.2): "onnx" runs one

    # --- §2.4.1 green mask: the paper gives eqs. (4)-(5) but no numbers; ours, OpenCV HSV (H 0-180)
    h_min: int = 30  # H_min, eq. (4); ours
    h_max: int = 90  # H_max, eq. (5); ours
    s_min: int = 60  # S_min; ours
    s_max: int = 255  # S_max
    v_min: int = 30  # V_min; ours
    v_max: int = 255  # V_max
    open_kernel_px: int = 3  # erosion then dilation, eq. (6); the paper cycles (6-i, 6-i)/(i, i), ours one pass
    rows_method: Literal["profile", "contours"] = "profile"  # the rows' heading and offset: profile (ours, row_lines) or contours (§2.4.2-2.4.3 as printed: per-contour fitLine)
    contour_min_area_px: int = 150  # §2.4.1 "a minimum area threshold" for contours; the paper gives none, ours
    roi_height_px: int = 40  # §2.4.2: ROI strips the image's width, 40 px high
    roi_step_px: int = 60  # §2.4.2: ... every 60 px
    overlap_min_px: int = 20  # §2.4.2 "overlaps that were too small were removed"; the paper gives none, ours
    in_ridge_spacing_m: float = 0.225  # §2.2: rows 0.225 m either side of the ridge centre; the followed row is the one within half of it

    # --- the geometric detector: rows ending, scan line by scan line (seed 003 §7.2 step idea; ours)
    strips: int = 8  # image column strips over the rows, each finds its own row end; ours
    band_m: float = 1.8  # lateral half-width of the ground looked at, vehicle frame; ours (5 ridges of 1.1 m)
    crop_on: float = 0.12  # green fraction of a scan line counted as crop rows; ours
    crop_off: float = 0.03  # ... and as bare headland; ours (weeds: seed 002 has straw and weeds)
    before_m: float = 0.8  # ground length before the row end that must be crop; ours
    before_min_m: float = 0.1  # ... or as little as this where the view's lower edge cuts it (headlands 1.3-2 m ahead); ours
    after_m: float = 1.0  # ... and the least bare ground after it (all of the rest of the view must be bare); ours
    after_rule: Literal["mean", "every"] = "mean"  # mean: the after window is the rest of the view, on average bare; every: each after_m stretch of it bare (fewer wrong far ends, more misses on hard); ours
    min_strips: int = 3  # strips that must agree for a detection; ours
    agree_m: float = 0.5  # their row ends within this of the median; ours
    depth_window_px: int = 2  # scan lines below the row end whose depths give its range (eq. 1-3); ours
    end_percentile: float = 90.0  # percentile (along x) of the end pixels' 3-D points taken as the row end: taller plants in front hide the last ones, ours (sim: 50 -> -7 %, 90 -> -4 %)
    end_method: Literal["rows", "bands"] = "rows"  # rows: each row's farthest 3-D point (row_ends) within rows_max_m; bands: the bands' end_percentile only; ours
    rows_max_m: float = 12.0  # the rows' own ends up to this vehicle-x distance, the bands' beyond; ours (sim seed 0: rows are better to 10 m)
    row_halfwidth_m: float = 0.09  # a row's pixels: within this of its lateral position (rows 0.225 m apart, §2.2; canopies <= 0.22 m wide); ours
    end_gap_m: float = 0.12  # a row ends at the first stretch this long without its pixels; ours
    end_gap_lines: float = 5.0  # ... and at least this many scan lines' worth of ground at the row end; ours
    row_min_points: int = 10  # pixels a row needs near the end to count; ours
    # --- crop_feature "height" (canopy.py): tall crops (cotton) from canopy height; ours, after seed 003 §7.4's height grid
    crop_feature: Literal["green", "height"] = "green"  # green: the §2.4.1 colour mask (as printed); height: canopy height from depth, per-row cells (canopy.py, ours: the cotton graph)
    crop_min_height_m: float = 0.45  # height: a point this high above the ground is canopy (cotton 0.6-1.2 m; stubble 0.15 m); ours
    bare_max_height_m: float = 0.25  # height: ... below this it is ground or stubble (a hole is neither, seed 003 §7.4); ours
    cell_m: float = 0.25  # height: cell length along a row; ours
    cell_min_points: int = 5  # height: points a cell needs to be seen; ours
    cell_fill_frac: float = 0.5  # height: share of canopy points that makes a cell crop (FILLED): 0.5, the median height (depth noise grows with Z²); ours
    crop_run_m: float = 0.5  # height: crop is FILLED cells in runs at least this long (a cotton canopy is 0.45-0.75 m along the row; shorter: noise, weeds); ours
    canopy_halfwidth_m: float = 0.2  # height: a row's corridor, either side of its centre (cotton canopies 0.45-0.75 m wide); ours
    canopy_reach_m: float = 13.0  # height: farthest vehicle x used (the sim's depth ends at 15 m; ±0.3 m height noise at 12 m, 320 px); ours
    gap_max_m: float = 3.5  # height: no crop for this long after a row's end: longer than the field's longest gap in a row (cotton seed 0: 4.1 m stem to stem, 3.5 m between canopies); ours
    rest_max_frac: float = 0.1  # height: share of crop cells allowed beyond that, to the depth's reach (noise); ours
    min_rows: int = 3  # height: rows that must end together; ours
    rows_agree_frac: float = 0.6  # height: ... and this share of the rows seen (a headland ends every row, a gap one); ours
    early_rows_agree: bool = True  # height: a row that ends before the others (its last plants missing, bare ground after it) counts as agreeing with them; ours (the outer pass sees three rows, one short one hid the headland)
    confirm_m: float = 1.0  # with state: a row end confirms the previous frame's only within this in the field frame (ours; 0: any distance, as before)
    confirm_frames: int = 2  # seed 003 §7.4 machine (nodes/edge): frames agreeing before a change; ours

    # --- §2.5 turn path
    path_rows: Literal["camera", "state"] = "state"  # the rows the turn is planned on: camera, this node's own row lines (§2.4, as printed); state, the fuser's followed line when `state` carries one (GNSS heading and the main camera's rows over many frames: the camera's are ±2° frame to frame, ±0.5 m of landing 15 m on); ours
    r_min_m: float = 5.0  # R_min, eq. (21); the paper gives none: rowpilot.sim's rover turns 4.20 m at 35°, plus slew margin, ours
    turn: Literal["auto", "left", "right", "alternate-left", "alternate-right"] = "auto"  # auto: the side of X_W, eqs. (22)-(24); alternate-*: that side while the fuser's line is driven along its direction, the other after a turn (a field driven pass by pass; needs `state`)
    row_spacing_m: float = 1.1  # lateral step to the next row: the ridge spacing of §2.2 (1.100 m base)
    entry_m: float = 3.0  # straight into the next row after the turn; ours
    lead_m: float = 3.0  # bulb turn: straight past the row end before swinging out (and back, before re-entering); ours
    join_min_m: float = 1.0  # shortest cubic-spline join from the vehicle onto the arc (eq. 26); ours
    commit_m: float = 4.0  # closer than this the path is no longer re-planned but held (rows seen too short for their heading); ours
    path_step_m: float = 0.1  # spacing of the published path points; ours
    project_step_m: float = 0.05  # spacing of the points projected into the image (§2.5.2); ours
    publish_path: bool = True  # the pilot follows the path (issue 9)

    # --- onnx detector (a YOLOv8-style export: (1, 4 + classes, N) rows cx, cy, w, h, scores)
    model_path: str = ""  # a user-supplied .onnx file; nothing is downloaded
    input_size_px: int = 640  # §3.1.1: 640 × 640 input
    class_id: int = 0  # "headland", the only class of §2.3.1
    score_min: float = 0.25  # ours (the Ultralytics default)
    nms_iou: float = 0.45  # ours (the Ultralytics default 0.7 keeps more; one class, one target)

    def __post_init__(self):
        def bad(name: str, problem: str):
            raise ConfigError("HeadlandParams", None, name, problem)

        if self.detector not in ("geometric", "onnx"):
            bad("detector", f"expected 'geometric' or 'onnx', found {self.detector!r}")
        if self.detector == "onnx" and not self.model_path:
            bad("model_path", "detector 'onnx' needs model_path (a .onnx file), found ''")
        if self.rows_method not in ("profile", "contours"):
            bad("rows_method", f"expected 'profile' or 'contours', found {self.rows_method!r}")
        if self.after_rule not in ("every", "mean"):
            bad("after_rule", f"expected 'every' or 'mean', found {self.after_rule!r}")
        if self.crop_feature not in ("green", "height"):
            bad("crop_feature", f"expected 'green' or 'height', found {self.crop_feature!r}")
        if not (0.0 <= self.bare_max_height_m <= self.crop_min_height_m):
            bad("bare_max_height_m", f"expected 0 <= bare_max_height_m <= crop_min_height_m, found "
                                     f"{self.bare_max_height_m}, {self.crop_min_height_m}")
        if not (0.0 < self.rows_agree_frac <= 1.0):
            bad("rows_agree_frac", f"expected in (0, 1], found {self.rows_agree_frac}")
        if self.path_rows not in ("camera", "state"):
            bad("path_rows", f"expected 'camera' or 'state', found {self.path_rows!r}")
        if self.end_method not in ("rows", "bands"):
            bad("end_method", f"expected 'rows' or 'bands', found {self.end_method!r}")
        if self.turn not in ("auto", "left", "right", "alternate-left", "alternate-right"):
            bad("turn", f"expected 'auto', 'left', 'right', 'alternate-left' or 'alternate-right', found {self.turn!r}")
        if not (0 <= self.h_min <= self.h_max <= 180):
            bad("h_min", f"expected 0 <= h_min <= h_max <= 180, found {self.h_min}, {self.h_max}")
        if not (0.0 <= self.crop_off < self.crop_on <= 1.0):
            bad("crop_off", f"expected 0 <= crop_off < crop_on <= 1, found {self.crop_off}, {self.crop_on}")
        if not (self.r_min_m > 0 and math.isfinite(self.r_min_m)):
            bad("r_min_m", f"expected a positive radius, found {self.r_min_m}")
        for name in ("strips", "min_strips", "depth_window_px", "confirm_frames", "min_rows", "cell_min_points"):
            if getattr(self, name) < 1:
                bad(name, f"expected >= 1, found {getattr(self, name)}")
        if self.min_strips > self.strips:
            bad("min_strips", f"expected <= strips = {self.strips}, found {self.min_strips}")
        for name in ("row_spacing_m", "path_step_m", "project_step_m", "before_m", "after_m", "band_m",
                     "cell_m", "gap_max_m", "canopy_reach_m", "canopy_halfwidth_m"):
            if not getattr(self, name) > 0:
                bad(name, f"expected > 0, found {getattr(self, name)}")


def parameter_table() -> str:
    """The README's parameter table, from the dataclass and the comments in this file."""
    from rowpilot.params import param_table

    return param_table(HeadlandParams, columns=("parameter", "default", "meaning, source"), spaces="trim")


if __name__ == "__main__":
    print(parameter_table())
