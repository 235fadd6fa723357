"""Frames per second of the whole boll-tracker pipeline (nodes/bolls/track.step: detection, ORB,
matching, RANSAC homography, association, depth and height) on 1280x720 colour + depth frames,
on one core (cv2.setNumThreads(1)).

Frames: the simulator's cotton pass (rowpilot.sim) when it is importable, else the closed-form
textured field of rowpilot.evals.scenes.bolls. They are rendered before the clock starts.
Prints one line per variant (wall-clock and CPU-time rates of each repeat), then
`summary: fps_720p=<median CPU-time rate of the default variant>`: on a shared machine the CPU time of
this single-threaded process is what one free core would take.

    python bench/bolls.py [--frames 60] [--repeats 5]
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import cv2
import numpy as np

from rowpilot.evals.scenes import bolls as synthetic
from rowpilot.nodes.bolls.geometry import camera_info_from_params
from rowpilot.nodes.bolls.params import BollsParams, paper_params
from rowpilot.nodes.bolls.motion import make_orb
from rowpilot.nodes.bolls.track import TrackState, step

W, H = 1280, 720


def frames_sim(n: int):
    """(source, [(rgb, depth_mm, stamp_ns)], info) from the simulator's cotton pass, or None."""
    try:
        from rowpilot.evals.bolls import render_pass
    except ImportError:
        return None
    try:
        frames, info = render_pass(speed_kmh=1.04, seed=0, n_frames=n)
    except Exception as e:  # the simulator is another part; fall back to the closed-form scene
        print(f"simulator frames unavailable ({type(e).__name__}: {e}); using the synthetic field")
        return None
    return "sim cotton pass 1.04 km/h", frames, info


def frames_synthetic(n: int):
    p = BollsParams()
    field = synthetic.make_field(4000, 1400, 120, seed=0)
    info = camera_info_from_params(W, H, p, camera_height_m=1.9)
    depth = np.full((H, W), 1200, np.uint16)
    out = []
    for k in range(n):
        Hk = synthetic.translation(-(200 + 8.0 * k), -300)
        out.append((synthetic.render(field, Hk, W, H), depth, k * 33_333_333))
    return "synthetic textured field", out, info


def run_once(frames, info, params) -> tuple[float, float]:
    """(frames/s by the wall clock, frames/s by this process's CPU time). On a shared machine the
    second is the rate one free core would give; with one OpenCV thread the two agree when idle."""
    orb = make_orb(params)
    st = TrackState.empty()
    t0, c0 = time.perf_counter(), time.process_time()
    for rgb, depth, stamp in frames:
        st, _ = step(st, rgb, depth, info, stamp, params, "bgr8", orb)
    return len(frames) / (time.perf_counter() - t0), len(frames) / (time.process_time() - c0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--synthetic", action="store_true", help="use the closed-form field even if the sim exists")
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    got = None if a.synthetic else frames_sim(a.frames)
    source, frames, info = got if got else frames_synthetic(a.frames)
    load = os.getloadavg()[0]
    print(f"frames: {len(frames)} x {W}x{H} from {source}; one core; load average {load:.2f} on "
          f"{os.cpu_count()} cores (shared machine: medians of {a.repeats} repeats)")
    variants = [("default (orb_scale=0.5)", BollsParams()), ("default, orb_scale=1.0", BollsParams(orb_scale=1.0)),
                ("paper tracker (--paper)", paper_params())]
    med = {}
    for name, params in variants:
        runs = [run_once(frames, info, params) for _ in range(a.repeats)]
        wall = statistics.median(r[0] for r in runs)
        cpu = statistics.median(r[1] for r in runs)
        med[name] = cpu
        print(f"{name:<24} wall fps per repeat: {' '.join(f'{r[0]:.1f}' for r in runs)} (median {wall:.1f}); "
              f"CPU-time fps: {' '.join(f'{r[1]:.1f}' for r in runs)} (median {cpu:.1f})")
    print(f"summary: fps_720p={med[variants[0][0]]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
