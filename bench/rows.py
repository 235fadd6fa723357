"""ms per frame of each rows method at the seeds' sizes, and the node's frames/s on 720p input.

Sizes: depth-window on the seed 000 depth map (960×540, ZED at 81.9°, cotton); Pattern Hough /
RANSAC 5000 on the seed 004 beet rig (feature map from colour, 1280×720 rendered, the Kinect-size
BoniRob rig is seed 004's "tiny sugar beet" case at 512×424); centreline at seed 002's 1280×720.
Frames come from the simulator (rowpilot.sim). Medians over repeats; the machine may be shared.
Last line: `summary: depth_window_ms=<x> pattern_hough_ms=<x> pattern_ransac_5000_ms=<x> centreline_ms=<x>`.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rowpilot.nodes.rows.detect import detect
from rowpilot.nodes.rows.geometry import Camera
from rowpilot.nodes.rows.params import RowsParams
from rowpilot.sim import make_field, render, rig_preset, truth


def frame(kind: str, rig_name: str, w: int, h: int):
    field = make_field(kind, seed=1)
    rig = rig_preset(rig_name, w, h)
    x, y, yaw = field.start_pose()
    pose = (x + 5.0, y, yaw)
    rgb, depth = render(field, pose, rig, seed=1)
    return Camera.from_info(rig.info(0)), rgb, depth, truth(field, pose, rig, 0).row_spacing_m


def time_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1000 * float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    out = {}
    cam, rgb, depth, sp = frame("cotton", "seed000", 960, 540)
    p = RowsParams(method="depth-window")
    out["depth_window_ms"] = time_ms(lambda: detect(cam, p, depth_mm=depth), args.repeats)
    print(f"depth-window 960x540 cotton: {out['depth_window_ms']:.1f} ms")

    for label, (w, h) in (("1280x720", (1280, 720)),):
        cam, rgb, depth, sp = frame("beet", "seed004", w, h)
        for algo, key in (("pattern-hough", "pattern_hough_ms"), ("ransac", "pattern_ransac_5000_ms"),
                          ("line-hough", None), ("dual-line-hough", None)):
            p = RowsParams(method="pattern", pattern_algorithm=algo, expected_spacing_m=sp)
            ms = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
            print(f"pattern {algo} {label} beet: {ms:.1f} ms")
            if key:
                out[key] = ms
        p = RowsParams(method="pattern", expected_spacing_m=sp, theta_range_deg=45.0)
        ms = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
        print(f"pattern pattern-hough theta ±45° (ours) {label} beet: {ms:.1f} ms")

    cam, rgb, depth, sp = frame("soybean", "seed002", 1280, 720)
    p = RowsParams(method="centreline")
    out["centreline_ms"] = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
    print(f"centreline 1280x720 soybean: {out['centreline_ms']:.1f} ms")
    print("node at 720p (method time only, pattern-hough): "
          f"{1000 / out['pattern_hough_ms']:.1f} frames/s")
    print("summary: " + " ".join(f"{k}={out[k]:.1f}" for k in
                                 ("depth_window_ms", "pattern_hough_ms", "pattern_ransac_5000_ms", "centreline_ms")))


if __name__ == "__main__":
    main()
