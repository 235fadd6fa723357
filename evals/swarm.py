"""`rowpilot eval swarm [--seed N]`: rovers on one field through a router, the router killed for 10 s.

Each rover is its own graph (rowpilot.evals.scenes.swarm: sim_steer, sim_gnss, gnss and steer drivers
over ptys, fuser, pilot; no camera, to fit 2 cores) launched as its own `rowpilot launch` process
tree, namespace `rover/<k>`, on its own pass two rows from the next. All of them connect to one
`rowpilot router` (TLS, user/password, access control; `--insecure`: plain tcp, no login) and a base
station (rowpilot.swarm.base.BaseStation) watches them through it.

When every rover is `--kill-at` metres into its pass the router is killed (SIGKILL) for `--outage`
seconds and started again on the same port. The truth (sim/pose) is read on each rover's own hub,
not through the router, so the outage does not hide anything. Scored per rover:
- finished: reached the end of its pass (x >= 3 m + `--row`) and never left its own pass
  (|xte| < half a row spacing all the way)
- xte_rms_cm: RMS of the true cross-track error to its guidance line over the pass
- outage_xte_max_cm: the largest |xte| while the router was down
- rejoined: the base station saw the rover again (liveliness) and got fresh state after the router came back
- new_base_sees: a base station started afresh at the end (the old one closed) finds the rover and its state
- leaks: messages of another rover's namespace seen on this rover's hub (must be 0)

Last line: `summary: rovers=<n> finished=<n> worst_xte_rms_cm=<x> router_outage_xte_max_cm=<x>`.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import yaml
import zenoh

from rowpilot import credentials
from rowpilot.messages.sim import SimPose
from rowpilot.swarm.base import BaseStation, client_config, draw
from rowpilot.evals.scenes.swarm import ROW_SPACING_M, START_X_M, line_y_m, rover_graph
from rowpilot.testing import free_port


@dataclass
class RoverTruth:
    k: int
    line_y: float
    samples: list[tuple[float, float, float]] = field(default_factory=list)  # (wall s, x, y)
    leaks: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_pose(self, sample) -> None:
        p = msgspec.json.decode(sample.payload.to_bytes(), type=SimPose)
        with self.lock:
            self.samples.append((time.monotonic(), p.x_m, p.y_m))

    def on_leak(self, sample) -> None:
        with self.lock:
            self.leaks += 1

    def x(self) -> float:
        with self.lock:
            return self.samples[-1][1] if self.samples else float("nan")


@dataclass
class SwarmResult:
    rovers: int
    finished: int
    worst_xte_rms_cm: float
    router_outage_xte_max_cm: float
    per_rover: list[dict]
    picture: str | None = None

    def summary(self) -> str:
        return (f"summary: rovers={self.rovers} finished={self.finished} worst_xte_rms_cm={self.worst_xte_rms_cm:.2f} "
                f"router_outage_xte_max_cm={self.router_outage_xte_max_cm:.2f}")


class Router:
    """`rowpilot router` as a subprocess (optionally inside a network namespace: `prefix`)."""

    def __init__(self, args: list[str], log: Path, prefix: list[str] = ()):
        self.argv = [*prefix, sys.executable, "-m", "rowpilot.cli", "router", *args]
        self.log = log
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        out = open(self.log, "ab")
        self.proc = subprocess.Popen(self.argv, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        out.close()

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.kill()


def _wait(cond, timeout_s: float, what: str, poll_s: float = 0.1) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return
        time.sleep(poll_s)
    raise TimeoutError(f"{what} not within {timeout_s:g} s")


def run_swarm(folder: str | Path, n: int = 3, seed: int = 0, secure: bool = True, outage_s: float = 10.0,
              row_m: float = 25.0, kill_at_m: float = 6.0, router_host: str = "127.0.0.1",
              router_prefix: list[str] = (), router_port: int | None = None, start_timeout_s: float = 90.0,
              say=print) -> SwarmResult:
    """Run the swarm scenario in `folder` (graphs, logs, secrets, base.png) and score it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rport = router_port or free_port()
    scheme = "tls" if secure else "tcp"
    router_ep = f"{scheme}/{router_host}:{rport}"
    users_file, certs = None, {}
    router_args = ["--listen", f"{scheme}/{router_host}:{rport}", "--status-s", "2"]
    if secure:
        node_names = [nd["name"] for nd in rover_graph(1, n, folder, "tcp/127.0.0.1:1")["nodes"]]
        users_file = folder / "secrets" / "users.txt"
        credentials.write_users(users_file, ["launch", "tools", "base", "router", *node_names,
                                          *[f"rover-{k}" for k in range(1, n + 1)]])
        certs = credentials.make_certificates(folder / "secrets", {"router": [router_host], "rover": ["rover"], "base": ["base"]})
        router_args += ["--users", str(users_file), "--rovers", ",".join(str(k) for k in range(1, n + 1)),
                        "--tls-cert", certs["router"]["cert"], "--tls-key", certs["router"]["key"],
                        "--tls-ca", certs["ca"]["cert"]]
    router = Router(router_args, folder / "router.log", list(router_prefix))
    launchers: list[subprocess.Popen] = []
    observers: list[zenoh.Session] = []
    truths: list[RoverTruth] = []
    base_session = base = None
    try:
        router.start()
        hubs = []
        for k in range(1, n + 1):
            hub = f"tcp/127.0.0.1:{free_port()}"
            sec = None
            if secure:
                sec = {"users": str(users_file), "uplink_user": f"rover-{k}",
                       "tls": {"ca": certs["ca"]["cert"], "cert": certs["rover"]["cert"], "key": certs["rover"]["key"]}}
            g = rover_graph(k, n, folder, hub, seed=seed, connect=[router_ep], secure=sec)
            path = folder / f"rover-{k}.yaml"
            path.write_text(yaml.safe_dump(g, sort_keys=False))
            out = open(folder / f"rover-{k}.log", "wb")
            launchers.append(subprocess.Popen([sys.executable, "-m", "rowpilot.cli", "launch", str(path)], stdout=out,
                                              stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                              env={**os.environ, "PYTHONUNBUFFERED": "1"}))
            out.close()
            hubs.append(hub)
        from rowpilot.sim.world import field_from

        fld = field_from("cotton", seed, "default", "")
        for k, hub in enumerate(hubs, 1):
            s = zenoh.open(client_config([hub], str(users_file) if secure else None, "tools"))
            observers.append(s)
            t = RoverTruth(k, line_y_m(k, n, fld))
            s.declare_subscriber(f"rover/{k}/sim/pose", t.on_pose)
            for j in range(1, n + 1):
                if j != k:
                    s.declare_subscriber(f"rover/{j}/**", t.on_leak)
            truths.append(t)
        tls = {"ca": certs["ca"]["cert"], "cert": certs["base"]["cert"], "key": certs["base"]["key"]} if secure else None
        base_session = zenoh.open(client_config([router_ep], str(users_file) if secure else None, "base", tls))
        base = BaseStation(base_session)
        say(f"swarm: {n} rovers, router {router_ep}" + (" (TLS, login, access control)" if secure else " (open)")
            + f", folder {folder}")
        _wait(lambda: all(t.x() > START_X_M + 0.5 for t in truths), start_timeout_s, "every rover moving")
        say(f"swarm: all {n} rovers driving")
        _wait(lambda: all(t.x() > START_X_M + kill_at_m for t in truths), 120, f"every rover {kill_at_m} m in")
        seen = base.snapshot()
        before = {name: (r.joins, r.states) for name, r in seen.items()}
        say(f"swarm: base station sees {sum(r.alive and r.states > 0 for r in seen.values())} rovers with state; "
            f"killing the router for {outage_s:g} s")
        router.kill()
        t_kill = time.monotonic()
        time.sleep(outage_s)
        router.start()
        t_back = time.monotonic()
        say("swarm: router back")
        _wait(lambda: all(t.x() >= START_X_M + row_m for t in truths), row_m / 0.3 + 30, "every rover at the end")
        # the base station has them back: a fresh token (or the old one kept) and fresh state
        try:
            _wait(lambda: all(r.alive and r.states > before.get(name, (0, 0))[1] + 5
                              for name, r in base.snapshot().items()) and len(base.snapshot()) >= n, 20,
                  "base station sees every rover again")
        except TimeoutError as e:
            say(f"swarm: {e}")
        picture = str(folder / "base.png")
        draw(base.snapshot(), picture)
        seen_after = base.snapshot()
        # the base station goes away and comes back: a new one finds every rover again by liveliness
        base.close()
        base_session.close()
        base_session = zenoh.open(client_config([router_ep], str(users_file) if secure else None, "base", tls))
        base = BaseStation(base_session)
        try:
            _wait(lambda: sum(r.alive and r.states >= 3 for r in base.snapshot().values()) >= n, 20,
                  "a restarted base station sees every rover")
        except TimeoutError as e:
            say(f"swarm: {e}")
        base_back = base.snapshot()
        per = []
        for t in truths:
            with t.lock:
                s = list(t.samples)
            pas = [(w, x, y - t.line_y) for w, x, y in s if START_X_M <= x <= START_X_M + row_m]
            xte = [abs(e) for _, _, e in pas]
            rms = math.sqrt(sum(e * e for e in xte) / len(xte)) if xte else float("nan")
            out_xte = [abs(e) for w, _, e in pas if t_kill <= w <= t_back]
            finished = bool(s) and s[-1][1] >= START_X_M + row_m and max(xte or [9]) < ROW_SPACING_M / 2
            r = seen_after.get(f"rover/{t.k}")
            rejoined = r is not None and r.alive and r.states > before.get(f"rover/{t.k}", (0, 0))[1]
            per.append({"rover": f"rover/{t.k}", "finished": finished, "xte_rms_cm": rms * 100,
                        "xte_max_cm": max(xte or [float("nan")]) * 100,
                        "outage_xte_max_cm": max(out_xte or [float("nan")]) * 100, "outage_samples": len(out_xte),
                        "rejoined": rejoined, "base_states": r.states if r else 0, "leaks": t.leaks,
                        "new_base_sees": (lambda b: b is not None and b.alive and b.states >= 3)(base_back.get(f"rover/{t.k}"))})
        return SwarmResult(rovers=n, finished=sum(p["finished"] for p in per),
                           worst_xte_rms_cm=max(p["xte_rms_cm"] for p in per),
                           router_outage_xte_max_cm=max(p["outage_xte_max_cm"] for p in per), per_rover=per,
                           picture=picture)
    finally:
        if base is not None:
            base.close()
        for s in [*observers, *([base_session] if base_session else [])]:
            try:
                s.close()
            except Exception:  # noqa: BLE001
                pass
        for p in launchers:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in launchers:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        router.stop()


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval swarm", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="the field's seed")
    ap.add_argument("--rovers", type=int, default=3, help="2 or 3 on 2 cores")
    ap.add_argument("--outage", type=float, default=10.0, help="seconds the router is down")
    ap.add_argument("--row", type=float, default=25.0, help="metres of pass each rover drives")
    ap.add_argument("--kill-at", type=float, default=6.0, help="metres into the pass when the router is killed")
    ap.add_argument("--insecure", action="store_true", help="plain tcp, no login, no access control")
    ap.add_argument("--out", help="keep graphs, logs, secrets and base.png here (default: a temporary folder)")
    a = ap.parse_args(argv)
    folder = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="rowpilot-swarm-"))
    try:
        res = run_swarm(folder, a.rovers, a.seed, not a.insecure, a.outage, a.row, a.kill_at)
    except TimeoutError as e:
        print(f"rowpilot eval swarm: {e}; logs in {folder}", file=sys.stderr)
        return 1
    for p in res.per_rover:
        print(f"{p['rover']}: finished={'yes' if p['finished'] else 'no'} xte_rms_cm={p['xte_rms_cm']:.2f} "
              f"xte_max_cm={p['xte_max_cm']:.2f} outage_xte_max_cm={p['outage_xte_max_cm']:.2f} "
              f"({p['outage_samples']} poses in the outage) rejoined={'yes' if p['rejoined'] else 'no'} "
              f"base_states={p['base_states']} new_base_sees={'yes' if p['new_base_sees'] else 'no'} leaks={p['leaks']}")
    print(f"picture: {res.picture}")
    if not a.out:
        keep = Path("out") / "swarm-base.png"
        keep.parent.mkdir(exist_ok=True)
        shutil.copy(res.picture, keep)
        print(f"picture copied to {keep}")
    print(res.summary())
    return 0 if res.finished == res.rovers else 1
