"""Host stereo speed: StereoSGBM (the stereo node's defaults) on the simulator's stereo pair.

    python bench/stereo.py [--repeats N]

Prints ms per frame (median over repeats, one OpenCV thread, i.e. per core) at 640x480 and 1280x720
and, last, `summary: sgbm_ms_640x480=<x> sgbm_ms_1280x720=<x>`.
"""
from __future__ import annotations

import argparse
import statistics
import time

import cv2

from rowpilot.nodes.stereo.params import StereoParams
from rowpilot.nodes.stereo.sgbm import depth_mm, matcher, rectification
from rowpilot.sim import make_field, render_pair, rig_preset


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (1 = per core)")
    a = ap.parse_args()
    cv2.setNumThreads(a.threads)
    field = make_field("soybean", seed=0)
    results = {}
    for w, h in ((640, 480), (1280, 720)):
        rig = rig_preset("seed002", w, h)
        left, right, _ = render_pair(field, field.start_pose(), rig, seed=0)
        rect = rectification(rig.info(0), rig.right().info(0))  # full rectification, as on a real camera
        sgbm = matcher(StereoParams())
        depth_mm(left, right, rect, sgbm)  # warm-up
        times = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            depth_mm(left, right, rect, sgbm)
            times.append((time.perf_counter() - t0) * 1e3)
        results[(w, h)] = statistics.median(times)
        print(f"{w}x{h}: median {results[(w, h)]:.1f} ms  (min {min(times):.1f}, max {max(times):.1f}, "
              f"{a.repeats} runs, {a.threads} thread)")
    print(f"summary: sgbm_ms_640x480={results[(640, 480)]:.1f} sgbm_ms_1280x720={results[(1280, 720)]:.1f}")


if __name__ == "__main__":
    main()
