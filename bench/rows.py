"""ms per frame of each rows method at the seeds' sizes, and the node's frames/s on 720p input.

Sizes: depth-window on the seed 000 depth map (960×540, ZED at 81.9°, cotton); Pattern Hough /
RANSAC 5000 on the seed 004 beet rig (feature map from colour, 1280×720 rendered, the Kinect-size
BoniRob rig is seed 004's "tiny sugar beet" case at 512×424); centreline at seed 002's 1280×720.
Frames come from the simulator (rowpilot.sim). Medians over repeats; the machine may be shared.
Pattern Hough is timed with its default search (branch and bound) and, in the same run, with the
exhaustive search it replaced (the baseline: the same maximum, pattern.py).
Wall-clock medians; each line also gives the median process CPU time of the same calls.
Last line: `summary: depth_window_ms=<x> pattern_hough_ms=<x> pattern_ransac_5000_ms=<x> centreline_ms=<x>`.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rowpilot.evals.common import ROWS_AUTO
from rowpilot.nodes.rows.detect import detect
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.params import RowsParams
from rowpilot.nodes.rows.pattern import feature_map_colour, pattern_hough, pattern_hough_exhaustive, segment_colour
from rowpilot.sim import make_field, render, rig_preset, truth


def frame(kind: str, rig_name: str, w: int, h: int, difficulty: str = "default"):
    field = make_field(kind, seed=1, difficulty=difficulty)
    rig = rig_preset(rig_name, w, h)
    x, y, yaw = field.start_pose()
    pose = (x + 5.0, y, yaw)
    rgb, depth = render(field, pose, rig, seed=1)
    return Camera.from_info(rig.info(0)), rgb, depth, truth(field, pose, rig, 0).row_spacing_m


CPU_MS = {}  # the same calls' median process CPU time: less inflated than wall time on a shared machine


def time_ms(fn, repeats: int) -> float:
    """Median wall ms over `repeats` calls (after one warm-up); the CPU median goes to CPU_MS[last]."""
    fn()  # warm-up
    ts, cs = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    CPU_MS["last"] = 1000 * float(np.median(cs))
    return 1000 * float(np.median(ts))


def cpu() -> str:
    return f" (CPU {CPU_MS['last']:.1f} ms)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    out = {}
    cam, rgb, depth, sp = frame("cotton", "seed000", 960, 540)
    p = RowsParams(method="depth-window")
    out["depth_window_ms"] = time_ms(lambda: detect(cam, p, depth_mm=depth), args.repeats)
    print(f"depth-window 960x540 cotton: {out['depth_window_ms']:.1f} ms" + cpu())

    for label, (w, h) in (("1280x720", (1280, 720)),):
        cam, rgb, depth, sp = frame("beet", "seed004", w, h)
        for algo, key in (("pattern-hough", "pattern_hough_ms"), ("ransac", "pattern_ransac_5000_ms"),
                          ("line-hough", None), ("dual-line-hough", None)):
            p = RowsParams(method="pattern", pattern_algorithm=algo, expected_spacing_m=sp)
            ms = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
            print(f"pattern {algo} {label} beet: {ms:.1f} ms" + cpu())
            if key:
                out[key] = ms
        # the baseline in the same run: the exhaustive search over every (θ, s) (what pattern_hough did
        # before the branch and bound; same feature map, same maximum)
        p = RowsParams(method="pattern", expected_spacing_m=sp, hough_search="exhaustive")
        ms = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
        print(f"pattern pattern-hough exhaustive search (baseline) {label} beet: {ms:.1f} ms" + cpu())
        p = RowsParams(method="pattern", expected_spacing_m=sp)
        fm = feature_map_colour(rgb, cam, p)
        stats = {}
        pattern_hough(fm, p, stats)
        t_fm = time_ms(lambda: feature_map_colour(rgb, cam, p), args.repeats)
        c_fm = cpu()
        t_bb = time_ms(lambda: pattern_hough(fm, p), args.repeats)
        c_bb = cpu()
        t_ex = time_ms(lambda: pattern_hough_exhaustive(fm, p), args.repeats)
        print(f"  of which: feature map {t_fm:.1f} ms{c_fm} ({len(fm.weight)} cells); search: branch and bound "
              f"{t_bb:.1f} ms{c_bb} ({stats['exact_folds']} of {stats['block_pairs']} (θ block, s) pairs folded "
              f"exactly), exhaustive {t_ex:.1f} ms{cpu()}")
        p = RowsParams(method="pattern", expected_spacing_m=sp, theta_range_deg=45.0)
        ms = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
        print(f"pattern pattern-hough theta ±45° (ours) {label} beet: {ms:.1f} ms" + cpu())
        # `rowpilot eval rows`'s beet preset (ours: smoothed TGI, noise threshold, excess score), on
        # this frame and on a hard-difficulty one (weeds, colour noise ×2)
        p = RowsParams(**dict(ROWS_AUTO["beet"][0], expected_spacing_m=sp))
        for diff in ("default", "hard"):
            cam_d, rgb_d, _, _ = (cam, rgb, None, sp) if diff == "default" else frame("beet", "seed004", w, h, diff)
            ms = time_ms(lambda: detect(cam_d, p, bgr=rgb_d), args.repeats)
            c_det = cpu()
            t_seg = time_ms(lambda: segment_colour(rgb_d, p), args.repeats)
            fm = feature_map_colour(rgb_d, cam_d, p)
            print(f"pattern pattern-hough beet preset (ours) {label} beet {diff}: {ms:.1f} ms{c_det}"
                  f" (of which segmentation {t_seg:.1f} ms{cpu()}; {len(fm.weight)} cells)")
            out[f"beet_preset_{diff}_ms"] = ms

    cam, rgb, depth, sp = frame("soybean", "seed002", 1280, 720)
    p = RowsParams(method="centreline")
    out["centreline_ms"] = time_ms(lambda: detect(cam, p, bgr=rgb), args.repeats)
    print(f"centreline 1280x720 soybean: {out['centreline_ms']:.1f} ms" + cpu())
    print("node at 720p (method time only, pattern-hough): "
          f"{1000 / out['pattern_hough_ms']:.1f} frames/s")
    print("summary: " + " ".join(f"{k}={out[k]:.1f}" for k in
                                 ("depth_window_ms", "pattern_hough_ms", "pattern_ransac_5000_ms", "centreline_ms")))


if __name__ == "__main__":
    main()
