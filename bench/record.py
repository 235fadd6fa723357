"""Recorder and replay throughput: 1280x720 colour + depth at 30 Hz over Zenoh.

    python bench/record.py [--seconds 10] [--repeats 3] [--image-format jpeg] [--depth-format auto]

A camera-like publisher process sends 720p bgr8 + 16UC1 frames (real BoniRob JAI colour cut to
720p and Kinect depth scaled to 720p, from ../shared/data/bonirob, each frame shifted so no two are
alike; synthetic frames where the data is absent) and a CameraInfo at 30 Hz for `--seconds`;
`rowpilot record --image-format jpeg` records them (the field-day setting: colour JPEG, depth
lossless as zdepth, zstd over row differences, plus its 2 Hz preview; `--image-format raw` for the
lossless RawImage of both, `--depth-format zdepth-lossy` for the 1 % depth grid). Reported per run
and as the median: frame pairs recorded per second, MB/s into the file, drops (recorder queue drops +
sequence gaps), the recorder's CPU while the frames came (CPU seconds from just before the publisher
starts to its end, over the publishing time: its start-up is not counted, its idle waiting is),
the codecs it chose, the publisher's worst put() time (it must never be held up), and the recorded
depth against the published depth (bit-exact frames, or the relative error). Then `rowpilot replay --rate 0` publishes the recording into a subscriber as fast as it takes
it: recorded seconds per wall second. Deterministic replay through a 3-node graph needs the runtime
(rowpilot.launch); until it exists, deterministic_fps prints as nan.

Last line: `summary: record_mb_per_s_720p30=<x> record_cpu_cores=<x> record_drops=<n> replay_realtime_x=<x>
record_fps_720p_rgbd=<x> depth_err_pct_max=<x> deterministic_fps=<x>` (`--det-frames 0` skips the
deterministic runs: nan).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import shutil
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
# A namespace of this run's own: frames travel by iceoryx2 shared memory, whose services are
# machine-wide, so another graph under rover/1 on this machine (the default graph, someone's test)
# would put its camera frames into the recording and into the lockstep graph's nodes. The publisher
# subprocess inherits it through the environment.
NS = os.environ.setdefault("ROWPILOT_BENCH_RECORD_NS", f"bench-record-{os.getpid()}")
DATA = REPO.parent / "shared" / "data"
W, H = 1280, 720


def frames(n: int) -> tuple[list[np.ndarray], list[np.ndarray], str]:
    import cv2

    rgb_files = sorted((DATA / "bonirob" / "jai" / "rgb").glob("*.png"))
    depth_files = sorted((DATA / "bonirob" / "kinect" / "depth").glob("*.png"))
    if rgb_files and depth_files:
        base_rgb = [cv2.imread(str(p))[:H, :W].copy() for p in rgb_files]
        base_depth = [cv2.resize(cv2.imread(str(p), cv2.IMREAD_UNCHANGED), (W, H), interpolation=cv2.INTER_NEAREST)
                      for p in depth_files]
        source = "BoniRob JAI colour (cut to 720p) + Kinect depth (scaled to 720p)"
    else:
        rng = np.random.default_rng(0)
        yy, xx = np.mgrid[0:H, 0:W]
        base_rgb = [np.dstack([(xx + 7 * k) % 256, (yy + 3 * k) % 256, ((xx + yy) // 4) % 256]).astype(np.uint8)
                    + rng.integers(0, 8, (H, W, 3), dtype=np.uint8) for k in range(3)]
        base_depth = [(1000 + yy * 4 + k * 10).astype(np.uint16) for k in range(3)]
        source = f"synthetic (no {DATA / 'bonirob'})"
    rgb = [np.roll(base_rgb[i % len(base_rgb)], 3 * i, axis=1) for i in range(n)]
    depth = [np.roll(base_depth[i % len(base_depth)], 3 * i, axis=1) for i in range(n)]
    return rgb, depth, source


# -- the publisher process ---------------------------------------------------------------------------
def publisher_main(endpoint: str, seconds: float, rate_hz: float, transport: str) -> None:
    import zenoh

    from rowpilot.bus import BusConfig, open_session
    from rowpilot.messages import encode, encoding_for
    from rowpilot.messages.camera import CameraInfo, pack_frame_header
    from rowpilot.recorder.schemas import FRAME_ENCODING

    rgb, depth, _ = frames(30)
    s = open_session(BusConfig(hub=endpoint))
    block = zenoh.CongestionControl.BLOCK
    p_info = s.declare_publisher(f"{NS}/camera/info", encoding=zenoh.Encoding(encoding_for(CameraInfo)))
    if transport == "shm":  # the runtime's frame path: iceoryx2 shared memory (rowpilot.frames)
        from rowpilot.frames import FramePublisher

        f_rgb, f_depth = FramePublisher(s, f"{NS}/camera/rgb"), FramePublisher(s, f"{NS}/camera/depth")
        time.sleep(2.0)  # the recorder's FrameSubscribers look for the iceoryx2 service every 0.2 s
    else:
        p_rgb = s.declare_publisher(f"{NS}/camera/rgb", encoding=zenoh.Encoding(FRAME_ENCODING), congestion_control=block)
        p_depth = s.declare_publisher(f"{NS}/camera/depth", encoding=zenoh.Encoding(FRAME_ENCODING), congestion_control=block)
        deadline = time.monotonic() + 30
        while not (p_rgb.matching_status.matching and p_depth.matching_status.matching) and time.monotonic() < deadline:
            time.sleep(0.02)
    eye = [float(x) for x in np.eye(4).ravel()]
    # header + pixels as one buffer per frame variant, built before the clock starts
    rgb_buf = [bytearray(pack_frame_header(0, 0, "bgr8", W, H, W * 3) + f.tobytes()) for f in rgb]
    depth_buf = [bytearray(pack_frame_header(0, 0, "16UC1", W, H, W * 2) + f.tobytes()) for f in depth]
    n = int(seconds * rate_hz)
    put_s = []
    late = 0
    t0 = time.monotonic()
    for i in range(n):
        due = t0 + i / rate_hz
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        elif wait < -1 / rate_hz:
            late += 1
        stamp = time.time_ns()
        k = i % len(rgb_buf)
        if transport == "shm":
            for arr, enc, fp in ((rgb[k], "bgr8", f_rgb), (depth[k], "16UC1", f_depth)):
                a = time.perf_counter()
                fp.publish(arr, enc, stamp)  # a copy into the loan, as a camera driver's
                put_s.append(time.perf_counter() - a)
        else:
            for buf, enc, step, pub in ((rgb_buf[k], "bgr8", W * 3, p_rgb), (depth_buf[k], "16UC1", W * 2, p_depth)):
                buf[: len(pack_frame_header(0, 0, enc, W, H, step))] = pack_frame_header(stamp, i + 1, enc, W, H, step)
                payload = bytes(buf)
                a = time.perf_counter()
                pub.put(payload)
                put_s.append(time.perf_counter() - a)
        p_info.put(encode(CameraInfo(stamp_ns=stamp, seq=i + 1, width=W, height=H, fx=900.0, fy=900.0, cx=640.0,
                                     cy=360.0, T_vehicle_camera=eye)))
    wall = time.monotonic() - t0
    if transport == "shm":
        time.sleep(1.0)
        f_rgb.close()
        f_depth.close()
    print(json.dumps({"published": n, "wall_s": wall, "late": late, "put_p50_ms": 1e3 * float(np.median(put_s)),
                      "put_max_ms": 1e3 * max(put_s)}), flush=True)
    time.sleep(0.5)
    s.close()


# -- the runs ------------------------------------------------------------------------------------------
def depth_check(path: str, transport: str) -> dict:
    """The recorded depth frames against those published: the publisher's frame i is frames()[1][i % 30];
    its seq is i over shared memory (FramePublisher counts from 0), i + 1 over Zenoh."""
    from rowpilot.recorder.reader import McapReader
    from rowpilot.recorder.replay import outgoing
    from rowpilot.messages.camera import unpack_frame

    _, sent, _ = frames(30)
    exact, n, worst, med = 0, 0, 0.0, []
    with McapReader(path) as rd:
        for m in rd.messages(topics={f"{NS}/camera/depth"}):
            f = unpack_frame(outgoing(m).payload)
            ref = sent[(f.seq - (transport != "shm")) % len(sent)]
            n += 1
            if np.array_equal(f.data, ref):
                exact += 1
                continue
            v = ref > 0
            rel = np.abs(f.data[v].astype(np.float64) - ref[v]) / ref[v] * 100
            worst = max(worst, float(rel.max()))
            med.append(float(np.median(rel)))
    return {"frames": n, "exact": exact, "err_pct_max": worst, "err_pct_median": statistics.median(med) if med else 0.0}


def one_record(endpoint: str, session, out: str, seconds: float, transport: str, exclusive: bool,
               image_format: str, depth_format: str) -> dict:
    import psutil

    from rowpilot.recorder.testkit import wait_recorder_ready

    extra = ["--namespace", NS] if transport == "shm" else []
    extra += ["--frames-exclusive"] if exclusive else []
    extra += ["--image-format", image_format, "--depth-format", depth_format]
    rec = subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "record", "-o", out, "--connect", endpoint,
                            *extra, f"{NS}/**"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_recorder_ready(session)
        cpu0 = psutil.Process(rec.pid).cpu_times()
        pub = subprocess.run([sys.executable, __file__, "--publisher", endpoint, "--seconds", str(seconds),
                              "--transport", transport],
                             capture_output=True, text=True, timeout=seconds + 120)
        if pub.returncode != 0:
            raise RuntimeError(pub.stderr[-2000:])
        p = json.loads(pub.stdout.strip().splitlines()[-1])
        cpu = psutil.Process(rec.pid).cpu_times()
        rss = psutil.Process(rec.pid).memory_info().rss
        time.sleep(0.5)
    finally:
        rec.send_signal(2)
        rec.communicate(timeout=120)
    from rowpilot.recorder.info import recording_info
    from rowpilot.recorder.reader import McapReader, recorder_metadata

    info = recording_info(out)
    keys = {k.topic: k for k in info.keys}
    rgb, depth = keys[f"{NS}/camera/rgb"], keys[f"{NS}/camera/depth"]
    pairs = min(rgb.count, depth.count)
    # per stream: what the recorder counted (its queue, sequence gaps) or, if more, what never arrived
    drops = sum(max((k.dropped or 0) + k.seq_gaps, p["published"] - k.count) for k in (rgb, depth))
    with McapReader(out) as rd:
        codecs = recorder_metadata(rd.summary()).get("codecs", {})
    size = os.path.getsize(out)
    how = {k.topic.rsplit("/", 1)[1]: {"queue": k.dropped or 0, "seq_gaps": k.seq_gaps, "missing": p["published"] - k.count}
           for k in (rgb, depth)}
    return {"pairs": pairs, "published": p["published"], "fps": pairs / p["wall_s"], "drops": drops, "how": how,
            "mb_per_s": size / 1e6 / p["wall_s"], "raw_mb_per_s": (W * H * 5) * pairs / 1e6 / p["wall_s"],
            "recorder_cpu": (cpu.user + cpu.system - cpu0.user - cpu0.system) / p["wall_s"], "recorder_rss_mb": rss / 1e6,
            "publisher_late": p["late"], "put_max_ms": p["put_max_ms"],
            "codecs": {g: c["codec"] for g, c in codecs.items() if isinstance(c, dict)},
            "downgraded_chunks": codecs.get("downgraded_chunks", 0),
            "duration_s": info.duration_s, "depth": depth_check(out, transport)}


def one_replay(endpoint: str, session, path: str, expected: int) -> dict:
    got = [0]
    done = threading.Event()

    def on(_s):
        got[0] += 1
        if got[0] >= expected:
            done.set()

    sub = session.declare_subscriber(f"{NS}/**", on)
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "rowpilot.cli", "replay", path, "--rate", "0", "--connect", endpoint,
                        "--wait-subscribers", "20", "--no-progress"], capture_output=True, text=True, timeout=600)
    done.wait(30)
    sub.undeclare()
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    # the replayer's own figure (it excludes process start and the wait for subscribers)
    line = [x for x in r.stderr.splitlines() if "real time" in x][-1]
    x = float(line.rsplit("(", 1)[1].split("x")[0])
    return {"realtime_x": x, "received": got[0], "expected": expected, "wall_incl_start_s": time.monotonic() - t0}


DET_GRAPH = """
namespace: {ns}
nodes:
  - name: rgbstat
    run: rowpilot.recorder.lockstep_demo
    params: {role: rgbstat, max_jitter_s: 0.0}
    inputs: {rgb: camera/rgb}
    outputs: [stat]
  - name: depthstat
    run: rowpilot.recorder.lockstep_demo
    params: {role: depthstat, max_jitter_s: 0.0}
    inputs: {depth: camera/depth}
    outputs: [dstat]
  - name: fuse
    run: rowpilot.recorder.lockstep_demo
    params: {role: fuse, seed: 7, max_jitter_s: 0.0}
    inputs: {stat: stat, dstat: dstat}
    outputs: [fused]
"""


def deterministic_fps(recording: str, frames_n: int) -> float:
    """Frame pairs per second through rgbstat -> fuse <- depthstat (rowpilot.recorder.lockstep_demo),
    in lockstep, three times; checks the OUT files are identical."""
    import hashlib

    from rowpilot.recorder.deterministic import run_through

    tmp = tempfile.mkdtemp(prefix="rowpilot-bench-det-")
    graph = os.path.join(tmp, "graph.yaml")
    with open(graph, "w") as f:
        f.write(DET_GRAPH.replace("{ns}", NS))
    rates, digests = [], []
    for k in range(3):
        out = os.path.join(tmp, f"out{k}.mcap")
        with open(os.path.join(tmp, "launch.log"), "w") as log:
            r = run_through(recording, graph, out, keys=("camera/rgb", "camera/depth"),
                            max_messages=2 * frames_n, log=log)
        pairs = r.steps / 2
        rates.append(pairs / r.wall_s)
        digests.append(hashlib.sha256(open(out, "rb").read()).hexdigest())
        print(f"deterministic run {k}: {r.steps} frames through {', '.join(r.nodes)} in {r.wall_s:.2f} s "
              f"({pairs / r.wall_s:.1f} frame pairs/s), {r.outputs} outputs, sha256 {digests[-1][:16]}", flush=True)
    same = len(set(digests)) == 1
    if not same:
        print(f"deterministic: OUT files kept in {tmp} for a look")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"deterministic: the {len(digests)} OUT files are {'identical' if same else 'DIFFERENT'}")
    return statistics.median(rates)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--publisher")
    ap.add_argument("--transport", choices=["shm", "zenoh"], default="shm",
                    help="frames through shared memory (rowpilot.frames, the runtime's path) or plain Zenoh puts")
    ap.add_argument("--exclusive", action="store_true", help="record with --frames-exclusive (shm only)")
    ap.add_argument("--det-frames", type=int, default=90, help="720p frame pairs through the 3-node graph (0: skip)")
    ap.add_argument("--image-format", default="jpeg", choices=["raw", "jpeg", "png"])
    ap.add_argument("--depth-format", default="auto", choices=["auto", "raw", "png", "zdepth", "zdepth-lossy"])
    a = ap.parse_args(argv)
    if a.publisher:
        publisher_main(a.publisher, a.seconds, 30.0, a.transport)
        return 0
    from rowpilot.bus import BusConfig, open_session

    from rowpilot.recorder.testkit import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(BusConfig(hub=endpoint), hub=True)
    _, _, source = frames(1)
    print(f"frames: {source}; {a.transport}{' exclusive' if a.exclusive else ''}; --image-format {a.image_format} "
          f"--depth-format {a.depth_format}; {a.repeats} x {a.seconds:.0f} s at 30 Hz; machine: {os.cpu_count()} cores, "
          f"load {os.getloadavg()[0]:.2f} (shared with other work)")
    runs, replays = [], []
    tmp = tempfile.mkdtemp(prefix="rowpilot-bench-record-")
    for k in range(a.repeats):
        out = os.path.join(tmp, f"run{k}.mcap")
        r = one_record(endpoint, session, out, a.seconds, a.transport, a.exclusive, a.image_format, a.depth_format)
        runs.append(r)
        print(f"record run {k}: {r['pairs']}/{r['published']} pairs, {r['fps']:.2f} fps, drops {r['drops']} {r['how']}, "
              f"{r['mb_per_s']:.1f} MB/s into the file ({r['raw_mb_per_s']:.0f} MB/s raw), "
              f"recorder CPU {r['recorder_cpu']:.2f} cores, RSS {r['recorder_rss_mb']:.0f} MB, "
              f"codecs {r['codecs']} (chunks downgraded under load {r['downgraded_chunks']}), publisher late {r['publisher_late']}, put max {r['put_max_ms']:.1f} ms; "
              f"depth {r['depth']['exact']}/{r['depth']['frames']} frames bit-exact, error median {r['depth']['err_pct_median']:.3f} % max {r['depth']['err_pct_max']:.3f} %",
              flush=True)
        rp = one_replay(endpoint, session, out, 3 * r["pairs"])
        replays.append(rp)
        print(f"replay run {k}: {rp['realtime_x']:.2f}x real time, {rp['received']}/{rp['expected']} received",
              flush=True)
        if k < a.repeats - 1:
            os.remove(out)
    session.close()
    out_keep = out
    fps = statistics.median(r["fps"] for r in runs)
    drops = max(r["drops"] for r in runs)
    rx = statistics.median(r["realtime_x"] for r in replays)
    mbs = statistics.median(r["mb_per_s"] for r in runs)
    cpu = statistics.median(r["recorder_cpu"] for r in runs)
    err = max(r["depth"]["err_pct_max"] for r in runs)
    print(f"median: {fps:.2f} fps, {mbs:.1f} MB/s, recorder {cpu:.2f} cores, worst drops {drops}, "
          f"replay {rx:.2f}x real time; load {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    det = deterministic_fps(out_keep, a.det_frames) if a.det_frames else float("nan")
    shutil.rmtree(tmp, ignore_errors=True)
    print(f"summary: record_mb_per_s_720p30={mbs:.2f} record_cpu_cores={cpu:.2f} record_drops={drops} "
          f"replay_realtime_x={rx:.2f} record_fps_720p_rgbd={fps:.2f} depth_err_pct_max={err:.3f} "
          f"deterministic_fps={det:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
