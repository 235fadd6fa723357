"""Render rate of the field simulator per core, at 640x480 and 1280x720.

    python bench/sim.py [--frames N] [--repeats R] [--kind cotton]

One thread (cv2.setNumThreads(1)); the vehicle drives along the row at 1 m/s and 10 frames/s, so the
patch cache is refreshed as it would be in a run (its cost is included). Rate = frames / CPU seconds
of this process (per core), median over repeats; wall-clock rate printed beside it (on a shared
machine the wall rate is lower). Last line: `summary: fps_640x480=<x> fps_1280x720=<x>`.
"""
from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from rowpilot.sim import Renderer, make_field, rig_preset


def run(kind: str, width: int, height: int, frames: int, repeats: int) -> tuple[float, float]:
    field = make_field(kind, seed=0)
    rig = rig_preset(kind, width, height)
    r = Renderer(field, rig)
    x0, y0, yaw = field.start_pose()
    rgb = np.empty((height, width, 3), np.uint8)
    depth = np.empty((height, width), np.uint16)
    r.render((x0, y0, yaw), 0, rgb, depth)   # first patch outside the timing
    cpu, wall = [], []
    k = 0
    for _ in range(repeats):
        t0, w0 = time.process_time(), time.perf_counter()
        for _ in range(frames):
            k += 1
            x = x0 + 0.1 * k
            r.render((x, y0 + float(field.row_shift_m(x) - field.row_shift_m(x0)), yaw), k, rgb, depth)
        cpu.append(frames / (time.process_time() - t0))
        wall.append(frames / (time.perf_counter() - w0))
    return statistics.median(cpu), statistics.median(wall)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--kind", default="cotton", help="field kind (its rig preset is used)")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    out = {}
    for kind in ([a.kind] if a.kind != "all" else ["cotton", "soybean", "beet", "harvest"]):
        for w, h in ((640, 480), (1280, 720)):
            fps, wall = run(kind, w, h, a.frames, a.repeats)
            print(f"{kind:8s} {w}x{h}: {fps:6.1f} frames/s per core (CPU time), {wall:6.1f} frames/s wall")
            if kind == (a.kind if a.kind != "all" else "cotton"):
                out[(w, h)] = fps
    print(f"summary: fps_640x480={out[(640, 480)]:.1f} fps_1280x720={out[(1280, 720)]:.1f}")


if __name__ == "__main__":
    main()
