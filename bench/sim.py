"""Render rate of the field simulator per core, at 640x480 and 1280x720, and its world streaming cost.

    python bench/sim.py [--frames N] [--repeats R] [--kind cotton|soybean|beet|harvest|all]
    python bench/sim.py --graph 60 [--graph-file graph.yaml]
    python bench/sim.py --misses [--one-texel]

`--misses`: the ray march's first hits against a dense 2 mm reference march on the same height field
(`rowpilot.sim.march.march_misses`), cotton seed 0 at its start pose, for seed 000's rig at
1280x720 and 640x480 and the forward rig seed002-headland: the fractions of the (1/4-resolution)
rays landing more than 1 cm / 10 cm below the reference's first hit, split into sub-texel grazing
(the ray's chord through the surface is under one texel) and errors; one `misses:` line per rig.
`--one-texel` (with either): the renderer's level-1 march with one-texel steps and no growth
(`Renderer.STEP_TEXELS = 1`, `STEP_GROWTH = 1`, `STEP_MIN_M = 0.002`), not the default.

`--graph S`: launch the default graph (every node, its own hub port, ptys and outputs in a temporary
folder) and for S wall seconds after the first camera frame print the camera's delivered rate
(camera/info per wall second and per sim second) and its worst gap, then the line
`graph: camera_fps=<x> worst_gap_s=<x> frames=<n> sim_rate=<x>`.

One thread (cv2.setNumThreads(1)). Render rate: frames / CPU seconds of this process (per core)
while the vehicle creeps along the row inside the cached field patch (1 cm per frame), median over
repeats; the wall-clock rate is printed beside it (lower on a shared machine). Streaming: CPU
seconds to rasterise the field patches the renderer needs per metre driven (once per metre, not per
frame). Last line: `summary: fps_640x480=<x> fps_1280x720=<x>` (the cotton field, seed 000's rig).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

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


def graph_rate(seconds: float, graph_file: Path) -> None:
    """The camera's delivered frame rate while the whole graph runs (wall clock, shared machine)."""
    from rowpilot.testing import BusProbe, launch_graph

    with tempfile.TemporaryDirectory(prefix="bench-sim-") as tmp:
        t = Path(tmp)
        sets = [f"sim_steer.link={t}/steer", f"steer.port={t}/steer", f"sim_gnss.link={t}/gnss",
                f"gnss.port={t}/gnss", f"monitor.picture={t}/view.png", f"recorder.output={t}/session.mcap"]
        args = [a for s in sets for a in ("--set", s)]
        with launch_graph(graph_file.read_text(), t, *args) as g, \
                BusProbe(g.hub, g.namespace, []) as probe:
            arrivals: list[tuple[float, int]] = []
            import threading
            lock = threading.Lock()
            sub_key = "camera/info"
            from rowpilot.keys import full_key
            import rowpilot.node as rn

            def on(sample):
                m = rn.Node._decode(sample, str(sample.key_expr), None)
                with lock:
                    arrivals.append((time.perf_counter(), int(m.stamp_ns)))
            sub = probe.session.declare_subscriber(full_key(g.namespace, sub_key), on)
            deadline = time.monotonic() + 180
            while not arrivals and time.monotonic() < deadline:
                time.sleep(0.05)
            if not arrivals:
                raise SystemExit(f"no camera frame within 180 s:\n{g.output()[-3000:]}")
            t_first = arrivals[0][0]
            end = t_first + seconds
            last_print = t_first
            while time.perf_counter() < end:
                time.sleep(0.2)
                now = time.perf_counter()
                if now - last_print >= 10:
                    with lock:
                        n = len(arrivals)
                    print(f"  {now - t_first:5.1f} s: {n} frames", flush=True)
                    last_print = now
            sub.undeclare()
            with lock:
                a = [x for x in arrivals if x[0] <= end]
            wall = np.array([x[0] for x in a])
            stamps = np.array([x[1] for x in a], np.float64) * 1e-9
            gaps = np.diff(wall) if wall.size > 1 else np.array([seconds])
            # the gap before the window ends counts too (a stall at the end)
            worst = max(float(gaps.max()), end - float(wall[-1]))
            fps = (len(a) - 1) / seconds
            sim_s = float(stamps[-1] - stamps[0]) if stamps.size > 1 else 0.0
            per_sim = (len(a) - 1) / sim_s if sim_s > 0 else float("nan")
            print(f"camera/info: {len(a)} frames in {seconds:.0f} s wall: {fps:.2f} frames/s wall, "
                  f"{per_sim:.2f} per sim second, gaps median {np.median(gaps):.3f} s, p99 "
                  f"{np.percentile(gaps, 99):.3f} s, worst {worst:.3f} s (sim ran at {sim_s / seconds:.2f}x wall)")
            print(f"graph: camera_fps={fps:.2f} worst_gap_s={worst:.2f} frames={len(a)} sim_rate={sim_s / seconds:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--kind", default="cotton", help="field kind (its rig preset is used), or all")
    ap.add_argument("--no-streaming", action="store_true")
    ap.add_argument("--graph", type=float, default=0.0, metavar="S",
                    help="instead: run the default graph and measure the camera's delivered rate for S s")
    ap.add_argument("--graph-file", type=Path, default=Path(__file__).resolve().parents[1] / "graph.yaml")
    ap.add_argument("--misses", action="store_true", help="instead: the march's first hits against a dense march")
    ap.add_argument("--one-texel", action="store_true", help="the one-texel level-1 march (not the default)")
    a = ap.parse_args()
    if a.one_texel:
        Renderer.STEP_TEXELS, Renderer.STEP_GROWTH, Renderer.STEP_MIN_M = 1.0, 1.0, 0.002
    if a.misses:
        cv2.setNumThreads(1)
        from rowpilot.sim.march import march_misses
        field = make_field("cotton", seed=0)
        for name, w, h in (("seed000", 1280, 720), ("seed000", 640, 480), ("seed002-headland", None, None)):
            rig = rig_preset(name, w, h)
            m = march_misses(Renderer(field, rig), field.start_pose())
            print(f"misses: rig={name} {rig.width}x{rig.height} rays={m['rays']} below_1cm={m['below_1cm']:.4f} "
                  f"below_10cm={m['below_10cm']:.4f} below_66cm={m['below_66cm']:.4f} "
                  f"subtexel_1cm={m['subtexel_1cm']:.4f} error_1cm={m['error_1cm']:.4f} "
                  f"error_10cm={m['error_10cm']:.4f} above_1cm={m['above_1cm']:.4f}", flush=True)
        return
    if a.graph > 0:
        graph_rate(a.graph, a.graph_file)
        return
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
