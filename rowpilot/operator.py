"""Operator commands: stop, pause and resume a rover from wherever a person watches it (issue 19).

    rowpilot stop   [--rover rover/1 | --all] [--reason TEXT]     # steering off, speed 0, latched
    rowpilot pause  [--rover ...] [--reason TEXT]                  # slow to a halt, keep the plan
    rowpilot resume [--rover ...] [--reason TEXT]                  # undo the stops and pauses it saw

The design has no heartbeat: nothing has to keep coming for the rover to keep going, and nothing
lost can undo a stop.
- A stop or a pause is a *hold* with its own id. It stays in force until a resume names that id
  (`OperatorCmd.clears`). The sender of a resume first asks the rover what is in force and names
  those holds; a stop sent meanwhile by someone else (or one the resume's sender never saw) is
  not named and stays. A lost resume leaves the rover stopped: safe.
- A resend of a command is a no-op (applied once, by id), and a hold that a resume cleared never
  latches again when a late copy of it arrives (the cleared ids are kept).
- The sender does not trust one message: it puts the command, then asks the launcher
  (`operator/state`, a Zenoh queryable) until the launcher shows it applied, putting it again
  every half second, and says so (exit code 1 when no rover confirmed within --timeout).
- Who holds the latch: every node that obeys (the steer driver, the pilot; `OperatorLatch`) and
  the launcher, whose session is the graph's hub and lives as long as the graph. A node that starts
  late or is restarted after a stop asks `operator/state` before its first command and comes back
  stopped.
- Every node is linked to the hub, but a sender's fresh session is not yet linked to every node
  (peers find each other by gossip; a put goes only to the subscribers already known): so the
  launcher puts each command it applies again, from the hub, to every node (measured: a pause from
  `rowpilot pause` reached the launcher and the steer driver but not the pilot before this). And
  each node asks the launcher again every second and merges what it holds (`learn`), so a node
  that missed a command for any other reason agrees within a second. Neither is a heartbeat: an
  answer that does not come changes nothing. The launcher publishes its latch in `launch/status` (who, when, why) and logs each
  change. A graph launched afresh starts with no hold: launching is the person at the rover
  deciding to drive (a stop does not outlive the launcher; say so in the field).

The latch itself (`Latch`, `apply`, `learn`) is pure: commands and states in, a new latch out.
"""
from __future__ import annotations

import argparse
import getpass
import os
import secrets
import socket
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import msgspec

from rowpilot import messages
from rowpilot.credentials import OPERATOR_USER
from rowpilot.keys import OPERATOR_CMD as CMD_KEY
from rowpilot.keys import OPERATOR_STATE as STATE_KEY
from rowpilot.keys import full_key
from rowpilot.messages.operator import COMMANDS, Hold, OperatorCmd, OperatorState
APPLIED_KEEP = 64  # ids of the latest commands applied, kept for the sender's confirmation


# ---------------------------------------------------------------------------------------------
# the latch: pure
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Latch:
    holds: tuple[Hold, ...] = ()  # in force, oldest first
    cleared: frozenset[str] = frozenset()
    applied: tuple[str, ...] = ()  # latest ids applied (or found to be no-ops), newest last
    seen: frozenset[str] = frozenset()  # every id applied: a resend is a no-op
    refused: int = 0
    last: str = ""
    changes: int = 0  # how many times the mode or the holds changed

    @property
    def mode(self) -> str:
        if any(h.command == "stop" for h in self.holds):
            return "stop"
        return "pause" if self.holds else "run"


def describe(h: Hold | OperatorCmd) -> str:
    """`stop by ann@base at 12:03:04 (cli): fence down`"""
    when = time.strftime("%H:%M:%S", time.localtime(h.stamp_ns / 1e9))
    return (f"{h.command} by {h.operator} at {when}" + (f" ({h.via})" if h.via else "")
            + (f": {h.reason}" if h.reason else ""))


def _seen(latch: Latch, cmd_id: str) -> dict:
    applied = (latch.applied + (cmd_id,))[-APPLIED_KEEP:]
    return {"applied": applied, "seen": latch.seen | {cmd_id}}


def apply(latch: Latch, cmd: OperatorCmd) -> tuple[Latch, str]:
    """One command on the latch. Returns the new latch and what happened, in words:
    "stop latched", "pause latched", "resumed", "still held: ...", "duplicate", "already cleared",
    "nothing to resume", "refused: ..." (a resume that names no hold in force here; counted)."""
    if cmd.command not in COMMANDS:
        return replace(latch, refused=latch.refused + 1), f"refused: unknown command {cmd.command!r}"
    if cmd.id in latch.seen:
        return latch, "duplicate"
    if cmd.command in ("stop", "pause"):
        if cmd.id in latch.cleared:  # a late copy of a hold that a resume already undid
            return replace(latch, **_seen(latch, cmd.id)), "already cleared"
        hold = Hold(command=cmd.command, id=cmd.id, operator=cmd.operator, reason=cmd.reason,
                    stamp_ns=cmd.stamp_ns, via=cmd.via)
        return (replace(latch, holds=latch.holds + (hold,), last=describe(cmd), changes=latch.changes + 1,
                        **_seen(latch, cmd.id)), f"{cmd.command} latched")
    # resume: undo the holds it names, and remember them so that a late copy never latches again
    named = set(cmd.clears)
    cleared = latch.cleared | named  # a session sees a handful: kept whole
    left = tuple(h for h in latch.holds if h.id not in named)
    undone = len(latch.holds) - len(left)
    base = replace(latch, cleared=cleared, **_seen(latch, cmd.id))
    if not latch.holds:
        return base, "nothing to resume"
    if undone == 0:
        return (replace(base, refused=latch.refused + 1),
                f"refused: {describe(cmd)} names none of the holds in force ({describe(latch.holds[-1])})")
    out = replace(base, holds=left, last=describe(cmd), changes=latch.changes + 1)
    if left:
        return out, f"still held: {describe(left[-1])}"
    return out, "resumed"


def learn(latch: Latch, state: OperatorState) -> Latch:
    """What another holder (the launcher) knows, merged in: its holds (except those cleared here or
    there) and its cleared ids. Used by a node that starts after a stop."""
    cleared = latch.cleared | frozenset(state.cleared)
    have = {h.id for h in latch.holds}
    holds = tuple(h for h in latch.holds if h.id not in cleared) + tuple(
        h for h in state.holds if h.id not in have and h.id not in cleared)
    changed = holds != latch.holds
    return replace(latch, holds=holds, cleared=cleared, seen=latch.seen | {h.id for h in state.holds},
                   last=(f"learnt from {state.holder}: {state.last}" if changed else latch.last),
                   changes=latch.changes + changed)


def to_state(latch: Latch, holder: str, stamp_ns: int) -> OperatorState:
    return OperatorState(stamp_ns=stamp_ns, holder=holder, mode=latch.mode, holds=list(latch.holds),
                         cleared=sorted(latch.cleared), applied=list(latch.applied), refused=latch.refused,
                         last=latch.last)


def new_command(command: str, operator: str, reason: str = "", clears: list[str] | None = None,
                via: str = "cli", stamp_ns: int | None = None) -> OperatorCmd:
    if command not in COMMANDS:
        raise ValueError(f"operator command must be one of {', '.join(COMMANDS)}, found {command!r}")
    stamp = time.time_ns() if stamp_ns is None else stamp_ns
    return OperatorCmd(stamp_ns=stamp, command=command, id=f"{operator}/{stamp}/{secrets.token_hex(4)}",
                       operator=operator, reason=reason, clears=list(clears or []), via=via)


def operator_name() -> str:
    """user@host of whoever runs this process."""
    try:
        user = getpass.getuser()
    except Exception:  # noqa: BLE001 -- no passwd entry in a container: the uid will do
        user = str(os.getuid())
    return f"{user}@{socket.gethostname()}"


# ---------------------------------------------------------------------------------------------
# on the bus
# ---------------------------------------------------------------------------------------------


class OperatorLatch:
    """The latch of one process on the bus: every `operator/cmd` sample applied as it arrives (each
    one, in Zenoh's callback, not only the latest), and, with `answer`, the `operator/state`
    queryable (the launcher). With `learn_s` > 0 it first asks `operator/state` (retrying that long
    while nobody answers: the hub's queryable may not be routed yet), so that a node restarted
    after a stop starts stopped.

    `on_change(latch, cmd, outcome)` runs in Zenoh's thread after each command (keep it short).
    `mode` is read without a lock by loops that poll it every few milliseconds."""

    def __init__(self, session, namespace: str, holder: str, *, answer: bool = False, learn_s: float = 0.0,
                 on_change: Callable[[Latch, OperatorCmd | None, str], None] | None = None,
                 now_ns: Callable[[], int] = time.time_ns, resync_s: float = 0.0):
        self.session, self.namespace, self.holder = session, namespace, holder
        self.on_change, self.now_ns = on_change, now_ns
        self.latch = Latch()
        self.mode = "run"
        self.bad = 0  # samples that were not an OperatorCmd
        self.learnt_from: str | None = None
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(full_key(namespace, CMD_KEY), self._on_sample)
        self._queryable = session.declare_queryable(full_key(namespace, STATE_KEY), self._on_query) if answer else None
        # the launcher (answer) passes each command it applies on to every node, from the hub
        self._pub = session.declare_publisher(full_key(namespace, CMD_KEY)) if answer else None
        self._closed = threading.Event()
        if learn_s > 0:
            self.learn(learn_s)
        if resync_s > 0:
            threading.Thread(target=self._resync, args=(resync_s,), name="operator-resync", daemon=True).start()

    def _resync(self, period_s: float) -> None:
        while not self._closed.wait(period_s):
            try:
                self.learn(0.0)
            except Exception:  # noqa: BLE001 -- a closed session at shutdown: nothing to merge
                return

    def _set(self, latch: Latch) -> None:
        self.latch, self.mode = latch, latch.mode

    def _on_sample(self, sample) -> None:
        try:
            cmd = msgspec.json.decode(sample.payload.to_bytes(), type=OperatorCmd)
        except (msgspec.DecodeError, msgspec.ValidationError):
            self.bad += 1
            return
        with self._lock:
            latch, outcome = apply(self.latch, cmd)
            changed = latch.holds != self.latch.holds or latch.refused != self.latch.refused
            self._set(latch)
        if self._pub is not None and outcome != "duplicate":
            self._pub.put(sample.payload.to_bytes(), encoding=messages.encoding_for(OperatorCmd))
        if changed and self.on_change is not None:
            self.on_change(latch, cmd, outcome)

    def _on_query(self, query) -> None:
        with self._lock:
            state = to_state(self.latch, self.holder, self.now_ns())
        query.reply(full_key(self.namespace, STATE_KEY), messages.encode(state),
                    encoding=messages.encoding_for(OperatorState))

    def learn(self, timeout_s: float) -> bool:
        """Ask the holders that answer (the launcher) what is in force; True when one answered."""
        deadline = time.monotonic() + timeout_s
        while True:
            states = query_states(self.session, self.namespace, timeout_s=min(1.0, max(timeout_s, 0.5)))
            if states:
                with self._lock:
                    before = self.latch
                    latch = before
                    for st in states:
                        latch = learn(latch, st)
                    self._set(latch)
                self.learnt_from = ", ".join(st.holder for st in states)
                if latch.holds != before.holds and self.on_change is not None:
                    self.on_change(latch, None, f"learnt from {self.learnt_from}: {latch.mode}")
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.05)

    def state(self) -> OperatorState:
        with self._lock:
            return to_state(self.latch, self.holder, self.now_ns())

    def close(self) -> None:
        self._closed.set()
        self._sub.undeclare()
        if self._queryable is not None:
            self._queryable.undeclare()
        if self._pub is not None:
            self._pub.undeclare()


def for_node(node, learn_s: float = 1.0) -> OperatorLatch:
    """The latch of a node that obeys (or shows) the operator: learnt from the launcher before the
    node's first command, each change logged and counted in health (`operator_stop`, ...,
    `operator_refused`)."""
    def on_change(latch: Latch, cmd: OperatorCmd | None, outcome: str) -> None:
        node.log.warning("operator: %s (now %s)", outcome, latch.mode)
        if outcome.startswith("refused"):
            node.count("operator_refused")
        elif cmd is not None:
            node.count(f"operator_{cmd.command}")

    latch = OperatorLatch(node.session, node.namespace, node.name, learn_s=learn_s, on_change=on_change,
                          resync_s=1.0)
    if latch.mode != "run":
        node.log.warning("operator: %s in force since before this start (from %s): %s", latch.mode,
                         latch.learnt_from, latch.latch.last)
    return latch


def query_states(session, namespace: str, timeout_s: float = 1.0) -> list[OperatorState]:
    """Every answer on `<namespace>/operator/state` (the launcher's latch), decoded."""
    out = []
    for reply in session.get(full_key(namespace, STATE_KEY), timeout=timeout_s):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        try:
            out.append(msgspec.json.decode(ok.payload.to_bytes(), type=OperatorState))
        except (msgspec.DecodeError, msgspec.ValidationError):
            continue
    return out


@dataclass
class Sent:
    """What became of a command sent to one rover."""

    namespace: str
    cmd: OperatorCmd
    confirmed_s: float | None = None  # from the first put to the launcher showing it applied
    state: OperatorState | None = None  # the launcher's latch after it
    puts: int = 0
    before: list[OperatorState] = field(default_factory=list)

    @property
    def confirmed(self) -> bool:
        return self.confirmed_s is not None


def send(session, namespace: str, command: str, operator: str, reason: str = "", via: str = "cli",
         timeout_s: float = 3.0, resend_s: float = 0.5) -> Sent:
    """Put one command on a rover's `operator/cmd` and wait for its launcher to show it applied,
    putting it again every `resend_s` (a resend is a no-op where it already arrived). A resume names
    the holds the launcher has in force now."""
    before = query_states(session, namespace, timeout_s=min(1.0, timeout_s))
    clears = sorted({h.id for st in before for h in st.holds}) if command == "resume" else []
    cmd = new_command(command, operator, reason, clears, via)
    out = Sent(namespace, cmd, before=before)
    key = full_key(namespace, CMD_KEY)
    payload, enc = messages.encode(cmd), messages.encoding_for(OperatorCmd)
    t0 = time.monotonic()
    deadline = t0 + timeout_s
    next_put = t0
    while True:
        now = time.monotonic()
        if now >= next_put:
            session.put(key, payload, encoding=enc)
            out.puts += 1
            next_put = now + resend_s
        for st in query_states(session, namespace, timeout_s=0.5):
            if cmd.id in st.applied:
                out.confirmed_s, out.state = time.monotonic() - t0, st
                return out
        if time.monotonic() >= deadline:
            return out
        time.sleep(0.02)


def rovers_alive(session, pattern: str = "rover/*", timeout_s: float = 1.0) -> list[str]:
    """The namespaces whose launcher is up (the liveliness token `<ns>/alive`, as `rowpilot base`)."""
    names = set()
    for reply in session.liveliness().get(f"{pattern}/alive", timeout=timeout_s):
        ok = getattr(reply, "ok", None)
        if ok is not None:
            names.add(str(ok.key_expr).rsplit("/", 1)[0])
    return sorted(names)


def report(sent: Sent) -> str:
    """One line for a person: what the rover holds now, and how long the confirmation took."""
    c = sent.cmd
    if not sent.confirmed:
        why = (f"its launcher answers {sent.namespace}/{STATE_KEY} but never had it (refused by the access "
               f"control? a secure graph takes it only from bus.secure.operators)" if sent.before else
               f"no launcher answered {sent.namespace}/{STATE_KEY} (is the rover up? --rover/--hub)")
        return f"{sent.namespace}: {c.command} sent {sent.puts} times, NOT confirmed: {why}"
    st = sent.state
    what = {"stop": "STOPPED", "pause": "PAUSED", "run": "running"}[st.mode]
    held = f" (held by {describe(st.holds[-1])})" if st.holds else ""
    note = ""
    if c.command == "resume" and not c.clears:
        note = "; nothing was held"
    elif c.command == "resume" and st.holds:
        note = "; a hold it did not see stays"
    return f"{sent.namespace}: {what}{held}{note}; confirmed by {st.holder} in {sent.confirmed_s * 1e3:.0f} ms"


# ---------------------------------------------------------------------------------------------
# `rowpilot stop | pause | resume`
# ---------------------------------------------------------------------------------------------


def _main(command: str, argv: list[str]) -> int:
    from rowpilot.bus import BusConfig, open_session
    from rowpilot.errors import ConfigError

    doc = {"stop": "stop the rover: steering off, speed 0, held until `rowpilot resume`",
           "pause": "pause the rover: it slows to a halt and keeps its plan, until `rowpilot resume`",
           "resume": "undo the stops and pauses in force (those this command sees; a newer one stays)"}[command]
    ap = argparse.ArgumentParser(prog=f"rowpilot {command}", description=doc)
    ap.add_argument("--rover", action="append", default=[], metavar="NS",
                    help="the rover's namespace (default: the graph's, or rover/1); repeatable")
    ap.add_argument("--all", action="store_true", help="every rover whose launcher is up (liveliness `rover/*/alive`)")
    ap.add_argument("--reason", default="", help="why, shown in launch/status, the monitor and the base station")
    ap.add_argument("--graph", help="read the namespace, hub and credentials from this graph.yaml (--profile)")
    ap.add_argument("--profile", help="the graph's profile (secure: log in as the operator user)")
    ap.add_argument("--hub", help=f"the graph's hub or a router (default: the graph's, or {BusConfig().hub})")
    ap.add_argument("--user", default=None, help="log in as this user on a secure bus (default: operator)")
    ap.add_argument("--users", help="credentials file (default: the graph's bus.secure.users)")
    ap.add_argument("--operator", default=None, help="who you are, shown with the command (default: user@host)")
    ap.add_argument("--timeout", type=float, default=3.0, help="seconds to wait for each rover to confirm")
    a = ap.parse_args(argv)
    bus, namespace = BusConfig(), "rover/1"
    if a.graph:
        from rowpilot.graph import load_graph

        g = load_graph(a.graph, a.profile, check_modules=False)
        bus, namespace = g.bus, g.namespace
    if a.hub:
        bus = BusConfig(**{**bus.__dict__, "hub": a.hub})
    if a.users:
        bus = BusConfig(**{**bus.__dict__, "secure": {**bus.secure, "users": a.users}})
    try:
        session = open_session(bus, user=(a.user or OPERATOR_USER) if bus.secure else None)
    except ConfigError as e:
        print(e, file=sys.stderr)
        return 1
    try:
        targets = list(a.rover)
        if a.all:
            targets += [r for r in rovers_alive(session) if r not in targets]
            if not targets:
                print(f"rowpilot {command}: no rover is up (no rover/*/alive token)", file=sys.stderr)
                return 1
        targets = targets or [namespace]
        who = a.operator or operator_name()
        results = []
        threads = [threading.Thread(target=lambda ns=ns: results.append(
            send(session, ns, command, who, a.reason, "cli", a.timeout))) for ns in targets]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for r in sorted(results, key=lambda r: r.namespace):
            print(report(r), flush=True)
        return 0 if all(r.confirmed for r in results) else 1
    finally:
        session.close()


def stop_main(argv: list[str]) -> int:
    return _main("stop", argv)


def pause_main(argv: list[str]) -> int:
    return _main("pause", argv)


def resume_main(argv: list[str]) -> int:
    return _main("resume", argv)
