"""Parameters of the stereo node (OpenCV StereoSGBM, Hirschmüller 2008).

method "fast" (the default; ours) keeps SGBM and its cost parameters but searches only the
disparities the mount can see (from T_vehicle_camera, the ground and `crop_height_m`) and matches
every `row_step`-th row (epipolar lines are rows, so the disparity keeps its full-resolution
precision); bench/stereo.py measures both against the simulator's truth. method "sgbm" is the full
search over `num_disparities` at every row.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rowpilot.params import param


@dataclass(frozen=True)
class StereoParams:
    num_disparities: int = param(128, gt=0)  # disparity search range, px, multiple of 16; 128 px at f=800 px, B=7.5 cm reaches 0.47 m
    min_disparity: int = param(0, ge=0)
    block_size: int = param(5, ge=1)  # matched block, px (odd); OpenCV's recommended 3..11 for SGBM
    p1_scale: int = 8  # P1 = p1_scale · channels · block_size², OpenCV's documented choice
    p2_scale: int = 32  # P2 = p2_scale · channels · block_size²
    uniqueness_ratio: int = 10  # %, OpenCV's 5..15
    speckle_window_size: int = 100  # px; 0 disables speckle filtering
    speckle_range: int = 2  # disparity units (×16 internally)
    disp12_max_diff: int = 1  # left-right consistency, px
    mode: Literal["sgbm", "sgbm_3way", "hh"] = "sgbm_3way"  # 3-way is the fastest full SGBM on a CPU
    max_depth_m: float = param(20.0, gt=0)  # deeper returns are holes (0)
    rectify: bool = True  # False: the pair is already rectified (e.g. the simulator's ideal pair)
    method: Literal["fast", "sgbm"] = "fast"  # fast: range-limited, row-decimated SGBM (ours); sgbm: full search, every row
    crop_height_m: float = param(1.2, ge=0)  # fast: tallest canopy above the ground, sets the nearest depth searched; ours: the simulator's cotton plants, up to 1.2 m (sim/field.py)
    row_step: int = param(2, ge=1)  # fast: match every row_step-th row (area-averaged), rows filled back by nearest
    threads: int = param(1, ge=1)  # OpenCV threads; 2 where two cores are free
