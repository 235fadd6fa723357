"""`rowpilot launch graph.yaml`: every node as its own OS process, supervised.

The launcher validates the whole graph before starting anything, opens the graph's hub Zenoh session
(the endpoint every node connects to), starts each node with its spec in $ROWPILOT_NODE, prefixes
each output line with the node's name, and applies restart policies (never / on-failure / always,
with exponential backoff and at most `max_restarts` within `window_s`).

No node outlives the launcher: each child gets PR_SET_PDEATHSIG (SIGTERM when the launcher dies, even
by SIGKILL) and Python nodes also watch their parent pid. Shutdown (Ctrl-C, SIGTERM, --duration)
sends SIGINT, then SIGTERM, then SIGKILL, within 5 s in all.

The launcher publishes the processes' state on `launch/status` (LaunchStatus) twice a second; with
the nodes' own heartbeats that is what `rowpilot nodes` shows.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

import msgspec

from rowpilot import messages
from rowpilot.acl import acl_for_graph, check_acl
from rowpilot.bus import open_session
from rowpilot.graph import Graph, NodeDecl, add_graph_arguments, graph_from_arguments
from rowpilot.keys import LAUNCH_STATUS, full_key, node_key
from rowpilot.messages.common import Health, LaunchStatus, ProcessStatus
from rowpilot.operator import OperatorLatch
from rowpilot.refusals import RefusalCounter, refusal_health
from rowpilot.spec import SPEC_ENV

SHUTDOWN_STEPS = ((signal.SIGINT, 2.0), (signal.SIGTERM, 1.5), (signal.SIGKILL, 1.0))  # 4.5 s in all
HEALTH_STALE_S = 2.0

_libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def _child_setup() -> None:  # runs in the child between fork and exec: keep it to one syscall
    if _libc is not None:
        _libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


@dataclass
class Proc:
    decl: NodeDecl
    popen: subprocess.Popen | None = None
    state: str = "starting"  # starting | running | restarting | exited | failed | gave-up | stopped
    restarts: list[float] = field(default_factory=list)  # monotonic times of restarts (the window)
    restart_count: int = 0
    next_start: float = 0.0
    backoff_s: float = 0.0
    last_exit: int | None = None
    started_at: float = 0.0


class Launcher:
    def __init__(self, graph: Graph, out=None):
        self.graph = graph
        self.out = out or sys.stdout
        self.procs = {d.name: Proc(d, backoff_s=d.restart.backoff_s) for d in graph.nodes}
        self._stop = threading.Event()
        self._print_lock = threading.Lock()
        self._width = max([len(n) for n in self.procs] + [6])
        self.health: dict[str, tuple[float, Health]] = {}
        self._shown_state: dict[str, str] = {}
        self.session = None
        self.operator = None  # the operator's latch (rowpilot.operator.OperatorLatch), with the hub session

    # -- output --------------------------------------------------------------------------------

    def say(self, who: str, text: str) -> None:
        with self._print_lock:
            print(f"[{who:<{self._width}}] {text}", file=self.out, flush=True)

    def _pump(self, name: str, stream) -> None:
        for raw in iter(stream.readline, b""):
            self.say(name, raw.decode(errors="replace").rstrip("\n"))
        stream.close()

    # -- processes -----------------------------------------------------------------------------

    def _start(self, p: Proc) -> None:
        d = p.decl
        env = dict(os.environ)
        env.update(d.env)
        env[SPEC_ENV] = self.graph.spec(d, parent_pid=os.getpid()).to_json()
        env["PYTHONUNBUFFERED"] = "1"
        # the node's name and module ride along unused, so that `ps` and `pgrep -f` tell nodes apart
        argv = [sys.executable, "-m", "rowpilot.process", d.name, d.run] if d.run else list(d.cmd)
        try:
            p.popen = subprocess.Popen(argv, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=_child_setup)
        except OSError as e:
            self.say("launch", f"{d.name}: cannot start {argv[0]!r}: {e.strerror}")
            p.state, p.last_exit = "failed", None
            self._after_exit(p, failed=True)
            return
        if d.nice:
            self._set_priority(d, p.popen.pid)
        p.state, p.started_at = "running", time.monotonic()
        threading.Thread(target=self._pump, args=(d.name, p.popen.stdout), daemon=True).start()

    def _set_priority(self, d: NodeDecl, pid: int) -> None:
        """The node's `nice`: on a loaded machine the control chain (steer, pilot) must not wait for
        the cameras. Below 0 needs root or CAP_SYS_NICE; without, said once and the node runs at 0."""
        try:
            os.setpriority(os.PRIO_PROCESS, pid, d.nice)
        except PermissionError:
            if not getattr(self, "_told_nice", False):
                self._told_nice = True
                self.say("launch", f"{d.name}: cannot set nice {d.nice} (needs root or CAP_SYS_NICE below 0); "
                                   f"it runs at the default priority")
        except ProcessLookupError:
            pass

    def _after_exit(self, p: Proc, failed: bool) -> None:
        policy = p.decl.restart
        if self._stop.is_set():
            p.state = "stopped"
            return
        wanted = policy.policy == "always" or (policy.policy == "on-failure" and failed)
        if not wanted:
            p.state = "failed" if failed else "exited"
            return
        now = time.monotonic()
        p.restarts = [t for t in p.restarts if now - t < policy.window_s]
        if len(p.restarts) >= policy.max_restarts:
            p.state = "gave-up"
            self.say("launch", f"{p.decl.name}: restarted {len(p.restarts)} times within {policy.window_s:g} s; "
                               f"giving up (restart.max_restarts)")
            return
        # a node that ran well for a whole window starts again from the initial backoff
        if now - p.started_at > policy.window_s:
            p.backoff_s = policy.backoff_s
        p.restarts.append(now)
        p.restart_count += 1
        p.next_start = now + p.backoff_s
        self.say("launch", f"{p.decl.name}: restarting in {p.backoff_s:.1f} s (restart {p.restart_count})")
        p.backoff_s = min(policy.backoff_max_s, max(p.backoff_s * 2, 0.1))
        p.state = "restarting"

    def _poll(self) -> None:
        now = time.monotonic()
        for p in self.procs.values():
            if p.state == "running" and p.popen is not None:
                rc = p.popen.poll()
                if rc is not None:
                    p.last_exit = rc
                    how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exit code {rc}"
                    failed = rc != 0
                    self.say("launch", f"{p.decl.name}: process {p.popen.pid} ended ({how})")
                    self.health.pop(p.decl.name, None)
                    self._after_exit(p, failed)
            elif p.state == "restarting" and now >= p.next_start:
                self._start(p)

    # -- health --------------------------------------------------------------------------------

    def _on_health(self, sample) -> None:
        try:
            h = msgspec.json.decode(sample.payload.to_bytes(), type=Health)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        if h.node in self.procs:
            self.health[h.node] = (time.monotonic(), h)

    def node_state(self, name: str) -> str:
        """What a person should read: the process state, refined by the node's own heartbeat."""
        p = self.procs[name]
        if p.state != "running":
            return p.state
        seen = self.health.get(name)
        if seen is None:
            return "starting"
        t, h = seen
        if time.monotonic() - t > HEALTH_STALE_S:
            return "unresponsive"
        if h.state == "waiting":
            return f"waiting for {', '.join(h.waiting_for) or 'input'}"
        if h.state == "preparing" and h.activity:
            return f"preparing: {h.activity.rsplit(', ', 1)[0] if h.activity.endswith('%') else h.activity}"
        return h.state

    def _report_progress(self) -> None:
        """One line for every node still preparing (a camera building its field): what, how far."""
        now = time.monotonic()
        busy = [f"{name}: {h.activity}" for name, (t, h) in list(self.health.items())
                if h.state == "preparing" and h.activity and now - t <= HEALTH_STALE_S
                and self.procs[name].state == "running"]
        if busy:
            self.say("launch", "; ".join(busy))

    def _report_states(self) -> None:
        for name in self.procs:
            s = self.node_state(name)
            if self._shown_state.get(name) != s:
                self._shown_state[name] = s
                self.say("launch", f"{name}: {s}")

    def status(self) -> LaunchStatus:
        procs = []
        for name, p in self.procs.items():
            procs.append(ProcessStatus(name=name, state=self.node_state(name), pid=p.popen.pid if p.popen else None,
                                       restarts=p.restart_count, last_exit=p.last_exit,
                                       command=p.decl.run or " ".join(p.decl.cmd or [])))
        return LaunchStatus(stamp_ns=time.time_ns(), graph=self.graph.file, profile=self.graph.profile,
                            launcher_pid=os.getpid(), nodes=procs,
                            operator=self.operator.state() if self.operator is not None else None)

    def _on_operator(self, latch, cmd, outcome: str) -> None:
        """An operator's command changed the latch: said at once (who, when, why)."""
        self.say("launch", f"operator: {outcome}" + (f" ({cmd.command} from {cmd.operator})"
                                                     if cmd is not None and outcome.startswith("refused") else "")
                 + f"; the rover is {'STOPPED' if latch.mode == 'stop' else 'PAUSED' if latch.mode == 'pause' else 'free to drive'}"
                 + (f": {latch.last}" if latch.mode != "run" else ""))

    # -- lifetime ------------------------------------------------------------------------------

    def request_stop(self, *_):
        self._stop.set()

    def run(self, duration_s: float | None = None) -> int:
        g = self.graph
        hub_bus, refusals = g.bus, None
        if g.bus.secure:  # the hub is a router that checks credentials and the graph's ACL (rowpilot.acl)
            from dataclasses import replace

            for problem in check_acl(g):
                self.say("launch", f"warning: {problem}")
            refusals = RefusalCounter()
            refusals.start()
            hub_bus = replace(g.bus, zenoh={"access_control": acl_for_graph(g), **g.bus.zenoh})
        self.session = open_session(hub_bus, hub=True)
        # the operator's latch lives as long as the graph: a node restarted after a stop asks it
        self.operator = OperatorLatch(self.session, g.namespace, "launch", answer=True, on_change=self._on_operator)
        health_sub = self.session.declare_subscriber(full_key(g.namespace, node_key("*", "health")), self._on_health)
        status_pub = self.session.declare_publisher(full_key(g.namespace, LAUNCH_STATUS))
        bus_health_pub = self.session.declare_publisher(full_key(g.namespace, node_key("bus", "health"))) if refusals else None
        # a base station discovers the rover by this token (rowpilot base); it goes when the launcher goes
        alive = self.session.liveliness().declare_token(full_key(g.namespace, "alive"))
        bus_seq = 0
        self.say("launch", f"{g.file}: {len(g.nodes)} nodes under {g.namespace}"
                           + (f", profile {g.profile}" if g.profile else "") + f", hub {g.bus.hub}")
        for p in self.procs.values():
            self._start(p)
        t0 = time.monotonic()
        deadline = None if duration_s is None else t0 + duration_s
        if duration_s is not None:
            self.say("launch", f"--duration {duration_s:g} s, counted from this launch (the start-up too)")
        last_status = last_progress = 0.0
        up_s = None
        try:
            while not self._stop.is_set():
                self._poll()
                self._report_states()
                now = time.monotonic()
                if now - last_status >= 0.5:
                    last_status = now
                    status_pub.put(messages.encode(self.status()), encoding=messages.encoding_for(LaunchStatus))
                    if bus_health_pub is not None:
                        bus_seq += 1
                        h = refusal_health(refusals, g.namespace, os.getpid(), time.time_ns(), bus_seq)
                        bus_health_pub.put(messages.encode(h), encoding=messages.encoding_for(Health))
                if now - last_progress >= 1.0:
                    last_progress = now
                    self._report_progress()
                if up_s is None and all(self.node_state(n).split(":")[0] not in ("starting", "preparing", "restarting")
                                        for n in self.procs):
                    up_s = now - t0
                    self.say("launch", f"every node is up, {up_s:.1f} s after the launch")
                if deadline is not None and now >= deadline:
                    self.say("launch", f"--duration {duration_s:g} s reached (from the launch"
                                       + (f"; every node was up after {up_s:.1f} s)" if up_s is not None else
                                          "; some node never came up)"))
                    break
                if all(p.state in ("exited", "failed", "gave-up") for p in self.procs.values()):
                    self.say("launch", "every node has ended")
                    break
                self._stop.wait(0.05)
        finally:
            self._stop.set()
            self.shutdown()
            health_sub.undeclare()
            self.operator.close()
            alive.undeclare()
            self.session.close()
        failed = [p.decl.name for p in self.procs.values() if p.state in ("failed", "gave-up")]
        if failed:
            self.say("launch", f"failed: {', '.join(failed)}")
        return 1 if failed else 0

    def shutdown(self) -> None:
        alive = [p for p in self.procs.values() if p.popen is not None and p.popen.poll() is None]
        if alive:
            self.say("launch", f"stopping {len(alive)} nodes")
        for sig, wait_s in SHUTDOWN_STEPS:
            alive = [p for p in alive if p.popen.poll() is None]
            if not alive:
                break
            if sig == signal.SIGKILL:
                for p in alive:
                    self.say("launch", f"{p.decl.name}: did not stop on SIGINT/SIGTERM; killing it")
            for p in alive:
                try:
                    p.popen.send_signal(sig)
                except ProcessLookupError:
                    pass
            end = time.monotonic() + wait_s
            while time.monotonic() < end and any(p.popen.poll() is None for p in alive):
                time.sleep(0.02)
        for p in self.procs.values():
            if p.popen is not None:
                rc = p.popen.wait()
                if p.state == "running":
                    # a node that reports a failure as it stops (a recorder whose disk filled) failed;
                    # one stopped by our signals did not
                    p.last_exit = rc
                    failed = rc > 0 and rc not in (128 + signal.SIGINT, 128 + signal.SIGTERM)
                    p.state = "failed" if failed else "stopped"
                    if failed:
                        self.say("launch", f"{p.decl.name}: process {p.popen.pid} ended (exit code {rc})")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot launch", description="launch a graph: every node its own process")
    add_graph_arguments(ap)
    ap.add_argument("--duration", type=float, metavar="S",
                    help="stop cleanly S seconds after the launch (counted from the launch: the start-up, "
                         "a few seconds, is part of it)")
    a = ap.parse_args(argv)
    graph = graph_from_arguments(a)
    if graph is None:
        return 1
    launcher = Launcher(graph)
    signal.signal(signal.SIGINT, launcher.request_stop)
    signal.signal(signal.SIGTERM, launcher.request_stop)
    return launcher.run(a.duration)
