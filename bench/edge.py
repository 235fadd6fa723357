"""Frames per second of the whole crop-edge node pipeline on 640x512 depth, on one core.

Per frame: depth + calibration → point cloud (§3) → elevation grid, buffers, EM, Bayes filter,
candidates, Huber line, EWMA, confidence, states (track.step) → EdgeMsg → JSON bytes: everything the
node does between receiving a frame and publishing. The process is pinned to one CPU and its BLAS /
OpenCV threads to one. The paper runs at 40 Hz with GPU stereo matching (§3); the target is 40 Hz.

Frames: the simulator's harvest field (rowpilot.sim, seed-003 rig) when it renders, else the
closed-form step scene of rowpilot.evals.scenes.edge; rendered before the clock starts.
Prints one line per repeat with two rates: frames per wall-clock second, and frames per second of
this process's own CPU time (what one idle core would do; on a machine shared with other work the
wall-clock rate is lower by the share of the core others take). The last line is
`summary: hz_640x512=<median over the repeats of the CPU-time rate>`, after a line with the
wall-clock median.

    python bench/edge.py [--frames 100] [--repeats 5]
"""
from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from rowpilot.evals.scenes import edge as synthetic  # noqa: E402
from rowpilot.messages import encode  # noqa: E402
from rowpilot.geometry import cloud_from_depth  # noqa: E402
from rowpilot.nodes.edge.params import EdgeParams  # noqa: E402
from rowpilot.nodes.edge.track import EdgeTrack, step  # noqa: E402

W, H = 640, 512


def frames_sim(n: int):
    try:
        from rowpilot.evals.edge import render_run
        frames, info = render_run(field_crop="wheat", seed=0, n_frames=n, start_x_m=20.0)
    except Exception as e:  # the simulator is another part; fall back to the closed-form scene
        print(f"simulator frames unavailable ({type(e).__name__}: {e}); using the synthetic scene")
        return None
    return "sim harvest (wheat, seed 0)", [d for d, _ in frames], info


def frames_synthetic(n: int):
    info = synthetic.camera_info(W, H)
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        scene = synthetic.StepScene(b=4.0 + 0.3 * np.sin(k / 15), m=np.tan(np.radians(2 * np.cos(k / 20))),
                                    crop_m=0.9, ground_m=0.1)
        out.append(synthetic.render_depth(scene, info, max_range_m=30.0, noise_m=0.05, rng=rng))
    return "synthetic step scene", out, info


def run_once(frames, info, p: EdgeParams) -> tuple[float, float, float, float]:
    """(wall-clock Hz, CPU-time Hz, ms in cloud_from_depth, ms in step + message) over the frames."""
    track = EdgeTrack.empty(p)
    t_cloud = t_step = 0.0
    c0 = time.process_time()
    t0 = time.perf_counter()
    for k, depth in enumerate(frames):
        a = time.perf_counter()
        cloud = cloud_from_depth(depth, info, p.pixel_stride)
        b = time.perf_counter()
        track, edge = step(track, cloud, p)
        encode(edge.to_message(stamp_ns=k))
        t_cloud += b - a
        t_step += time.perf_counter() - b
    dt = time.perf_counter() - t0
    cpu = time.process_time() - c0
    n = len(frames)
    return n / dt, n / cpu, 1e3 * t_cloud / n, 1e3 * t_step / n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
    except (AttributeError, OSError):
        cpu = None
    try:
        import cv2
        cv2.setNumThreads(1)
    except ImportError:
        pass
    src = frames_sim(args.frames) or frames_synthetic(args.frames)
    name, frames, info = src
    p = EdgeParams()
    points = np.mean([np.count_nonzero(f) for f in frames])
    print(f"frames: {name}, {len(frames)} of {info.width}x{info.height}, {points:.0f} returns each; "
          f"pinned to cpu {cpu}")
    run_once(frames[:5], info, p)  # warm caches (rays, step models)
    wall, cpu = [], []
    for r in range(args.repeats):
        hz, hz_cpu, ms_cloud, ms_step = run_once(frames, info, p)
        wall.append(hz)
        cpu.append(hz_cpu)
        print(f"repeat {r}: {hz:.1f} Hz wall clock, {hz_cpu:.1f} Hz of CPU time  (wall: cloud "
              f"{ms_cloud:.2f} ms, grid..message {ms_step:.2f} ms per frame)")
    print(f"wall clock: median {statistics.median(wall):.1f} Hz, best {max(wall):.1f} Hz "
          f"(os.getloadavg {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
    print(f"summary: hz_640x512={statistics.median(cpu):.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
