"""The graph at vehicle rates: a 1280x720 RGB-D session replayed into the vehicle profile's nodes.

    python bench/graph.py [--seconds 60] [--rates 15 30] [--port 7650] [--folder /tmp/rowpilot-bench-graph]

The session: made once with the simulator and cached in `$XDG_CACHE_HOME/rowpilot/bench/`
(default `~/.cache/rowpilot/bench/graph-720p-10s-15hz.mcap`, 184 MB; `--remake` makes it again: about a
minute). It is the `vehicle-sim` profile with its camera at 1280x720, 15 Hz (`--session-hz`; the
simulator waits for each frame, ~3 a second here), driving the cotton field's first pass for
`--session-s` seconds of the simulator's time, recorded by `rowpilot.recorder` (camera/** and
gnss/**: JPEG colour, zdepth depth, as on a field day). Bolls, edge and the monitor are left out
while it records (nobody reads them): what the camera renders is the same.

The run, once per input rate: `rowpilot launch` of the `vehicle` profile (every node its own
process, the real Zenoh bus with its shared-memory frames, the recorder on and recording every key)
less its two hardware sources: the OAK-D (this script publishes the session's frames in its place,
through rowpilot.frames.FramePublisher as the oakd driver does, with a CameraInfo per frame) and
the GNSS receiver (this script publishes the session's fixes on gnss/fix). The steer driver is the
real one, on a pty this script reads. The session's frames go out at the rate asked (15 or 30 Hz,
looping), each restamped with the wall clock when it is published; a fix recorded between frames
k and k+1 goes out at the same fraction of the way between them, restamped too. Nothing is
measured during the first `--warmup-s` seconds (start-up, the first frames).

Per node, over the measured `--seconds`:
  out/s      its outputs per second (rows, bolls, edge, headland: one per frame processed; the
             fuser: states; the pilot: commands); the recorder: measured frames found in its file;
             the steer driver and the monitor (no output on the bus): inputs processed per second
  received / processed / dropped   its health counters, over every input (frames, info, state...): an
             input a node never reads is all dropped (the rows node's rgb and info)
  skipped    for the frame nodes: frames published and never processed (dropped for a newer one; for
             the recorder, not in its file)
  cpu        its CPU share (user + system, every thread, /proc/PID/stat) in cores
  cpu/out    CPU ms per output (per frame for the frame nodes), and fps/core = 1000 / cpu/out: the
             rate one free core would give it (its fixed costs, e.g. receiving the frames it drops, included)
  own p50/p99  its own time per frame: an output's arrival minus the later of its frame's publish
             time and its previous output's arrival (a latest-only node starts on the newest frame as
             soon as it is free; the time waiting in its queue is not its own). Wall time: on a loaded
             machine it includes waiting for a core.
camera frame -> steering bytes (bench/guidance.py's approach, by stamps and arrivals across the
processes): the rows message carries its frame's stamp (= the wall time it was published); then the
first state that reached the bus after it, the first command after that state carrying its stamp or
a newer one (the pilot's next tick), and the first PGN 254 on the pty after that state with the angle
of that command or of a newer one that had arrived by then (the driver writes the newest it has);
latency = those bytes' arrival - the frame's stamp. (The fuser stamps a state with the newest of the
rows' and the filter's stamps: with fixes at 10 Hz and frames at 15 Hz the stamp alone rarely names
the frame.) A rows message not followed to the wire (the steering off) is counted. The pilot
commands at a steady 20 Hz (react_to_state: false), so up to 50 ms of the figure is its tick phase.

At 30 Hz the 15 Hz session's consecutive frames are twice as far apart as a real camera's and the
rover seems to drive twice as fast; the session loops every 10 s (the fixes jump back 8 m): the
pilot's rows_lost_stop_m is 5 m here, so that neither reads as a row end. Frame spacing matters to
the bolls node: between a 5 Hz session's frames its RANSAC homography found ~20 % inliers and ran to
its 2000-iteration cap (18 ms a frame), between 15 Hz frames 54 % (1.2 ms).
The machine's load: the 1-minute load average before and after each run, and the CPU share of
every process on the machine (/proc/stat) while it ran.

Last line: `summary: fps_min_node_15hz=.. steer_p99_ms_15hz=.. fps_min_node_30hz=..
steer_p99_ms_30hz=.. cpu_cores_15hz=..` (fps_min_node: the slowest of the nodes that take camera
frames: rows, bolls, edge, headland, recorder; cpu_cores: the graph's processes together).
`--profile-node bolls` instead runs that node's per-frame function (as its node.py calls it, with the
graph's params) under cProfile on 40 of the session's frames (from its first third on, the rover
under way): CPU per frame, and where it goes.
"""
from __future__ import annotations

import argparse
import bisect
import copy
import math
import os
import select
import shutil
import subprocess
import sys
import threading
import time
import tty
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from launched import REPO, cpu_s, hub_up, stop  # noqa: E402  (bench/launched.py)

FRAME_NODES = ("rows", "bolls", "edge", "headland", "recorder")   # nodes that take camera frames
OUTPUT_OF = {"rows": "rows", "bolls": "bolls", "edge": "edge", "headland": "headland", "fuser": "state",
             "pilot": "steer/cmd"}


# -- the cached session ----------------------------------------------------------------------------
def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "rowpilot" / "bench"


def derived_graph(profile: str, nodes: dict, top: dict, out: Path) -> Path:
    """graph.yaml with one more profile, `bench`: `profile`'s overrides with `nodes` merged into them
    (a node's params merged, None removes it), and the top-level fields in `top`."""
    data = yaml.safe_load((REPO / "graph.yaml").read_text())
    prof = copy.deepcopy(data["profiles"][profile])
    pnodes = prof.setdefault("nodes", {})
    for name, over in nodes.items():
        if over is None or pnodes.get(name, {}) is None:
            pnodes[name] = over
            continue
        cur = dict(pnodes.get(name) or {})
        for k, v in over.items():
            cur[k] = {**(cur.get(k) or {}), **v} if k == "params" and "run" not in over else v
        pnodes[name] = cur
    prof.update(top)
    data["profiles"] = {"bench": prof}
    out.write_text(yaml.safe_dump(data, sort_keys=False, width=200))
    return out


def launch(graph_file: Path, duration_s: float, log: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "launch", str(graph_file), "--profile", "bench",
                             "--duration", str(duration_s)], cwd=REPO, stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)


def make_session(path: Path, seconds: float, hz: float, port: int, folder: Path) -> None:
    """The vehicle-sim profile at 1280x720, `hz` frames a second, recorded for `seconds` of simulated time."""
    from rowpilot.recorder.reader import McapReader

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    ns = f"bench/graph-session-{port}"
    rec = folder / "session.mcap"
    nodes = {
        "sim_steer": {"params": {"link": str(folder / "steer"), "lockstep_period_s": 1.0 / hz}},
        "sim_gnss": {"params": {"link": str(folder / "gnss")}},
        "gnss": {"params": {"port": str(folder / "gnss")}},
        "steer": {"params": {"port": str(folder / "steer")}},
        "camera": {"params": {"width": 1280, "height": 720, "rate_hz": hz}},
        "bolls": None, "edge": None, "monitor": None,
        "recorder": {"params": {"output": str(rec), "keys": [f"{ns}/camera/**", f"{ns}/gnss/**"],
                                "split_s": 100000}},
    }
    g = derived_graph("vehicle-sim", nodes, {"namespace": ns, "bus": {"hub": f"tcp/127.0.0.1:{port}"}},
                      folder / "graph.yaml")
    print(f"making the 720p session ({seconds:g} s simulated) into {path} ...", flush=True)
    proc = launch(g, 100000, folder / "launch.log")
    t0 = time.monotonic()
    infos = []
    try:
        while not hub_up(port):
            if proc.poll() is not None or time.monotonic() - t0 > 60:
                raise SystemExit(f"the session's launch ended: see {folder / 'launch.log'}")
            time.sleep(0.1)
        from rowpilot.bus import BusConfig, open_session
        from rowpilot.keys import full_key

        session = open_session(BusConfig(hub=f"tcp/127.0.0.1:{port}"))
        sub = session.declare_subscriber(full_key(ns, "camera/info"), lambda s: infos.append(time.monotonic()))
        while len(infos) < seconds * hz + 10:   # the camera's frames (the simulator may run slower than real time)
            time.sleep(5)
            if proc.poll() is not None:
                raise SystemExit(f"the session's launch ended: see {folder / 'launch.log'}")
            print(f"  {time.monotonic() - t0:.0f} s: {len(infos)} camera frames", flush=True)
        sub.undeclare()
        session.close()
    finally:
        stop(proc)
    recs = sorted(folder.glob("session*.mcap"))
    if not recs:
        raise SystemExit(f"no recording in {folder}")
    with McapReader(str(recs[0])) as rd:
        s = rd.require_summary()
        print(f"  recorded {s.statistics.message_count} messages, {recs[0].stat().st_size / 1e6:.0f} MB", flush=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(recs[0]), path)


def load_session(path: Path, max_frames: int):
    """(frames, fixes): frames as (log_time, rgb array, depth array, CameraInfo) in recorded order,
    fixes as (log_time, Fix)."""
    import msgspec

    from rowpilot import messages
    from rowpilot.messages.camera import unpack_frame
    from rowpilot.recorder.reader import McapReader
    from rowpilot.recorder.replay import outgoing

    rgb, depth, info, fixes = {}, {}, {}, []
    with McapReader(str(path)) as rd:
        for m in rd.messages():
            o = outgoing(m)
            if o is None:
                continue
            rel = o.key.rsplit("/", 2)
            tail = "/".join(rel[-2:])
            if tail in ("camera/rgb", "camera/depth"):
                f = unpack_frame(o.payload, o.key)
                (rgb if tail == "camera/rgb" else depth)[f.stamp_ns] = (m.log_time, f.data.copy())
            elif tail in ("camera/info", "gnss/fix"):
                cls = messages.type_from_encoding(o.encoding)
                msg = msgspec.json.decode(o.payload, type=cls)
                if tail == "camera/info":
                    info[msg.stamp_ns] = msg
                else:
                    fixes.append((m.log_time, msg))
            if len(rgb) >= max_frames and len(depth) >= max_frames:
                break
    stamps = sorted(set(rgb) & set(depth))
    any_info = next(iter(info.values()))
    frames = [(rgb[s][0], rgb[s][1], depth[s][1], info.get(s, any_info)) for s in stamps]
    return frames, fixes


# -- the run -----------------------------------------------------------------------------------------
def machine_busy() -> tuple[float, float]:
    """(busy, total) jiffies of the whole machine, /proc/stat."""
    f = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = f[3] + f[4]
    return float(sum(f) - idle), float(sum(f))


def run_graph(frames, fixes, rate_hz: float, seconds: float, warmup_s: float, port: int, folder: Path) -> dict:
    import msgspec

    from rowpilot.bus import BusConfig, open_session
    from rowpilot.keys import full_key
    from rowpilot.drivers.steer import protocol
    from rowpilot.frames import FramePublisher
    from rowpilot.messages import encode, encoding_for
    from rowpilot.messages.camera import CameraInfo
    from rowpilot.messages.gnss import Fix
    from rowpilot.node import Node

    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    ns = f"bench/graph-{port}"
    master, slave = os.openpty()
    tty.setraw(slave)
    nodes = {"camera": None, "gnss": None,
             "steer": {"params": {"port": os.ttyname(slave)}},
             # at 30 Hz the 15 Hz session's rover seems to drive twice as fast, and the loop jumps back:
             # 0.5 m without rows is a few slow rows frames, no row end
             "pilot": {"params": {"rows_lost_stop_m": 5.0}},
             "recorder": {"params": {"output": str(folder / "session.mcap"), "keys": [f"{ns}/**"]}},
             "monitor": {"params": {"picture": str(folder / "view.png")}}}
    g = derived_graph("vehicle", nodes, {"namespace": ns, "bus": {"hub": f"tcp/127.0.0.1:{port}"}},
                      folder / "graph.yaml")
    total_s = warmup_s + seconds
    proc = launch(g, total_s + 120, folder / "launch.log")
    res: dict = {"rate_hz": rate_hz, "health": {}, "pids": {}, "arrivals": {k: [] for k in OUTPUT_OF.values()},
                 "published": []}
    lock = threading.Lock()
    t0 = time.monotonic()
    while not hub_up(port):
        if proc.poll() is not None or time.monotonic() - t0 > 60:
            raise SystemExit(f"the launcher ended or its hub did not come up: see {folder / 'launch.log'}")
        time.sleep(0.05)
    session = open_session(BusConfig(hub=f"tcp/127.0.0.1:{port}"))
    subs = []

    def on_out(key):
        def cb(sample):
            t = time.time_ns()
            try:
                msg = Node._decode(sample, str(sample.key_expr), None)
            except Exception:  # noqa: BLE001 -- a message that does not decode is left out
                return
            with lock:
                res["arrivals"][key].append((t, getattr(msg, "stamp_ns", None), msg))
        return cb

    def on_health(sample):
        try:
            h = Node._decode(sample, str(sample.key_expr), None)
        except Exception:  # noqa: BLE001
            return
        with lock:
            res["health"][h.node] = (time.monotonic(), h)
            res["pids"].setdefault(h.node, h.pid)

    for key in OUTPUT_OF.values():
        subs.append(session.declare_subscriber(full_key(ns, key), on_out(key)))
    subs.append(session.declare_subscriber(full_key(ns, "node/*/health"), on_health))

    wire: list = []
    stop_wire = threading.Event()

    def read_wire():
        st = protocol.ParserState()
        while not stop_wire.is_set():
            r, _, _ = select.select([master], [], [], 0.05)
            if r:
                t = time.time_ns()
                st, fr, _ = protocol.parse(st, os.read(master, 4096))
                wire.extend((t, f) for f in fr if isinstance(f, protocol.SteerData))
    threading.Thread(target=read_wire, daemon=True).start()

    p_rgb, p_depth = FramePublisher(session, full_key(ns, "camera/rgb")), FramePublisher(session, full_key(ns, "camera/depth"))
    p_info = session.declare_publisher(full_key(ns, "camera/info"), encoding=encoding_for(CameraInfo))
    p_fix = session.declare_publisher(full_key(ns, "gnss/fix"), encoding=encoding_for(Fix))
    # wait for the perception nodes to be up (a node waits for its first info before frames)
    want = {"rows", "bolls", "edge", "headland", "pilot", "steer", "recorder"}   # the fuser says `starting` until a line
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        with lock:
            up = {n for n, (_, h) in res["health"].items() if h.state not in ("starting", "preparing")}
        if want <= up:
            break
        p_info.put(encode(msgspec.structs.replace(frames[0][3], stamp_ns=time.time_ns())))
        time.sleep(0.5)
    else:
        with lock:
            states = {n: res["health"][n][1].state for n in want - up if n in res["health"]}
        print(f"  warning: not up after 90 s: {sorted(want - up)} ({states})", flush=True)
    time.sleep(2.0)   # the FrameSubscribers find the iceoryx2 service every 0.2 s
    # the schedule: frame k at k / rate (looping); a fix between frames k and k+1 at its fraction
    f_times = [f[0] for f in frames]
    period = 1.0 / rate_hz
    fix_slots = []
    for lt, fx in fixes:
        k = bisect.bisect_right(f_times, lt) - 1
        if 0 <= k < len(frames) - 1:
            fix_slots.append((k + (lt - f_times[k]) / max(f_times[k + 1] - f_times[k], 1), fx))
    n_total = int(total_s * rate_hz)
    events = []
    for i in range(n_total):
        loop, k = divmod(i, len(frames))
        events.append((i * period, "frame", k, i))
    n_loops = n_total // len(frames) + 1
    for loop in range(n_loops):
        for slot, fx in fix_slots:
            t = (loop * len(frames) + slot) * period
            if t < total_s:
                events.append((t, "fix", fx, None))
    events.sort(key=lambda e: e[0])
    cpu0 = cpu1 = None
    late = 0
    play0 = time.monotonic()
    measure_from = play0 + warmup_s
    for t, kind, what, i in events:
        due = play0 + t
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        elif wait < -period:
            late += 1
        if cpu0 is None and time.monotonic() >= measure_from:
            cpu0 = snapshot(res, lock, proc.pid)
        stamp = time.time_ns()
        if kind == "frame":
            _, rgb, depth, info = frames[what]
            p_rgb.publish(rgb, "bgr8", stamp)
            p_depth.publish(depth, "16UC1", stamp)
            p_info.put(encode(msgspec.structs.replace(info, stamp_ns=stamp, seq=i + 1)))
            res["published"].append((stamp, time.monotonic() >= measure_from))
        else:
            p_fix.put(encode(msgspec.structs.replace(what, stamp_ns=stamp)))
    cpu1 = snapshot(res, lock, proc.pid)
    time.sleep(1.0)   # the last frames' outputs
    stop_wire.set()
    with lock:
        health_end = {n: h for n, (_, h) in res["health"].items()}
    for s in subs:
        s.undeclare()
    p_rgb.close()
    p_depth.close()
    session.close()
    stop(proc)
    os.close(master)
    os.close(slave)
    res.update(cpu0=cpu0, cpu1=cpu1, wire=wire, late=late, health_end=health_end,
               recorded=recorded_stamps(folder))
    return res


def recorded_stamps(folder: Path) -> set[int]:
    """The stamps of the camera/rgb frames in the run's recording (a frame's publish_time is its stamp)."""
    from rowpilot.recorder.reader import McapReader

    out = set()
    for f in sorted(folder.glob("session*.mcap")):
        try:   # in file order: a file the recorder did not finish (stopped while behind) has no summary
            with McapReader(str(f)) as rd:
                for what, m, _ in rd.scan(check_crcs=False):
                    if what == "message" and m.channel.topic.endswith("/camera/rgb") \
                            and "rowpilot.derived_from" not in m.channel.metadata:
                        out.add(m.publish_time)
        except Exception as e:  # noqa: BLE001 -- the readable part counts
            print(f"  {f}: read up to an error: {e}")
    return out


def snapshot(res, lock, launcher_pid) -> dict:
    with lock:
        pids = dict(res["pids"])
        health = {n: h for n, (_, h) in res["health"].items()}
    return {"t": time.monotonic(), "cpu": {n: cpu_s(p) for n, p in pids.items()}, "health": health,
            "machine": machine_busy(), "load": os.getloadavg()[0], "launcher": cpu_s(launcher_pid)}


# -- the figures ---------------------------------------------------------------------------------------
def pct(xs, q) -> float:
    return float(np.percentile(xs, q)) if len(xs) else float("nan")


def own_times_ms(out_arrivals: list[tuple[int, int]], published: dict[int, int]) -> list[float]:
    """A node's own time per output: its arrival minus the later of the frame's publish time (its
    stamp) and the node's previous output's arrival. out_arrivals: (arrival ns, stamp ns), in order."""
    own, prev = [], None
    for t, s in out_arrivals:
        if s in published:
            start = published[s] if prev is None else max(published[s], prev)
            own.append((t - start) / 1e6)
        prev = t
    return own


def steer_latency_ms(rows_arr, state_arr, cmd_arr, wire) -> tuple[list[float], int]:
    """Camera frame -> steering bytes. For each frame's rows message (arrival, stamp): the first state
    that arrived after it (the fuser takes its inputs in arrival order: the state of that rows update,
    or of a fix that came just before it), the first command that arrived after that state and carries
    its stamp or a newer one (the pilot's next tick read it), then the first PGN 254 on the wire after
    that command with its angle or a newer command's (one that had arrived by then); minus the frame's
    stamp.
    Each list: (arrival ns, stamp ns, msg) in arrival order. Returns (latencies ms, rows messages
    not followed to the wire)."""
    st_t = [t for t, _, _ in state_arr]
    cmd_t = [t for t, _, _ in cmd_arr]
    wire_t = [t for t, _ in wire]
    lat, lost, hops = [], 0, {"frame->rows": [], "rows->state": [], "state->cmd": [], "cmd->wire": []}
    for t_r, s, _ in rows_arr:
        i = bisect.bisect_right(st_t, t_r)
        if i == len(st_t):
            lost += 1
            continue
        t_s, s_s, _ = state_arr[i]
        j = bisect.bisect_right(cmd_t, t_s)
        while j < len(cmd_arr) and not (cmd_arr[j][1] is not None and cmd_arr[j][1] >= s_s):
            j += 1
        if j == len(cmd_arr) or not getattr(cmd_arr[j][2], "steer_on", False):
            lost += 1
            continue
        t_c, _, c = cmd_arr[j]
        # the first bytes on the wire from this command or a newer one (the driver writes the newest it
        # has; under load it may skip one): a PGN 254 after the state arrived (the driver often has
        # the command, and writes it, before this script's subscriber sees it: not after t_c) whose
        # angle is this command's or a newer one's that had arrived by then; up to 1 s
        k = bisect.bisect_left(wire_t, t_s)
        hit, m = None, j
        for t_w, f in wire[k:]:
            if t_w > t_c + 1_000_000_000:
                break
            while m + 1 < len(cmd_arr) and cmd_arr[m + 1][0] <= t_w + 20_000_000:
                m += 1
            if f.steer_on and any(abs(f.steer_angle_deg - round(-math.degrees(x[2].steer_angle_rad) * 100.0) / 100.0)
                                  < 0.006 for x in cmd_arr[j:m + 1]):
                hit = t_w
                break
        if hit is None:
            lost += 1
            continue
        lat.append((hit - s) / 1e6)
        for name, a, b in (("frame->rows", s, t_r), ("rows->state", t_r, t_s), ("state->cmd", t_s, t_c),
                           ("cmd->wire", t_c, hit)):
            hops[name].append((b - a) / 1e6)
    return lat, lost, hops


def report(res: dict, seconds: float) -> dict:
    rate = res["rate_hz"]
    c0, c1 = res["cpu0"], res["cpu1"]
    dt = c1["t"] - c0["t"]
    published = {s: s for s, measured in res["published"] if measured}
    t_lo = min(published) if published else 0
    arr = {k: [(t, s, m) for t, s, m in v if t >= t_lo] for k, v in res["arrivals"].items()}
    print(f"\n== {rate:g} Hz input: {len(published)} frames in {dt:.1f} s measured "
          f"({len(published) / dt:.2f} Hz published; {res['late']} late by > 1 period)")
    print(f"  {'node':<10} {'out/s':>6} {'received':>9} {'processed':>9} {'dropped':>8} {'cpu':>6} "
          f"{'own p50':>8} {'own p99':>8} {'cpu/out':>8} {'fps/core':>8} {'skipped':>8}")
    fps, total_cpu = {}, 0.0
    names = [n for n in ("rows", "bolls", "edge", "headland", "fuser", "pilot", "steer", "recorder", "monitor")
             if n in c1["health"]]
    for n in names:
        h0, h1 = c0["health"].get(n), c1["health"][n]
        d = {k: getattr(h1, k) - (getattr(h0, k) if h0 else 0) for k in ("received", "processed", "dropped")}
        a, b = c0["cpu"].get(n), c1["cpu"].get(n)
        cpu = (b - a) / dt if a is not None and b is not None else float("nan")
        total_cpu += 0.0 if math.isnan(cpu) else cpu
        key = OUTPUT_OF.get(n)
        skipped = None
        if key:
            outs = [(t, s) for t, s, _ in arr[key]]
            fps[n] = len(outs) / dt
            own = own_times_ms(outs, published) if n in FRAME_NODES else []
            skipped = len(published) - len({s for _, s in outs if s in published})
        else:
            fps[n] = d["processed"] / dt
            own = []
            if n == "recorder":   # the measured frames found in its recording
                fps[n] = len(res["recorded"] & set(published)) / dt
                skipped = len(published) - len(res["recorded"] & set(published))
                d["dropped"] = sum((h1.counters or {}).get(k, 0) - ((h0.counters or {}).get(k, 0) if h0 else 0)
                                   for k in ("dropped", "seq_gaps"))
        # CPU ms per output (per frame for the frame nodes): what it costs whatever the machine's load,
        # and the rate one free core would give it
        per = 1e3 * cpu / fps[n] if fps[n] > 0 and not math.isnan(cpu) else float("nan")
        print(f"  {n:<10} {fps[n]:6.2f} {d['received']:9d} {d['processed']:9d} {d['dropped']:8d} {cpu:6.2f} "
              f"{pct(own, 50):8.1f} {pct(own, 99):8.1f} {per:8.1f} {1e3 / per if per > 0 else float('nan'):8.1f} "
              f"{skipped if n in FRAME_NODES else '':>8}")
    launcher = (c1["launcher"] - c0["launcher"]) / dt if c0["launcher"] is not None else float("nan")
    total_cpu += 0.0 if math.isnan(launcher) else launcher
    busy = (c1["machine"][0] - c0["machine"][0]) / (c1["machine"][1] - c0["machine"][1]) * os.cpu_count()
    print(f"  launcher cpu {launcher:.2f}; the graph's processes together {total_cpu:.2f} cores; the whole machine "
          f"{busy:.2f} of {os.cpu_count()} cores busy; load average {c0['load']:.2f} -> {c1['load']:.2f}")
    rows_arr = [r for r in arr["rows"] if r[1] in published]
    lat, lost, chain = steer_latency_ms(rows_arr, arr["state"], arr["steer/cmd"], res["wire"])
    hops = {}
    for key in ("rows", "bolls", "edge", "headland"):
        first = {}
        for t, s, _ in arr[key]:
            if s in published and s not in first:
                first[s] = (t - s) / 1e6
        hops[key] = list(first.values())
        print(f"  frame -> {key} on the bus: p50 {pct(hops[key], 50):.1f} ms, p99 {pct(hops[key], 99):.1f} ms "
              f"(n={len(hops[key])})")
    print(f"  frame -> steer bytes: p50 {pct(lat, 50):.1f} ms, p99 {pct(lat, 99):.1f} ms, max "
          f"{max(lat) if lat else float('nan'):.1f} (n={len(lat)} of {len(rows_arr)} rows messages; "
          f"{lost} not followed to the wire; {len(res['wire'])} PGN 254 frames)")
    print("  the followed frames' hops: " + "; ".join(f"{k} p50 {pct(v, 50):.1f} p99 {pct(v, 99):.1f} ms"
                                                     for k, v in chain.items()))
    if lat:
        worst = sorted(range(len(lat)), key=lambda i: -lat[i])[:3]
        print("  the slowest followed frames (hops, ms): " + "; ".join(
            f"{lat[i]:.0f} = " + " + ".join(f"{chain[k][i]:.0f}" for k in chain) for i in worst))
    fmin_node = min((n for n in FRAME_NODES if n in fps), key=lambda n: fps[n])
    return {"fps_min": fps[fmin_node], "fps_min_node": fmin_node, "steer_p99": pct(lat, 99), "cpu": total_cpu,
            "fps": fps}


def graph_params(name: str) -> dict:
    """A node's params in the vehicle profile (graph.yaml's node params; the profile changes none of
    the perception nodes' but headland's inputs)."""
    data = yaml.safe_load((REPO / "graph.yaml").read_text())
    return dict(next(n for n in data["nodes"] if n["name"] == name).get("params") or {})


def per_frame_function(name: str, info):
    """The node's per-frame work as its node.py calls it, on (rgb, depth, stamp_ns)."""
    if name == "rows":
        from rowpilot.nodes.rows.detect import detect
        from rowpilot.geometry import Camera
        from rowpilot.nodes.rows.params import RowsParams

        p, cam = RowsParams(**graph_params("rows")), Camera.from_info(info)
        p.validate()
        return lambda rgb, depth, t: detect(cam, p, bgr=None, depth_mm=depth)
    if name == "bolls":
        import cv2

        from rowpilot.nodes.bolls.params import BollsParams
        from rowpilot.nodes.bolls.motion import make_orb
        from rowpilot.nodes.bolls.track import TrackState, step

        p = BollsParams(**graph_params("bolls"))
        cv2.setRNGSeed(p.seed)
        orb, st = make_orb(p), [TrackState.empty()]

        def run(rgb, depth, t):
            st[0], _ = step(st[0], rgb, depth, info, t, p, "bgr8", orb)
        return run
    if name == "edge":
        from rowpilot.geometry import cloud_from_depth
        from rowpilot.nodes.edge.params import EdgeParams
        from rowpilot.nodes.edge.track import EdgeTrack, step

        p = EdgeParams(**graph_params("edge"))
        tr = [EdgeTrack.empty(p)]

        def run(rgb, depth, t):
            tr[0], _ = step(tr[0], cloud_from_depth(depth, info, p.pixel_stride), p)
        return run
    if name == "headland":   # its detection (the node adds the tracking and turn planning)
        from rowpilot.nodes.headland.detect import Calib, detect
        from rowpilot.nodes.headland.params import HeadlandParams

        p, calib = HeadlandParams(**graph_params("headland")), Calib.from_info(info)
        return lambda rgb, depth, t: detect(rgb, depth, calib, p)
    raise SystemExit(f"--profile-node: one of rows, bolls, edge, headland, not {name!r}")


def profile_node(name: str, frames, top: int = 20) -> None:
    """cProfile of the node's per-frame function over the session's frames (3 first as a warm-up);
    its CPU time per frame (process time: what it costs whatever the machine's load)."""
    import cProfile
    import pstats

    run = per_frame_function(name, frames[0][3])
    for k in range(3):
        run(frames[k][1], frames[k][2], (k + 1) * 66_666_667)
    prof, cpu = cProfile.Profile(time.process_time), []   # CPU time: the machine's load does not inflate it
    for k in range(3, len(frames)):
        a = time.process_time()
        prof.enable()
        run(frames[k][1], frames[k][2], (k + 1) * 66_666_667)
        prof.disable()
        cpu.append(1e3 * (time.process_time() - a))
    print(f"\n{name} at {frames[0][1].shape[1]}x{frames[0][1].shape[0]}: {len(cpu)} frames, CPU per frame "
          f"p50 {pct(cpu, 50):.1f} ms, p99 {pct(cpu, 99):.1f} ms (under cProfile)")
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())   # every function's own time
    print(f"  where its CPU time goes (each function's own, share of {total:.2f} s):")
    for (file, line, fn), v in sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:top]:
        print(f"  {100 * v[2] / total:5.1f} %  {v[2] / len(cpu) * 1e3:7.2f} ms/frame  {v[1]:6d} calls  "
              f"{Path(file).name}:{line}({fn})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="measured seconds per rate")
    ap.add_argument("--warmup-s", type=float, default=5.0)
    ap.add_argument("--rates", type=float, nargs="+", default=[15.0, 30.0])
    ap.add_argument("--port", type=int, default=7650, help="the graph's hub port (a free one of yours)")
    ap.add_argument("--folder", default="/tmp/rowpilot-bench-graph", help="ptys, graph file, recording (emptied)")
    ap.add_argument("--session-s", type=float, default=10.0, help="simulated seconds in the cached session")
    ap.add_argument("--session-hz", type=float, default=15.0, help="the cached session's frame rate")
    ap.add_argument("--max-frames", type=int, default=150, help="frames of the session held in memory (looped)")
    ap.add_argument("--remake", action="store_true", help="make the cached session again")
    ap.add_argument("--profile-node", action="append", default=[], metavar="NODE",
                    help="instead of the runs: cProfile NODE's per-frame function (rows, bolls, edge, headland)")
    a = ap.parse_args(argv)
    folder = Path(a.folder)
    path = cache_dir() / f"graph-720p-{a.session_s:g}s-{a.session_hz:g}hz.mcap"
    if a.remake or not path.exists():
        make_session(path, a.session_s, a.session_hz, a.port + 1, folder / "session")
    frames, fixes = load_session(path, a.max_frames)
    print(f"session {path}: {len(frames)} frames {frames[0][1].shape[1]}x{frames[0][1].shape[0]} held, "
          f"{len(fixes)} fixes; load average {os.getloadavg()[0]:.2f}", flush=True)
    if a.profile_node:
        for name in a.profile_node:
            profile_node(name, frames[len(frames) // 3:len(frames) // 3 + 40])   # the rover under way
        return 0
    out = {}
    for rate in a.rates:
        res = run_graph(frames, fixes, rate, a.seconds, a.warmup_s, a.port, folder / f"run-{rate:g}hz")
        out[rate] = report(res, a.seconds)
    print("\nthe slowest frame node: " + ", ".join(f"{r:g} Hz {o['fps_min_node']} {o['fps_min']:.2f}/s"
                                                  for r, o in out.items()))

    def get(rate, k):
        return out[rate][k] if rate in out else float("nan")
    print(f"summary: fps_min_node_15hz={get(15.0, 'fps_min'):.2f} steer_p99_ms_15hz={get(15.0, 'steer_p99'):.1f} "
          f"fps_min_node_30hz={get(30.0, 'fps_min'):.2f} steer_p99_ms_30hz={get(30.0, 'steer_p99'):.1f} "
          f"cpu_cores_15hz={get(15.0, 'cpu'):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
