"""Parameters of the stereo node (OpenCV StereoSGBM, Hirschmüller 2008)."""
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
