"""One entry point over the three methods, as the node, `rowpilot eval rows` and the bench call it."""
from __future__ import annotations

import time

import numpy as np

from rowpilot.geometry import Camera
from rowpilot.nodes.rows.centreline import detect_centreline
from rowpilot.nodes.rows.depth_window import detect_depth_window
from rowpilot.nodes.rows.geometry import RowsResult
from rowpilot.nodes.rows.params import RowsParams
from rowpilot.nodes.rows.pattern import detect_pattern


def detect(camera: Camera, params: RowsParams, bgr: np.ndarray | None = None,
           depth_mm: np.ndarray | None = None) -> tuple[RowsResult, float]:
    """Run `params.method` on one frame. Returns the result and the seconds it took."""
    t0 = time.perf_counter()
    if params.method == "depth-window":
        r = detect_depth_window(depth_mm, camera, params)
    elif params.method == "centreline":
        r = detect_centreline(bgr, camera, params)
    else:
        r = detect_pattern(camera, params, bgr=bgr, depth_mm=depth_mm)
    return r, time.perf_counter() - t0
