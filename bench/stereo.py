"""Host stereo speed and accuracy: the stereo node's methods on the simulator's stereo pair.

    taskset -c 0 python bench/stereo.py [--repeats N] [--threads 1] [--kind soybean] [--seed 0]

Per method ("fast", the node's default: range-limited disparities and every other row; "sgbm": the
full search on every row) and resolution: ms per pair (median over repeats; rectification, matching
and depth conversion, one OpenCV thread, i.e. per core; the methods alternate within each repeat so
that a shared machine's load falls on both alike) and the depth error against the simulator's true
depth (|Z - Z_true| / Z_true, median and 90th percentile over pixels where both have depth, % of
range), with the share of true-depth pixels that got a depth. Prints the load average before and
after. Last line:
`summary: fast_ms_640x480=.. fast_err_pct_median=.. sgbm_ms_640x480=.. sgbm_err_pct_median=.. sgbm_ms_1280x720=..`
(errors at 640x480).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import cv2
import numpy as np

from rowpilot.nodes.stereo.params import StereoParams
from rowpilot.nodes.stereo.sgbm import depth_mm, matcher, rectification
from rowpilot.sim import make_field, render_pair, rig_preset

METHODS = ("fast", "sgbm")


def depth_error_pct(depth: np.ndarray, truth_mm: np.ndarray) -> tuple[float, float, float]:
    """(median, p90 of |Z - Z_true| / Z_true in %, share of true-depth pixels with a depth)."""
    both = (depth > 0) & (truth_mm > 0)
    rel = np.abs(depth[both].astype(np.float64) - truth_mm[both]) / truth_mm[both] * 100
    return float(np.median(rel)), float(np.percentile(rel, 90)), float(both.sum() / max(1, (truth_mm > 0).sum()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (1 = per core)")
    ap.add_argument("--kind", default="soybean")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    cv2.setNumThreads(a.threads)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"cpus allowed: {sorted(os.sched_getaffinity(0))}")
    field = make_field(a.kind, seed=a.seed)
    ms, err = {}, {}
    for w, h in ((640, 480), (1280, 720)):
        rig = rig_preset("seed002", w, h)
        left, right, truth = render_pair(field, field.start_pose(), rig, seed=a.seed)
        rect = rectification(rig.info(0), rig.right().info(0))  # full rectification, as on a real camera
        truth_rect = cv2.remap(truth, *rect.map_left, cv2.INTER_NEAREST)  # the truth where the depth is
        matchers = {m: matcher(dataclasses.replace(StereoParams(), method=m), rect) for m in METHODS}
        times = {m: [] for m in METHODS}
        for m, sm in matchers.items():
            depth, _ = depth_mm(left, right, rect, sm)  # warm-up, and the depth scored
            err[(m, w, h)] = depth_error_pct(depth, truth_rect)
        for _ in range(a.repeats):
            for m, sm in matchers.items():
                t0 = time.perf_counter()
                depth_mm(left, right, rect, sm)
                times[m].append((time.perf_counter() - t0) * 1e3)
        for m, sm in matchers.items():
            ms[(m, w, h)] = statistics.median(times[m])
            e_med, e_p90, cover = err[(m, w, h)]
            print(f"{m:5s} {w}x{h}: median {ms[(m, w, h)]:6.1f} ms (min {min(times[m]):.1f}, max {max(times[m]):.1f}, "
                  f"{a.repeats} runs, {a.threads} thread; disparities {sm.min_disparity}..{sm.min_disparity + sm.num_disparities - 1}, "
                  f"every {sm.row_step}. row)  depth error median {e_med:.2f} % p90 {e_p90:.2f} %, "
                  f"{cover * 100:.0f} % of true pixels")
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"summary: fast_ms_640x480={ms[('fast', 640, 480)]:.1f} fast_err_pct_median={err[('fast', 640, 480)][0]:.2f} "
          f"sgbm_ms_640x480={ms[('sgbm', 640, 480)]:.1f} sgbm_err_pct_median={err[('sgbm', 640, 480)][0]:.2f} "
          f"sgbm_ms_1280x720={ms[('sgbm', 1280, 720)]:.1f}")


if __name__ == "__main__":
    main()
