"""Render rate of the field simulator per core, at 640x480 and 1280x720, and its world streaming cost.

    python bench/sim.py [--frames N] [--repeats R] [--kind cotton|soybean|beet|harvest|all]

One thread (cv2.setNumThreads(1)). Render rate: frames / CPU seconds of this process (per core)
while the vehicle creeps along the row inside the cached field patch (1 cm per frame), median over
repeats; the wall-clock rate is printed beside it (lower on a shared machine). Streaming: CPU
seconds to rasterise the field patches the renderer needs per metre driven (once per metre, not per
frame). Last line: `summary: fps_640x480=<x> fps_1280x720=<x>` (the cotton field, seed 000's rig).
"""
from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from rowpilot.sim import Renderer, make_field, rig_preset


def render_rate(kind: str, width: int, height: int, frames: int, repeats: int) -> tuple[float, float]:
    field = make_field(kind, seed=0)
    rig = rig_preset(kind, width, height)
    r = Renderer(field, rig)
    x0, y0, yaw = field.start_pose()
    rgb = np.empty((height, width, 3), np.uint8)
    depth = np.empty((height, width), np.uint16)
    r.render((x0, y0, yaw), 0, rgb, depth)          # patches built outside the timing
    patches = [b.patch for b in r.bands]
    cpu, wall = [], []
    k = 0
    for _ in range(repeats):
        t0, w0 = time.process_time(), time.perf_counter()
        for _ in range(frames):
            k += 1
            r.render((x0 + 0.01 * (k % 50), y0, yaw), k, rgb, depth)
        cpu.append(frames / (time.process_time() - t0))
        wall.append(frames / (time.perf_counter() - w0))
    if [b.patch for b in r.bands] != patches:
        print(f"  (note: {kind} {width}x{height} rasterised a patch during the timing)")
    return statistics.median(cpu), statistics.median(wall)


def streaming_cost(kind: str, width: int, height: int, metres: float = 12.0) -> float:
    """CPU seconds of patch rasterising per metre driven along the rows."""
    field = make_field(kind, seed=0)
    r = Renderer(field, rig_preset(kind, width, height))
    x0, y0, yaw = field.start_pose()
    r.ensure_patch((x0, y0, yaw))
    spent = 0.0
    for b in r.bands:
        r.ensure_patch((x0, y0, yaw), b)
    steps = int(metres / 0.05)
    for i in range(1, steps + 1):
        pose = (x0 + 0.05 * i, y0, yaw)
        t = time.process_time()
        for b in r.bands:
            r.ensure_patch(pose, b)
        spent += time.process_time() - t
    return spent / metres


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--kind", default="cotton", help="field kind (its rig preset is used), or all")
    ap.add_argument("--no-streaming", action="store_true")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    kinds = ["cotton", "soybean", "beet", "harvest"] if a.kind == "all" else [a.kind]
    out = {}
    for kind in kinds:
        for w, h in ((640, 480), (1280, 720)):
            fps, wall = render_rate(kind, w, h, a.frames, a.repeats)
            print(f"{kind:8s} {w}x{h}: {fps:6.1f} frames/s per core (CPU time), {wall:6.1f} frames/s wall")
            if kind == kinds[0]:
                out[(w, h)] = fps
        if not a.no_streaming:
            s = streaming_cost(kind, 1280, 720)
            print(f"{kind:8s} streaming: {s:5.2f} CPU s per metre driven (field patches, 1280x720 rig)")
    print(f"summary: fps_640x480={out[(640, 480)]:.1f} fps_1280x720={out[(1280, 720)]:.1f}")


if __name__ == "__main__":
    main()
