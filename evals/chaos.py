"""`rowpilot eval chaos`: the default graph under every fault of issue 20, each one measured.

    rowpilot eval chaos [--seed N] [--graph graph.yaml] [--port PORT] [--dir DIR] [--nofault-s S]
                        [--settle-s S] [--pilot-kills K] [--only NAME ...]

The real launcher runs the graph (every node its own process) on a private hub port, with the
simulator's pty links, the recording and the monitor's picture in a folder of its own, and rows long
enough (400 m) that no headland turn falls inside the run. It waits until the rover drives, counts the
steer watchdog's trips over `--nofault-s` seconds of fault-free driving, then injects one fault at a
time and watches `--settle-s` seconds after it:

- bad messages put on the graph's own keys: garbage bytes, broken JSON, a valid message of another
  type (a `Health` labelled `application/json;Health`) on steer/cmd, state, gnss/fix and camera/info,
  a `RowsMsg` with centre_offset_m 1e308, a `CameraInfo` of width 0, a `Fix` at latitude 1000°, a
  50 MB put, once with Zenoh's default congestion control (dropped by Zenoh inside this process
  when its fragments do not leave in 50 ms: no node can see it) and once blocking (the nodes refuse
  it by its size, `refused_oversized`) (the order among them is drawn from --seed);
- every node killed in turn (SIGKILL), the pilot `--pilot-kills` times, the recorder;
- at the end the launcher SIGKILLed (every node must go), the graph launched again, and SIGINT.

For each: crashes (restarts of nodes the fault did not kill, read from `launch/status`), time back
(a killed node running again), time to stop bytes (after a pilot kill: sim time from the last
command, the later of its stamp and this process's clock on its arrival, to the first pose whose
steering frame says steer off, i.e. the bytes the simulated module read), the worst true cross-track error after it (`sim/truth` centre_offset_m), errors counted by
nodes (what refused it), and for the recorder kills the seconds of recording lost (the killed file
recovered, its last log time against the kill). A table, then
`summary: faults=.. survived=.. node_crashes=.. worst_xte_cm=.. watchdog_trips_nofault=..
recorder_lost_s_max=.. stop_ms_p99=..`. A fault is survived when no node it did not kill crashed
and the rover drives again (fresh steer-on commands) within the window.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgspec

ROW_LENGTH_M = 400.0
SIM_FIELD_NODES = ("sim_steer", "sim_gnss", "camera", "front_camera")


@dataclass
class Result:
    name: str
    kind: str  # "input" | "kill" | "launcher"
    target: str | None = None
    crashes: int = 0
    crashed: list[str] = field(default_factory=list)
    back_s: float | None = None
    stop_ms: float | None = None
    stop_wall_ms: float | None = None
    worst_xte_cm: float | None = None
    refused_by: str = ""
    lost_s: float | None = None
    driving: bool = False
    note: str = ""

    @property
    def survived(self) -> bool:
        return self.crashes == 0 and self.driving


class Watch:
    """A Zenoh session on the graph's hub that keeps what the measurements need."""

    def __init__(self, hub: str, ns: str):
        from rowpilot.bus import BusConfig, open_session
        from rowpilot.messages.common import Clock, Health, LaunchStatus
        from rowpilot.messages.sim import SimPose, Truth
        from rowpilot.messages.steer import SteerCmd, SteerStatus

        self.ns = ns
        self.session = open_session(BusConfig(hub=hub))
        self.lock = threading.Lock()
        self.clock_ns = 0
        # (wall, sim time of the command, steer_on); its sim time: the later of its own stamp (the
        # pilot's clock when it made it) and this process's clock when it arrived, both no later
        # than the steer driver got it (this process's clock alone lagged on a loaded machine)
        self.cmds: list[tuple[float, int, bool]] = []
        self.poses: list[tuple[float, int, bool]] = []  # (wall, stamp_ns, steer_on)
        self.truth: list[tuple[float, float]] = []  # (wall, |centre_offset_m|)
        self.health: dict[str, object] = {}
        self.status = None
        self.latest: dict[str, bytes] = {}  # the newest good payload per key (to make bad ones from)
        self.steer_status = None
        dec = {k: msgspec.json.Decoder(t) for k, t in (("clock", Clock), ("pose", SimPose), ("truth", Truth),
                                                       ("cmd", SteerCmd), ("health", Health),
                                                       ("status", LaunchStatus), ("steer", SteerStatus))}
        self._subs = []

        def sub(key, fn):
            def cb(sample, fn=fn):
                try:
                    fn(sample.payload.to_bytes())
                except (msgspec.DecodeError, msgspec.ValidationError):
                    pass  # our own faults pass by here too
            self._subs.append(self.session.declare_subscriber(f"{ns}/{key}", cb))

        def on_clock(b):
            self.clock_ns = dec["clock"].decode(b).stamp_ns

        def on_cmd(b):
            c = dec["cmd"].decode(b)
            with self.lock:
                self.cmds.append((time.monotonic(), max(self.clock_ns, c.stamp_ns), c.steer_on))

        def on_pose(b):
            p = dec["pose"].decode(b)
            with self.lock:
                self.poses.append((time.monotonic(), p.stamp_ns, p.steer_on))

        def on_truth(b):
            t = dec["truth"].decode(b)
            if t.centre_offset_m is not None:
                with self.lock:
                    self.truth.append((time.monotonic(), abs(t.centre_offset_m)))

        def on_health(b):
            h = dec["health"].decode(b)
            self.health[h.node] = h

        def on_status(b):
            self.status = dec["status"].decode(b)

        def keep(key):
            def f(b):
                self.latest[key] = b
            return f

        sub("clock", on_clock)
        sub("steer/cmd", on_cmd)
        sub("sim/pose", on_pose)
        sub("sim/truth", on_truth)
        sub("node/*/health", on_health)
        sub("launch/status", on_status)
        for k in ("rows", "gnss/fix", "camera/info", "state"):
            sub(k, keep(k))

    def put(self, key: str, payload: bytes, encoding: str, block: bool = False) -> None:
        import zenoh

        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.session.put(f"{self.ns}/{key}", payload, encoding=encoding, congestion_control=cc)

    def procs(self) -> dict:
        st = self.status
        return {p.name: p for p in st.nodes} if st is not None else {}

    def restarts(self) -> dict[str, int]:
        return {n: p.restarts for n, p in self.procs().items()}

    def errors(self) -> dict[str, int]:
        return {n: h.errors for n, h in self.health.items()}

    def trips(self) -> int:
        h = self.health.get("steer")
        return h.counters.get("watchdog_trips", 0) if h is not None else 0

    def driving_since(self, t: float, sim_s: float = 0.0) -> bool:
        """A steer-on command arrived after wall time t (and within the last sim_s of sim time)."""
        with self.lock:
            return any(w >= t and on and (not sim_s or c >= self.clock_ns - sim_s * 1e9)
                       for w, c, on in self.cmds[-50:])

    def worst_xte_since(self, t: float) -> float | None:
        with self.lock:
            v = [x for w, x in self.truth if w >= t]
        return max(v) if v else None

    def close(self):
        for s in self._subs:
            s.undeclare()
        self.session.close()


def launch(graph: str, sets: list[str], log: Path) -> subprocess.Popen:
    out = open(log, "ab")
    p = subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "launch", graph, *sets], stdout=out,
                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    out.close()
    return p


def wait(pred, timeout_s: float, step_s: float = 0.05) -> float | None:
    """Seconds until pred() held, None at the timeout."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return time.monotonic() - t0
        time.sleep(step_s)
    return None


def bad_inputs(w: Watch) -> list[tuple[str, list[tuple[str, bytes, str]]]]:
    """(name, [(key, payload, encoding), ...]) for every bad-message fault of issue 20."""
    from rowpilot.messages import encode
    from rowpilot.messages.common import Health

    health = encode(Health(stamp_ns=w.clock_ns, seq=1, node="chaos", state="running", pid=1, rate_hz=0.0,
                           received=0, processed=0, dropped=0, errors=0))

    def changed(key: str, type_name: str, **fields) -> bytes:
        d = json.loads(w.latest[key])
        d.update(fields, seq=d.get("seq", 0) + 1)
        return json.dumps(d).encode()  # 1e308 stays a JSON number (finite, absurd)

    js = "application/json;"
    out = [("garbage bytes on every key", [(k, b"\xff\x00garbage\x81", "application/octet-stream")
                                           for k in ("steer/cmd", "state", "gnss/fix", "rows", "camera/info")]),
           ("broken JSON on every key", [(k, b'{"stamp_ns": 1, "seq": ', js + t)
                                         for k, t in (("steer/cmd", "SteerCmd"), ("state", "State"),
                                                      ("gnss/fix", "Fix"), ("rows", "RowsMsg"))])]
    for key in ("steer/cmd", "state", "gnss/fix", "camera/info"):
        out.append((f"Health labelled as its type on {key}", [(key, health, js + "Health")]))
    if "rows" in w.latest:
        out.append(("rows centre_offset_m 1e308", [("rows", changed("rows", "RowsMsg", centre_offset_m=1e308), js + "RowsMsg")]))
    if "camera/info" in w.latest:
        out.append(("camera/info width 0", [("camera/info", changed("camera/info", "CameraInfo", width=0), js + "CameraInfo")]))
    if "gnss/fix" in w.latest:
        out.append(("gnss/fix lat 1000 deg", [("gnss/fix", changed("gnss/fix", "Fix", lat_deg=1000.0), js + "Fix")]))
    big = b'{"pad": "' + b"x" * (50 << 20) + b'"}'
    # Zenoh's default put (congestion control drop) loses a message this big inside the putting
    # process whenever its fragments do not leave within 50 ms: nothing anywhere else can count that
    # one (a partial chain of fragments reaches the nodes and is discarded without a word). A
    # blocking put arrives whole: the nodes refuse it by its size (refused_oversized)
    out.append(("50 MB put on rows", [("rows", big, js + "RowsMsg")]))
    out.append(("50 MB blocking put on rows", [("rows", big, js + "RowsMsg", "block")]))
    return out


def stop_after_pilot_kill(w: Watch, t_kill: float, timeout_s: float) -> tuple[float | None, float | None]:
    """(sim ms, wall ms) from the last command before the pilot's replacement to the first pose that
    read a steer-off frame after it."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with w.lock:
            before = [c for c in w.cmds if c[0] <= t_kill + 0.05]
            last = before[-1] if before else None
            offs = [p for p in w.poses if last is not None and p[0] > last[0] and not p[2]]
        if last is not None and offs:
            return (offs[0][1] - last[1]) / 1e6, (offs[0][0] - last[0]) * 1e3
        time.sleep(0.05)
    return None, None


def recorder_lost_s(files: list[str], t_wall_ns: int) -> float | None:
    """Seconds between `t_wall_ns` and the last log time that survived in the file open then."""
    from rowpilot.recorder.recover import recover

    best = None
    for f in files:
        try:
            r = recover(f, f + ".chaos-recovered.mcap")
        except Exception:  # noqa: BLE001 -- a file that cannot be read at all lost everything
            continue
        finally:
            Path(f + ".chaos-recovered.mcap").unlink(missing_ok=True)
        if r.start_ns <= t_wall_ns + 1e9 and (best is None or r.end_ns > best):
            best = r.end_ns
    return None if best is None else max(0.0, (t_wall_ns - best) / 1e9)


def run(a) -> int:
    from rowpilot.evals.mission import free_port, port_in_use

    port = a.port or free_port()
    if port_in_use(port):
        print(f"eval chaos: port {port} is in use", file=sys.stderr)
        return 2
    folder = Path(a.dir or tempfile.mkdtemp(prefix="rowpilot-chaos-"))
    folder.mkdir(parents=True, exist_ok=True)
    hub = f"tcp/127.0.0.1:{port}"
    fld = "{row_length_m: %g}" % ROW_LENGTH_M
    sets = ["--set", f"bus.hub={hub}",
            "--set", f"sim_steer.link={folder}/pty/steer", "--set", f"steer.port={folder}/pty/steer",
            "--set", f"sim_gnss.link={folder}/pty/gnss", "--set", f"gnss.port={folder}/pty/gnss",
            "--set", f"recorder.output={folder}/session.mcap", "--set", f"monitor.picture={folder}/view.png"]
    for n in SIM_FIELD_NODES:
        sets += ["--set", f"{n}.field={fld}"]
    for s in a.set:
        sets += ["--set", s]
    log = folder / "launch.log"
    rng = random.Random(a.seed)
    print(f"eval chaos: seed {a.seed}, hub {hub}, folder {folder}, load {os.getloadavg()[0]:.1f}", flush=True)
    proc = launch(a.graph, sets, log)
    w = Watch(hub, "rover/1")
    results: list[Result] = []
    nofault = {"trips": None, "s": 0.0}
    try:
        t = wait(lambda: w.driving_since(0) and len(w.truth) > 3 and {"rows", "gnss/fix", "camera/info"} <= set(w.latest), a.start_timeout_s)
        if t is None:
            print(f"eval chaos: the rover did not start driving within {a.start_timeout_s:g} s (see {log})")
            return 2
        print(f"driving {t:.1f} s after launch", flush=True)

        # fault-free driving: the watchdog must not trip
        t0, trips0 = time.monotonic(), w.trips()
        c0 = w.clock_ns
        while time.monotonic() - t0 < a.nofault_s:
            time.sleep(1.0)
        nofault = {"trips": w.trips() - trips0, "s": time.monotonic() - t0, "sim_s": (w.clock_ns - c0) / 1e9,
                   "xte": w.worst_xte_since(t0)}
        print(f"fault-free: {nofault['trips']} watchdog trips in {nofault['s']:.0f} s wall "
              f"({nofault['sim_s']:.0f} s sim), worst true xte {100 * (nofault['xte'] or 0):.1f} cm", flush=True)

        inputs = bad_inputs(w)
        rng.shuffle(inputs)
        names = [p.name for p in w.status.nodes]
        # the world (sim_steer) last: a restarted one goes on from where it was (its <link>.world,
        # drivers/sim_steer/README.md), but if that failed every driven clock would stand still
        kills = [n for n in names if n != "sim_steer"] + ["pilot"] * max(0, a.pilot_kills - 1)
        kills += [n for n in names if n == "sim_steer"]
        plan = [("input", n, puts) for n, puts in inputs] + [("kill", n, None) for n in kills]
        if a.only:
            plan = [p for p in plan if any(o in p[1] for o in a.only)]
        for kind, name, puts in plan:
            results.append(one_fault(w, kind, name, puts, a, folder))
            r = results[-1]
            print(f"  {r.name}: crashes {r.crashes} {r.crashed or ''} back {r.back_s} stop {r.stop_ms} "
                  f"xte {r.worst_xte_cm} refused by {r.refused_by or '-'} {r.note}", flush=True)

        if not a.only or any("launcher" in o for o in a.only):
            results.append(kill_launcher(w, proc, folder, a))
            proc = launch(a.graph, sets, log)
            t_re = time.monotonic()
            if wait(lambda: w.driving_since(t_re), a.start_timeout_s) is None:
                results[-1].note += "; the relaunch did not drive"
            results.append(sigint_launcher(w, proc, folder))
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
        w.close()
    report(results, nofault, folder)
    return 0


def one_fault(w: Watch, kind: str, name: str, puts, a, folder: Path) -> Result:
    r = Result(name=name if kind == "input" else f"kill -9 {name}", kind=kind, target=None if kind == "input" else name)
    restarts0, errors0 = w.restarts(), w.errors()
    files0 = sorted(str(p) for p in folder.glob("session*.mcap"))
    t0 = time.monotonic()
    if kind == "input":
        for key, payload, enc, *how in puts:
            try:
                w.put(key, payload, enc, block="block" in how)
            except Exception as e:  # noqa: BLE001 -- a put Zenoh refuses is part of the answer
                r.note = f"put refused: {type(e).__name__}: {e}"
    else:
        p = w.procs().get(name)
        if p is None or p.pid is None:
            r.note = "not running"
            return r
        t_wall_ns = time.time_ns()
        os.kill(p.pid, signal.SIGKILL)
        old = p.pid
        back = wait(lambda: (q := w.procs().get(name)) is not None and q.pid not in (None, old)
                    and not q.state.startswith(("restarting", "starting", "failed", "gave-up", "exited", "unresponsive")),
                    a.settle_s * 3)
        r.back_s = None if back is None else round(back, 2)
        if name == "pilot":
            sim_ms, wall_ms = stop_after_pilot_kill(w, t0, 5.0)
            r.stop_ms = None if sim_ms is None else round(sim_ms)
            r.stop_wall_ms = None if wall_ms is None else round(wall_ms)
        if name == "recorder":
            r.lost_s = recorder_lost_s(files0, t_wall_ns)
    # watch settle_s of wall time and at least settle_sim_s of sim time (the world may run at a
    # fraction of real time on a loaded machine), at most 4 x settle_s
    c0 = w.clock_ns
    while time.monotonic() < t0 + a.settle_s or (w.clock_ns - c0 < a.settle_sim_s * 1e9
                                                 and time.monotonic() < t0 + 4 * a.settle_s):
        time.sleep(0.2)
    r.driving = w.driving_since(t0, sim_s=1.0)
    restarts1 = w.restarts()
    for n, k in restarts1.items():
        if n != r.target and k > restarts0.get(n, 0):
            r.crashes += k - restarts0.get(n, 0)
            r.crashed.append(n)
    for n, q in w.procs().items():
        if n != r.target and q.state in ("gave-up", "failed") and n not in r.crashed:
            r.crashes += 1
            r.crashed.append(f"{n} ({q.state})")
    errs = w.errors()
    r.refused_by = " ".join(f"{n}+{v - errors0.get(n, 0)}" for n, v in sorted(errs.items()) if v > errors0.get(n, 0))
    x = w.worst_xte_since(t0)
    r.worst_xte_cm = None if x is None else round(100 * x, 1)
    return r


def _node_pids(status) -> list[int]:
    return [p.pid for p in status.nodes if p.pid] if status is not None else []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie (reaped by nobody yet) is gone for our purpose
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def kill_launcher(w: Watch, proc: subprocess.Popen, folder: Path, a) -> Result:
    r = Result(name="kill -9 launcher", kind="launcher", target="*")
    pids = _node_pids(w.status)
    files0 = sorted(str(p) for p in folder.glob("session*.mcap"))
    t_ns, t0 = time.time_ns(), time.monotonic()
    proc.kill()
    proc.wait()
    gone = wait(lambda: not any(_alive(p) for p in pids), 15.0)
    r.back_s = None if gone is None else round(gone, 2)
    r.note = "all nodes gone" if gone is not None else f"left: {[p for p in pids if _alive(p)]}"
    r.driving = gone is not None  # survived: nothing outlived it
    time.sleep(0.5)
    r.lost_s = recorder_lost_s(files0, t_ns)
    del t0
    return r


def sigint_launcher(w: Watch, proc: subprocess.Popen, folder: Path) -> Result:
    r = Result(name="SIGINT launcher", kind="launcher", target="*")
    pids = _node_pids(w.status)
    files0 = sorted(str(p) for p in folder.glob("session*.mcap"))
    t_ns, t0 = time.time_ns(), time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(15)
    except subprocess.TimeoutExpired:
        rc = None
    gone = wait(lambda: not any(_alive(p) for p in pids), 10.0)
    r.back_s = round(time.monotonic() - t0, 2)
    r.note = f"launcher exit {rc}" + ("" if gone is not None else f", left: {[p for p in pids if _alive(p)]}")
    r.driving = gone is not None and rc == 0
    r.lost_s = recorder_lost_s(files0, t_ns)
    return r


def _fmt(v) -> str:
    return "-" if v is None or v == "" else str(v)


def report(results: list[Result], nofault: dict, folder: Path) -> None:
    import statistics

    print()
    print(f"| fault | survived | crashes | back s | stop ms (sim/wall) | worst xte cm | recording lost s | refused by | note |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        stop = "-" if r.stop_ms is None else f"{r.stop_ms}/{r.stop_wall_ms}"
        print(f"| {r.name} | {'yes' if r.survived else 'NO'} | {r.crashes}{' ' + ','.join(r.crashed) if r.crashed else ''} "
              f"| {_fmt(r.back_s)} | {stop} | {_fmt(r.worst_xte_cm)} | {_fmt(None if r.lost_s is None else round(r.lost_s, 2))} "
              f"| {_fmt(r.refused_by)} | {_fmt(r.note)} |")
    stops = sorted(r.stop_ms for r in results if r.stop_ms is not None)
    p99 = stops[min(len(stops) - 1, int(round(0.99 * (len(stops) - 1))))] if stops else None
    xtes = [r.worst_xte_cm for r in results if r.worst_xte_cm is not None]
    lost = [r.lost_s for r in results if r.lost_s is not None]
    print(f"recording and log: {folder}")
    print(f"summary: faults={len(results)} survived={sum(r.survived for r in results)} "
          f"node_crashes={sum(r.crashes for r in results)} worst_xte_cm={max(xtes) if xtes else '-'} "
          f"watchdog_trips_nofault={_fmt(nofault.get('trips'))} "
          f"recorder_lost_s_max={round(max(lost), 2) if lost else '-'} stop_ms_p99={_fmt(p99)}"
          + (f" stop_ms_median={statistics.median(stops):.0f}" if stops else ""))


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval chaos", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="order of the bad-message faults")
    ap.add_argument("--graph", default="graph.yaml")
    ap.add_argument("--port", type=int, default=0, help="hub port (default: a free one)")
    ap.add_argument("--dir", default="", help="folder for pty links, recording, picture, log (default: a new temp one)")
    ap.add_argument("--nofault-s", type=float, default=60.0, help="fault-free driving watched for watchdog trips (the issue: 600)")
    ap.add_argument("--settle-s", type=float, default=8.0, help="seconds watched after each fault")
    ap.add_argument("--settle-sim-s", type=float, default=2.0, help="... and at least this much sim time")
    ap.add_argument("--pilot-kills", type=int, default=3, help="pilot kills (stop_ms_p99 is over these)")
    ap.add_argument("--start-timeout-s", type=float, default=180.0)
    ap.add_argument("--only", nargs="*", default=[], help="only faults whose name contains one of these")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    return run(ap.parse_args(argv))
