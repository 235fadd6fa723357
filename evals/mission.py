"""`rowpilot eval mission`: launch the graph on a simulated field, drive it end to end, score the recording.

    rowpilot eval mission [--profile P] [--seed N] [--difficulty default|hard] [--passes K]
                          [--timeout-s T] [--port PORT] [--out DIR] [--set NODE.PARAM=VALUE ...]

The real launcher (`rowpilot launch graph.yaml`: every node its own process, the bus, the recorder)
runs the graph with, on every simulator driver, the field of --seed / --difficulty (its rows end in
headlands at x = 0 and x = row_length_m), the rover starting on the field's first pass (the lane
between rows 0 and 1, the field widened to 2K rows when it has fewer), the pilot planned for K passes
(`passes`), the headland node turning alternately left and right (`turn: alternate-left`, so the
passes step across the field) and the field's own row spacing on the fuser, the rows and the
headland node (an operator sets the planter's spacing). The mission has its own hub port and its own
folder for the simulator's pty links, the recording and the monitor's picture, so two missions run
side by side; it refuses to start while something else listens on that port or another mission holds
that folder.

It waits on the bus until the pilot says the field is done (a `steer/cmd` with reason "done": the
last pass's row end) or the timeout, stops the graph with SIGINT (the recorder closes its file),
and runs `eval session` on the recording. Exit 0 when the field was done, 1 at the timeout (the
figures so far are printed all the same), 2 when it could not start.
"""
from __future__ import annotations

import argparse
import fcntl
import glob
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

SIM_DRIVERS = ("rowpilot.drivers.sim_steer", "rowpilot.drivers.sim_gnss", "rowpilot.drivers.sim_camera")


def port_in_use(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex((host, port)) == 0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def mission_sets(graph_path: str, profile: str | None, seed: int, difficulty: str, passes: int, out: Path,
                 port: int, field_overrides: dict) -> tuple[list[str], dict]:
    """The --set overrides that put the graph on the mission's field, ports and folder; and the field
    spec ({kind, seed, difficulty, crop, overrides, start_offset_m})."""
    from rowpilot.evals.session import pass_geometry
    from rowpilot.graph import load_graph
    from rowpilot.sim.world import field_from

    g = load_graph(graph_path, profile)
    names = {n.name: n for n in g.nodes}
    sims = [n for n in g.nodes if (n.run or "") in SIM_DRIVERS]
    steer = next((n for n in sims if n.run == "rowpilot.drivers.sim_steer"), None)
    if steer is None:
        raise SystemExit(f"eval mission: {graph_path} (profile {profile or 'default'}) has no sim_steer node: "
                         "a mission needs the simulator")
    kind, crop = steer.params.get("kind", "cotton"), steer.params.get("crop", "")
    overrides = {**(steer.params.get("field") or {}), **field_overrides}
    fld = field_from(kind, seed, difficulty, crop, overrides)
    if fld.row_y0_m.size and fld.row_y0_m.size < 2 * passes:
        overrides["n_rows"] = 2 * passes   # room for every pass, two rows each
        fld = field_from(kind, seed, difficulty, crop, overrides)
    spacing = float(fld.params.row_spacing_m)
    lane_ys, lane_spacing, pass_step = pass_geometry(fld)
    start_offset = float(lane_ys[0]) if lane_ys.size else 0.0
    sets = [f"bus.hub=tcp/127.0.0.1:{port}"]
    for n in sims:
        sets += [f"{n.name}.seed={seed}", f"{n.name}.difficulty={difficulty}",
                 f"{n.name}.field={json.dumps(overrides)}"]
    sets.append(f"{steer.name}.start_offset_m={start_offset}")
    links = {"rowpilot.drivers.sim_steer": ("steer", "rowpilot.drivers.steer"),
             "rowpilot.drivers.sim_gnss": ("gnss", "rowpilot.drivers.gnss")}
    for n in sims:
        if n.run in links:
            link = str(out / "pty" / links[n.run][0])
            sets.append(f"{n.name}.link={link}")
            for reader in g.nodes:   # the real driver that reads this pty
                if reader.run == links[n.run][1]:
                    sets.append(f"{reader.name}.port={link}")
    for n in g.nodes:
        if n.run == "rowpilot.recorder":
            sets.append(f"{n.name}.output={out / 'session.mcap'}")
        elif n.run == "rowpilot.drivers.monitor":
            sets.append(f"{n.name}.picture={out / 'view.png'}")
    if "pilot" in names:
        sets.append(f"pilot.passes={passes}")
    if "headland" in names and kind != "harvest":
        sets += ["headland.turn=alternate-left", f"headland.row_spacing_m={pass_step}"]
    if "fuser" in names and kind != "harvest":
        sets.append(f"fuser.row_spacing_m={lane_spacing}")
    if "rows" in names and "expected_spacing_m" in (names["rows"].params or {}):
        sets.append(f"rows.expected_spacing_m={spacing}")
    spec = {"kind": kind, "seed": seed, "difficulty": difficulty, "crop": crop, "overrides": overrides,
            "start_offset_m": start_offset, "row_spacing_m": spacing}
    return sets, spec


class CmdWatch:
    """The pilot's commands on the bus: the latest, and whether it has said "done"."""

    def __init__(self, hub: str, namespace: str):
        from rowpilot.bus import BusConfig, open_session
        from rowpilot.keys import full_key

        self.latest, self.done = None, threading.Event()
        self.session = open_session(BusConfig(hub=hub))
        self.sub = self.session.declare_subscriber(full_key(namespace, "steer/cmd"), self._on)

    def _on(self, sample) -> None:
        try:
            d = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        self.latest = d
        if d.get("reason") == "done":
            self.done.set()

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def run(a) -> int:
    from rowpilot.evals import session

    port = a.port or free_port()
    out = Path(a.out or f"out/mission-{a.profile or 'default'}-seed{a.seed}-{a.difficulty}-{port}").resolve()
    if port_in_use(port):
        print(f"eval mission: something already listens on 127.0.0.1:{port} (another graph?); "
              f"choose another --port", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    lock = open(out / "mission.lock", "w")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        print(f"eval mission: another mission runs in {out} (its pty links and recording); "
              f"choose another --out", file=sys.stderr)
        return 2
    for old in glob.glob(str(out / "session*.mcap")):
        os.unlink(old)
    field_overrides = {}
    if a.row_length_m:
        field_overrides["row_length_m"] = a.row_length_m
    if a.n_rows:
        field_overrides["n_rows"] = a.n_rows
    sets, spec = mission_sets(a.graph, a.profile, a.seed, a.difficulty, a.passes, out, port, field_overrides)
    sets += a.set
    cmd = [sys.executable, "-m", "rowpilot.cli", "launch", a.graph] + (["--profile", a.profile] if a.profile else [])
    for s in sets:
        cmd += ["--set", s]
    print(f"mission: {spec['kind']} seed {a.seed} ({a.difficulty}), {a.passes} passes, rows "
          f"{spec['row_spacing_m']:.3f} m apart, start lane {spec['start_offset_m']:+.3f} m; hub port {port}; "
          f"folder {out}; timeout {a.timeout_s:.0f} s", flush=True)
    log = open(out / "launch.log", "wb")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
    watch = None
    t0 = time.monotonic()
    finished, interrupted = False, False
    try:
        deadline = t0 + a.timeout_s
        next_note = t0 + 20.0
        while time.monotonic() < deadline and proc.poll() is None:
            if watch is None and port_in_use(port):
                watch = CmdWatch(f"tcp/127.0.0.1:{port}", "rover/1")
            if watch is not None and watch.done.wait(0.5):
                finished = True
                break
            if watch is None:
                time.sleep(0.1)
            if time.monotonic() >= next_note:
                c = watch.latest if watch else None
                print(f"  {time.monotonic() - t0:5.0f} s: " + (f"pilot {c.get('mode')} ({c.get('reason')}), "
                      f"turns {c.get('turns')}" if c else "no command yet"), flush=True)
                next_note += 20.0
    except KeyboardInterrupt:
        interrupted = True
    try:
        why = ("interrupted" if interrupted else "the field is done" if finished else
               f"the graph exited ({proc.returncode})" if proc.poll() is not None else f"timeout ({a.timeout_s:.0f} s)")
        print(f"mission: {why} after {time.monotonic() - t0:.0f} s; stopping the graph", flush=True)
    finally:  # Ctrl-C included: the graph stops cleanly and the figures so far are printed
        if watch is not None:
            watch.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
        log.close()
    files = sorted(glob.glob(str(out / "session*.mcap")))
    if not files:
        print(f"eval mission: no recording in {out} (launch.log says why)", file=sys.stderr)
        print((out / "launch.log").read_text(errors="replace")[-3000:], file=sys.stderr)
        return 2
    res = session.score(session.load(files), passes_planned=a.passes, side=1)
    return 0 if finished and res["passes_done"] == a.passes else 1


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval mission", description=__doc__.splitlines()[0])
    ap.add_argument("--graph", default="graph.yaml")
    ap.add_argument("--profile", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", choices=("default", "hard"), default="default")
    ap.add_argument("--passes", type=int, default=4)
    ap.add_argument("--timeout-s", type=float, default=900.0, help="wall seconds before the mission is given up")
    ap.add_argument("--port", type=int, default=0, help="the graph's hub port (default: a free one)")
    ap.add_argument("--out", default=None, help="folder for the recording, pty links and picture")
    ap.add_argument("--row-length-m", type=float, default=None, help="shorter rows (a quick mission)")
    ap.add_argument("--n-rows", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    a = ap.parse_args(argv)
    # a kill (SIGTERM) stops the graph as Ctrl-C does: it runs in a session of its own and would live on
    signal.signal(signal.SIGTERM, _interrupt)
    return run(a)
