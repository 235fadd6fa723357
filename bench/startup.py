"""From `rowpilot launch graph.yaml` to a moving rover: how long, and where the time goes.

    python bench/startup.py [--launches 5] [--port 7571] [--folder /tmp/rowpilot-startup] [--set ...]

Launches the default graph (`rowpilot launch graph.yaml`, a hub port and a folder of its own for
the simulator's ptys, the recording and the monitor's picture, via --set) `--launches` times, one
after the other, and for each measures the wall time from the command to the first `steer/cmd` with
speed > 0 (the first motion). A Zenoh session of its own connects to the graph's hub and notes
when each node's first output arrives (camera frames are not subscribed to: a Zenoh subscriber
would make the cameras put Zenoh copies of them; the cameras' `info` goes out with each frame).
For the cameras it also reads the process's CPU seconds (/proc/PID/stat, every thread) when its
first frame's `info` arrives: what a camera spends before its first frame, which does not depend
on how loaded the machine is the way wall time does. Each launch is stopped at its first motion.

Prints one line per launch, then per node the median first-output time, then the load average, and
ends with `summary: first_motion_s=<median> camera_cpu_s=<median> front_camera_cpu_s=<median>
launches=<n> no_motion=<n>`.
"""
from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import msgspec

sys.path.insert(0, str(Path(__file__).resolve().parent))
from launched import REPO, cpu_s, hub_up, stop  # noqa: E402  (bench/launched.py)

CAMERAS = ("camera", "front_camera")


def graph_sets(port: int, folder: Path) -> list[str]:
    pty = folder / "pty"
    sets = [f"bus.hub=tcp/127.0.0.1:{port}", f"sim_steer.link={pty}/steer", f"sim_gnss.link={pty}/gnss",
            f"gnss.port={pty}/gnss", f"steer.port={pty}/steer", f"recorder.output={folder}/session.mcap",
            f"monitor.picture={folder}/view.png"]
    return [a for s in sets for a in ("--set", s)]


def launch_once(args, extra_sets: list[str]) -> dict:
    """One launch of the graph up to its first motion (or --timeout): the times in seconds after
    the command."""
    from rowpilot import messages
    from rowpilot.bus import open_session
    from rowpilot.keys import full_key
    from rowpilot.graph import load_graph
    from rowpilot.messages.common import LaunchStatus
    from rowpilot.messages.steer import SteerCmd

    folder = Path(args.folder)
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    sets = graph_sets(args.port, folder) + [a for s in extra_sets for a in ("--set", s)]
    graph = load_graph(str(REPO / args.graph), None, [sets[i + 1] for i in range(0, len(sets), 2)])
    result: dict = {"first": {}, "cpu": {}, "lines": [], "pids": {}}
    lock = threading.Lock()
    motion = threading.Event()
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "launch", args.graph, *sets,
                             "--duration", str(args.timeout + 30)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)

    def pump():
        for raw in iter(proc.stdout.readline, b""):
            line = raw.decode(errors="replace").rstrip()
            with lock:
                result["lines"].append((time.monotonic() - t0, line))
                if "nodes under" in line and "launch_cpu" not in result:
                    # the launcher has checked the graph and opened its hub: next it starts the nodes
                    result["launch_cpu"] = cpu_s(proc.pid)
                    result["launch_s"] = time.monotonic() - t0
    threading.Thread(target=pump, daemon=True).start()

    while not hub_up(args.port):
        if proc.poll() is not None or time.monotonic() - t0 > args.timeout:
            raise SystemExit(f"the launcher ended or its hub did not come up:\n"
                             + "\n".join(t for _, t in result["lines"][-30:]))
        time.sleep(0.02)
    session = open_session(graph.bus)
    subs = []

    def first(node: str, key: str):
        def on(sample):
            t = time.monotonic() - t0
            with lock:
                if node not in result["first"]:
                    result["first"][node] = t
                    pid = result["pids"].get(node)
                    if pid is not None:
                        result["cpu"][node] = cpu_s(pid)
            if key.endswith("/steer/cmd") and not motion.is_set():
                cmd = msgspec.json.decode(sample.payload.to_bytes(), type=SteerCmd)
                if cmd.speed_mps > 0:
                    with lock:
                        result["motion"] = t
                        result["cpu_at_motion"] = {n: cpu_s(pid) for n, pid in result["pids"].items()}
                        result["cpu_at_motion"]["launch"] = cpu_s(proc.pid)
                    motion.set()
        return on

    def on_status(sample):
        st = msgspec.json.decode(sample.payload.to_bytes(), type=LaunchStatus)
        with lock:
            for p in st.nodes:
                if p.pid is not None:
                    result["pids"][p.name] = p.pid

    subs.append(session.declare_subscriber(full_key(graph.namespace, "launch/status"), on_status))
    for d in graph.nodes:
        for key in d.outputs.values():
            relative = key[len(graph.namespace) + 1:]
            if messages.KEY_TYPES.get(relative) == "Frame" or relative.rsplit("/", 1)[-1] in ("rgb", "depth", "left", "right"):
                continue
            subs.append(session.declare_subscriber(key, first(d.name, key)))
    motion.wait(max(0.0, args.timeout - (time.monotonic() - t0)))
    for s in subs:
        s.undeclare()
    session.close()
    stop(proc, wait_s=15)
    return result


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--graph", default="graph.yaml")
    ap.add_argument("--launches", type=int, default=5)
    ap.add_argument("--port", type=int, default=7571, help="the graph's hub port (a free one of yours)")
    ap.add_argument("--folder", default="/tmp/rowpilot-startup", help="ptys, recording, picture (emptied)")
    ap.add_argument("--timeout", type=float, default=90.0, help="give up on a launch after S seconds")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    ap.add_argument("--log", action="store_true", help="print each launch's launcher output, timed")
    a = ap.parse_args(argv)
    runs = []
    for i in range(a.launches):
        load = os.getloadavg()[0]
        r = launch_once(a, a.set)
        r["load"] = load
        runs.append(r)
        cpu = " ".join(f"{n}_cpu={r['cpu'][n]:.2f}s" for n in CAMERAS if r["cpu"].get(n) is not None)
        cams = " ".join(f"{n}={r['first'][n]:.2f}s" for n in CAMERAS if n in r["first"])
        print(f"launch {i + 1}: first motion {r.get('motion', float('nan')):.2f} s; first frame {cams}; {cpu}; "
              f"load {load:.1f}", flush=True)
        if a.log:
            for t, line in r["lines"]:
                print(f"  {t:6.2f} {line}")
    names = sorted({n for r in runs for n in r["first"]}, key=lambda n: statistics.median(
        [r["first"][n] for r in runs if n in r["first"]]))
    print("first output of each node, s after the command (median over launches):")
    for n in names:
        ts = [r["first"][n] for r in runs if n in r["first"]]
        print(f"  {n:<14} {statistics.median(ts):6.2f}   ({', '.join(f'{t:.2f}' for t in ts)})")
    print("CPU seconds of each process up to its first output (median; load-independent but for cache effects):")
    firsts = collections.defaultdict(list)
    for r in runs:
        for n, c in r["cpu"].items():
            if c is not None:
                firsts[n].append(c)
    for n in sorted(firsts, key=lambda n: -statistics.median(firsts[n])):
        print(f"  {n:<14} {statistics.median(firsts[n]):6.2f}")
    ls = [r["launch_cpu"] for r in runs if r.get("launch_cpu") is not None]
    if ls:
        print(f"  launcher before it starts the nodes: {statistics.median(ls):.2f} CPU s, "
              f"{statistics.median([r['launch_s'] for r in runs if 'launch_s' in r]):.2f} s wall")
    print("CPU seconds of each process up to the first motion (median over launches):")
    cpus = collections.defaultdict(list)
    for r in runs:
        for n, c in (r.get("cpu_at_motion") or {}).items():
            if c is not None:
                cpus[n].append(c)
    for n in sorted(cpus, key=lambda n: -statistics.median(cpus[n])):
        print(f"  {n:<14} {statistics.median(cpus[n]):6.2f}")
    total = [sum(c for c in (r.get("cpu_at_motion") or {}).values() if c is not None) for r in runs if "motion" in r]
    if total:
        print(f"  {'all':<14} {statistics.median(total):6.2f}")
    hung = sorted({m.group(1) for r in runs for _, line in r["lines"] for m in [re.search(r"\] (\w+): hung", line)] if m})
    print(f"nodes shown hung during start-up: {', '.join(hung) or 'none'}")
    motions = [r["motion"] for r in runs if "motion" in r]

    def med(xs):
        return statistics.median(xs) if xs else float("nan")
    cpu = {n: med([r["cpu"][n] for r in runs if r["cpu"].get(n) is not None]) for n in CAMERAS}
    loads = ", ".join(f"{r['load']:.1f}" for r in runs)
    print(f"load average (1 min) at each launch: {loads}")
    print(f"summary: first_motion_s={med(motions):.2f} camera_cpu_s={cpu['camera']:.2f} "
          f"front_camera_cpu_s={cpu['front_camera']:.2f} launches={len(runs)} no_motion={len(runs) - len(motions)}")
    return 0 if motions else 1


if __name__ == "__main__":
    sys.exit(main())
