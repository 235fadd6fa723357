"""Guidance benchmark: fuser updates per second, and camera frame -> steering bytes through a real graph.

    python bench/guidance.py [--repeats 5] [--seconds 20]

1. fuser_hz: the fuser's step functions in-process on a simulated straight run at 3 km/h (GNSS
   epochs with position, course and speed, and vision lines, 10 Hz each); updates per second of
   CPU, median over the repeats.
2. frame_to_steer_ms: a real graph (`rowpilot launch`): files camera (closed-form harvest depth
   frames, evals/scenes/edge.py, written to PNG) -> edge node -> fuser -> pilot -> steer driver
   on a pty. The real F9P log (../shared/data/nmea/nmea_navsat_driver) is published on gnss/fix at
   its own 2 Hz, restamped. A frame's stamp travels: EdgeMsg.stamp_ns = frame stamp; the state
   published after that vision update carries it; the pilot stamps its command with its state's
   stamp. Latency = arrival on the pty of the first PGN 254 bytes written after the first command
   stamped with the frame's stamp reached the bus (and with its angle) - the frame's stamp (the
   files driver's clock: wall time on this host).
   Frames whose state was overtaken by a newer fix before the pilot's tick are not counted (the
   count is printed). The pilot ticks at 10 Hz (the AgOpenGPS rate), so up to 100 ms of the figure
   is its tick phase; the camera runs at 9.3 Hz so that its phase against the pilot's ticks sweeps
   (at 10 Hz both timers start together and lock: a constant phase, not a distribution).
The machine may be shared: figures are medians over repeats (fuser) or percentiles over every frame.
"""
from __future__ import annotations

import argparse
import math
import os
import select
import sys
import tempfile
import threading
import time
import tty
from pathlib import Path

import cv2
import numpy as np

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.source import to_message as fix_to_message
from rowpilot.drivers.steer import protocol
from rowpilot.messages import encode, encoding_for
from rowpilot.messages.common import Health
from rowpilot.messages.gnss import Fix
from rowpilot.nodes.fuser import fuser
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams

ROOT = Path(__file__).resolve().parents[1]
F9P = ROOT.parent / "shared" / "data" / "nmea" / "nmea_navsat_driver" / "f9p-rtk-fixed.log"
NS = 1_000_000_000


def fuser_rate(n_epochs: int = 600) -> float:
    """Updates per second: n_epochs of GNSS + n_epochs of vision through on_gnss / on_line."""
    p = FuserParams(guidance="map")
    datum = Datum(31.4667, -83.5167, 110.0)
    st = fuser.with_line(fuser.empty(p), GuidanceLine((0.0, 0.0), 0.0, 0.9, "ab"))
    rng = np.random.default_rng(0)
    obs = []
    for k in range(n_epochs):
        t = k * NS // 10
        x = 0.833 * k / 10
        lat, lon, _ = datum.to_geodetic(x + rng.normal(0, 0.01), rng.normal(0, 0.01), 0.0)
        obs.append(fuser.GnssObs(t, float(lat), float(lon), "rtk-fixed", None, 0.012, 0.012, 0.833, math.pi / 2))
        obs.append(fuser.LineObs(t + NS // 20, "rows", rng.normal(0, 0.02), rng.normal(0, 0.01), 0.9))
    t0 = time.process_time()
    for o in obs:
        if isinstance(o, fuser.GnssObs):
            st, _ = fuser.on_gnss(st, o, p)
        else:
            st, _ = fuser.on_line(st, o, p)
    return len(obs) / (time.process_time() - t0)


def write_frames(folder: Path, n: int = 30):
    """Closed-form harvest scenes (the edge node's own test scene) as rgb + 16-bit depth PNGs."""
    from rowpilot.evals.scenes import edge as synthetic

    info = synthetic.camera_info(640, 512)
    rng = np.random.default_rng(0)
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    for k in range(n):
        scene = synthetic.StepScene(b=4.0, m=0.0, crop_m=0.9, ground_m=0.1)
        depth = synthetic.render_depth(scene, info, max_range_m=30.0, noise_m=0.05, rng=rng)
        cv2.imwrite(str(folder / "rgb" / f"f{k:03d}.png"), np.full((512, 640, 3), 90, np.uint8))
        cv2.imwrite(str(folder / "depth" / f"f{k:03d}.png"), depth)


GRAPH = """
namespace: bench/guidance
nodes:
  - name: camera
    run: rowpilot.drivers.files
    params: {{path: "{rgb}", depth_path: "{depth}", rate_hz: 9.3, loop: true, hfov_deg: 62.0,
              mount_x_m: 3.2, mount_y_m: 1.2, mount_z_m: 3.8, mount_pitch_down_deg: 22.0, mount_yaw_deg: 10.0}}
    outputs: {{rgb: camera/rgb, depth: camera/depth, info: camera/info}}
  - name: edge
    run: rowpilot.nodes.edge
    inputs: {{depth: camera/depth, info: camera/info}}
    outputs: [edge]
  - name: fuser
    run: rowpilot.nodes.fuser
    params: {{guidance: ab, ab_a_lat_deg: {lat}, ab_a_lon_deg: {lon}, ab_b_lat_deg: {lat}, ab_b_lon_deg: {lon2},
              row_spacing_m: 0.0, edge_offset_m: 4.0, sigma_vision_offset_m: 0.5, use_rows: false}}
    inputs: {{fix: gnss/fix, edge: edge}}
    outputs: [state]
  - name: pilot
    run: rowpilot.nodes.pilot
    inputs: {{state: state}}
    outputs: {{cmd: steer/cmd}}
  - name: steer
    run: rowpilot.drivers.steer
    params: {{port: "{port}"}}
    inputs: {{cmd: steer/cmd}}
    outputs: {{status: steer/status}}
"""


def graph_latency(seconds: float) -> dict:
    from rowpilot.testing import BusProbe, launch_graph

    fixes, _ = nmea.decode_bytes(F9P.read_bytes())
    lat, lon = fixes[0].lat_deg, fixes[0].lon_deg
    master, slave = os.openpty()
    tty.setraw(slave)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_frames(tmp / "frames")
        yaml_text = GRAPH.format(rgb=tmp / "frames" / "rgb", depth=tmp / "frames" / "depth", lat=lat, lon=lon,
                                 lon2=lon + 0.001, port=os.ttyname(slave))
        with launch_graph(yaml_text, tmp) as g, \
                BusProbe(g.hub, g.namespace, ["edge", "state", "steer/cmd", "node/edge/health",
                                              "node/fuser/health", "node/steer/health"]) as probe:
            for name in ("edge", "fuser", "steer"):
                probe.wait(f"node/{name}/health", timeout_s=60,
                           where=lambda h: isinstance(h, Health) and h.state in ("running", "waiting"))
            pub = probe.publisher("gnss/fix")
            from rowpilot.keys import full_key
            from rowpilot.node import Node

            arrivals: dict = {"edge": [], "state": [], "steer/cmd": []}  # key -> [(arrival wall ns, msg)]

            def on(key):
                def cb(sample):
                    t = time.time_ns()
                    try:
                        arrivals[key].append((t, Node._decode(sample, str(sample.key_expr), None)))
                    except Exception:  # noqa: BLE001 -- a message that does not decode is left out
                        pass
                return cb

            subs = [probe.session.declare_subscriber(full_key(g.namespace, k), on(k)) for k in arrivals]
            cmd_arrivals = arrivals["steer/cmd"]
            stop = threading.Event()

            def send_fixes():
                k = 0
                while not stop.is_set():
                    pub.put(encode(fix_to_message(fixes[k % len(fixes)], time.time_ns())), encoding=encoding_for(Fix))
                    k += 1
                    stop.wait(0.5)

            th = threading.Thread(target=send_fixes, daemon=True)
            th.start()
            wire, state_ = [], protocol.ParserState()
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                r, _, _ = select.select([master], [], [], 0.05)
                if r:
                    t = time.time_ns()
                    state_, frames, _ = protocol.parse(state_, os.read(master, 4096))
                    wire += [(t, f) for f in frames if isinstance(f, protocol.SteerData)]
            stop.set()
            th.join()
            for sub in subs:
                sub.undeclare()
            edges = [m for m in probe.received["edge"] if hasattr(m, "quality")]
            cmds = [m for m in probe.received["steer/cmd"] if hasattr(m, "steer_angle_rad")]
            fuser_health = probe.received["node/fuser/health"][-1]
    os.close(master)
    os.close(slave)
    frame_stamps = {e.stamp_ns for e in edges if e.quality == "ok"}
    # the first command computed from each frame's state, when it reached the bus, and the first
    # PGN 254 on the wire after that with its angle (the driver writes a fresh command at once)
    first_cmd = {}
    for t, c in cmd_arrivals:
        if getattr(c, "stamp_ns", None) in frame_stamps and c.stamp_ns not in first_cmd and c.steer_on:
            first_cmd[c.stamp_ns] = (t, c)
    lat_ms = []
    for s, (t_cmd, c) in first_cmd.items():
        want = round(-math.degrees(c.steer_angle_rad) * 100.0) / 100.0
        hit = next((t for t, f in wire if t >= t_cmd and f.steer_on and abs(f.steer_angle_deg - want) < 0.006), None)
        if hit is not None:
            lat_ms.append((hit - s) / 1e6)
    hops = {}
    for key in ("edge", "state"):
        first = {}
        for t, m in arrivals[key]:
            st_ = getattr(m, "stamp_ns", None)
            if st_ in frame_stamps and st_ not in first:
                first[st_] = t
        hops[key] = np.asarray([(t - st_) / 1e6 for st_, t in first.items()])
    hops["steer/cmd"] = np.asarray([(t - st_) / 1e6 for st_, (t, _) in first_cmd.items()])
    return {"hops_ms": hops, "frames_ok": len(frame_stamps), "frames_in_edge": len(edges), "frames_followed": len(lat_ms),
            "commands": len(cmds), "wire_frames": len(wire), "lat_ms": np.asarray(lat_ms),
            "fuser_counters": dict(getattr(fuser_health, "counters", {}))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args(argv)
    rates = [fuser_rate() for _ in range(args.repeats)]
    fuser_hz = float(np.median(rates))
    print(f"fuser: {fuser_hz:.0f} updates/s (median of {args.repeats}; runs {', '.join(f'{r:.0f}' for r in rates)})")
    if not F9P.exists():
        print(f"frame_to_steer: skipped, needs {F9P}")
        p50 = p99 = float("nan")
    else:
        r = graph_latency(args.seconds)
        lat = r["lat_ms"]
        print(f"graph: {r['frames_in_edge']} edge messages ({r['frames_ok']} with a line), {r['commands']} commands, "
              f"{r['wire_frames']} PGN 254 frames on the pty; {r['frames_followed']} frames followed to the wire; "
              f"fuser counters {r['fuser_counters']}")
        p50, p99 = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99))) if lat.size else (float("nan"),) * 2
        for key, v in r["hops_ms"].items():
            if v.size:
                print(f"  frame -> {key} on the bus: p50 {np.percentile(v, 50):.1f} ms, p99 {np.percentile(v, 99):.1f} ms (n={v.size})")
        if lat.size:
            print(f"frame -> steer bytes: p50 {p50:.1f} ms, p99 {p99:.1f} ms, min {lat.min():.1f}, max {lat.max():.1f} (n={lat.size})")
    print(f"summary: fuser_hz={fuser_hz:.0f} frame_to_steer_ms_p50={p50:.1f} frame_to_steer_ms_p99={p99:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
