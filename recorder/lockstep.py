"""Deterministic replay through a graph: the lockstep protocol, both sides.

`rowpilot replay FILE --through graph.yaml -o OUT.mcap` re-runs the graph's processing nodes
(`node_role` below: all but the sources, the recorder and the viewers) on a recording so that two
runs give the same OUT files whatever the machine's speed or load (byte-identical, but for fields
that measure wall time, rowpilot.recorder.diff's WALL_TIME_FIELDS), and as fast as the nodes allow.
The protocol (all keys under the graph's namespace):

    clock              Clock(stamp_ns)  driver -> nodes   the graph's time (nodes run a DrivenClock)
    <source key>       recorded payload driver -> nodes   one recorded message at a time
    node/<name>/ack    Ack              node -> driver    "I have finished with my last input"

Driver (this module, `LockstepDriver`), for each recorded message m on a key some node reads:
  1. when m.log_time differs from the last tick: publish Clock(stamp_ns = m.log_time, seq = k) and
     wait for a clock Ack (key = the clock key, input_seq = k) from every node. A node receives
     other nodes' outputs over other links than the driver's clock, so without this a node could
     take an input before the tick that goes with it arrived, and read the previous time. A
     timer-driven node's tick Ack carries the outputs its timer published on that tick (steps 3-5
     apply to them too; they are written with log_time = the tick's time);
  2. publish m; expect one Ack per node that reads m's key;
  3. on every output sample of a graph node: keep it, and expect one Ack per node that reads it;
  4. on Ack(node, outputs=n): one expected Ack of that node is done; that node owes n outputs;
  5. the step is over when no Ack is expected and every node's outputs have arrived; then the
     step's outputs are written in a fixed order (the graph's node order, then each node's own
     publish order) with log_time = m.log_time, and the next message goes out.
  A node that does not answer within `step_timeout_s` stops the replay with its name and input.

Why this is deterministic: every node sees exactly the same inputs in the same order (FIFO, nothing
dropped, one recorded message in flight), the same clock readings, and takes its random seeds from
params; the file's bytes depend only on what was published and the fixed write order. Why it is
sound: Zenoh keeps the order of one session's samples on the way to another, so a node's outputs
reach the driver before its Ack; frames that travel by shared memory are covered by Ack.outputs.

Node side (the runtime's job in lockstep mode, `ROWPILOT_LOCKSTEP=1` in the node's environment;
rowpilot.lockstep is that side, `Acker` there the reference implementation):
  - every input queue is FIFO and unbounded (no latest-only replacement, no drops);
  - count each message published (JSON or frame) since the previous Ack;
  - when the node comes back for its next input (`inputs()` / `synced()` asks for one) after having
    been handed one, publish Ack(node, key, input_seq, outputs) for the one it finished; also when
    the input iterator ends;
  - an input the node reads as state (`latest()`, `wait_for()`), or does not read at all while it
    iterates others or runs a timer (the rows node's rgb when it works on depth), is acked on
    arrival; while main waits in `wait_for(x)` for x's first message, other inputs are acked and
    not kept (a recording without the headland camera's calibration: the headland node never
    starts, and the replay goes on). The driver feeds each camera's first CameraInfo first, so a
    node that waits for its calibration is not handed frames before it;
  - on each Clock tick: advance the DrivenClock, then publish Ack(node, key=<ns>/clock,
    input_seq=tick.seq, outputs=0) at once (from the clock callback; it does not reset the output
    count); the driver also uses this to wait until every node hears it before the first step.
    Exceptions (rowpilot.lockstep.Lockstep): ticks are held until the node's main first waits for
    anything; and a node in an `every()` loop acks a tick that makes its timer due only once the
    loop has run and sleeps again, with the outputs it published. Timers start on the first tick
    after the driver's priming tick. A node that iterates inputs and runs a timer on another
    thread is not supported;
  - read time only from the DrivenClock.
"""
from __future__ import annotations

import collections
import dataclasses
import os
import queue
import time
from dataclasses import dataclass, field

import msgspec
import zenoh

from rowpilot.errors import ConfigError, RecordingError
from rowpilot.lockstep import LOCKSTEP_ENV
from rowpilot.messages import Message, encode, encoding_for, register
from rowpilot.messages.common import Ack, Clock
from rowpilot.recorder.publishers import Publishers

@dataclass(frozen=True)
class Topology:
    """Which node reads and writes which full key (from the graph)."""

    nodes: tuple[str, ...]  # in graph order: the write order of a step's outputs
    readers: dict[str, tuple[str, ...]]  # key -> nodes that read it (one entry per input)
    producer: dict[str, str]  # key -> node that publishes it

    @classmethod
    def from_graph(cls, graph) -> "Topology":
        readers: dict[str, list[str]] = collections.defaultdict(list)
        producer: dict[str, str] = {}
        for d in graph.nodes:
            for inp in d.inputs.values():
                readers[inp.key].append(d.name)
            for key in d.outputs.values():
                producer[key] = d.name
        return cls(tuple(d.name for d in graph.nodes), {k: tuple(v) for k, v in readers.items()}, producer)


@dataclass
class StepStats:
    steps: int = 0
    ticks: int = 0  # recorded clock ticks (LockstepDriver.clock)
    outputs: int = 0
    wall_s: float = 0.0
    per_node_acks: dict = field(default_factory=lambda: collections.Counter())


class LockstepDriver:
    """Drives a running lockstep graph with recorded messages and collects its outputs.

    session: a Zenoh session on the graph's bus. topology: from the graph (the nodes that run).
    write(key, encoding, payload, log_time_ns): where a finished step's outputs go, in order.
    """

    def __init__(self, session: zenoh.Session, namespace: str, topology: Topology, write, *,
                 step_timeout_s: float = 10.0):
        self.session = session
        self.ns = namespace.strip("/")
        self.topo = topology
        self.write = write
        self.step_timeout_s = step_timeout_s
        self._events: queue.Queue = queue.Queue()
        self._subs = []
        self._pubs = Publishers(session)
        self.stats = StepStats()
        self._arrival = 0
        for key in topology.producer:
            self._subs.append(session.declare_subscriber(key, self._on_output))
        self._subs.append(session.declare_subscriber(f"{self.ns}/node/*/ack", self._on_ack))
        self._clock_key = f"{self.ns}/clock"
        self._tick_seq = 0
        self._last_tick: int | None = None

    def _on_output(self, sample) -> None:
        self._events.put(("out", str(sample.key_expr), str(sample.encoding), sample.payload.to_bytes()))

    def _on_ack(self, sample) -> None:
        try:
            ack = msgspec.json.decode(sample.payload.to_bytes(), type=Ack)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        self._events.put(("ack", ack))

    def _tick(self, stamp_ns: int, log_time_ns: int, timeout_s: float) -> int:
        """Publish Clock(stamp_ns) and settle it: every node acks the tick, and what timer-driven
        nodes publish on it (their tick Ack says how many) is written at log_time_ns, with what their
        readers make of it. Returns the number of outputs written."""
        self._tick_seq += 1
        self._pubs.get(self._clock_key, encoding_for(Clock)).put(encode(Clock(stamp_ns=stamp_ns, seq=self._tick_seq)))
        self._last_tick = stamp_ns
        return self._settle(collections.Counter(), set(self.topo.nodes), log_time_ns, timeout_s,
                            f"clock tick {stamp_ns}")

    def clock(self, stamp_ns: int, log_time_ns: int) -> int:
        """A recorded Clock tick (a graph whose source drives the clock): the graph's time becomes
        stamp_ns; what the nodes publish on it is written at log_time_ns."""
        t0 = time.monotonic()
        self._no_strays()
        n = self._tick(stamp_ns, log_time_ns, self.step_timeout_s) if stamp_ns != self._last_tick else 0
        self.stats.ticks += 1
        self.stats.wall_s += time.monotonic() - t0
        return n

    def _settle(self, expect: collections.Counter, tick_from: set[str], log_time_ns: int, timeout_s: float,
                what: str, key: str | None = None) -> int:
        """Wait until no Ack is expected (`expect`: per node; `tick_from`: nodes whose Ack of the
        current clock tick is due) and every output owed has arrived; then write the outputs in the
        fixed order (graph order, then each node's publish order) at log_time_ns."""
        owed: collections.Counter = collections.Counter()
        got: collections.Counter = collections.Counter()
        outs: dict[str, list] = collections.defaultdict(list)
        delivered: dict[str, list] = collections.defaultdict(list)  # node -> keys handed to it (for errors)
        for n in expect:
            delivered[n].append(key or "?")
        deadline = time.monotonic() + timeout_s
        while tick_from or any(v != 0 for v in expect.values()) or any(got[n] < owed[n] for n in owed):
            left = deadline - time.monotonic()
            try:
                ev = self._events.get(timeout=max(left, 0.0)) if left > 0 else self._events.get_nowait()
            except queue.Empty:
                waiting = sorted(tick_from | {n for n, v in expect.items() if v > 0})
                short = sorted(n for n in owed if got[n] < owed[n])
                why = [f"{n} (of {', '.join(delivered[n]) or 'the tick'})" for n in waiting]
                raise RecordingError(
                    f"lockstep replay: {what}: "
                    + (f"no Ack from {', '.join(why)}" if waiting else f"outputs of {', '.join(short)} missing")
                    + f" within {timeout_s:g} s (is the node running with {LOCKSTEP_ENV}=1?)") from None
            if ev[0] == "ack":
                ack = ev[1]
                if ack.key == self._clock_key:
                    if ack.input_seq == self._tick_seq and ack.node in tick_from:
                        tick_from.discard(ack.node)
                        owed[ack.node] += ack.outputs
                    continue  # else a late duplicate of a priming tick's Ack
                expect[ack.node] -= 1
                owed[ack.node] += ack.outputs
                self.stats.per_node_acks[ack.node] += 1
            else:
                _, okey, oenc, opayload = ev
                node = self.topo.producer.get(okey)
                if node is None:
                    continue
                got[node] += 1
                outs[node].append((okey, oenc, opayload))
                for r in self.topo.readers.get(okey, ()):
                    expect[r] += 1
                    delivered[r].append(okey)
        n = 0
        for node in self.topo.nodes:
            for okey, oenc, opayload in outs.get(node, ()):
                self.write(okey, oenc, opayload, log_time_ns)
                n += 1
        self.stats.outputs += n
        return n

    def wait_ready(self, keys: list[tuple[str, str]], prime_ns: int, timeout_s: float = 30.0) -> None:
        """Wait until every node that will run hears our clock (a priming tick, re-sent until each
        node acks it: a node whose route from the driver is not up yet would miss it; nodes ack it
        once their main waits for input, and timers start on the tick after it) and every key the
        driver publishes has a subscriber."""
        pubs = [self._pubs.get(k, e) for k, e in keys]
        self._tick_seq += 1
        seq = self._tick_seq
        clock = self._pubs.get(self._clock_key, encoding_for(Clock))
        msg = encode(Clock(stamp_ns=prime_ns, seq=seq))
        heard: set[str] = set()
        deadline = time.monotonic() + timeout_s
        while not set(self.topo.nodes) <= heard:
            if time.monotonic() > deadline:
                missing = ", ".join(sorted(set(self.topo.nodes) - heard))
                raise RecordingError(f"lockstep replay: no clock Ack from {missing} within {timeout_s:g} s (is the "
                                     f"graph's clock driven and the node in lockstep mode, {LOCKSTEP_ENV}=1?)")
            clock.put(msg)
            stop = time.monotonic() + 0.05
            while (left := stop - time.monotonic()) > 0:
                try:
                    ev = self._events.get(timeout=left)
                except queue.Empty:
                    break
                if ev[0] == "ack" and ev[1].key == self._clock_key and ev[1].input_seq == seq:
                    heard.add(ev[1].node)
        self._last_tick = prime_ns
        while not all(p.matching_status.matching for p in pubs):
            if time.monotonic() > deadline:
                raise RecordingError("lockstep replay: the graph's nodes never subscribed to the replayed keys")
            time.sleep(0.02)
        while True:  # heartbeats of outputs published while starting are not part of any step
            try:
                self._events.get_nowait()
            except queue.Empty:
                break

    def _no_strays(self) -> None:
        """Nothing may be in flight between steps: a node that publishes on its own (a thread, wall
        time) would make the outputs depend on timing."""
        while True:
            try:
                ev = self._events.get_nowait()
            except queue.Empty:
                return
            if ev[0] == "ack" and ev[1].key == self._clock_key:
                continue  # a late duplicate of a priming tick's Ack
            what = f"an Ack from {ev[1].node}" if ev[0] == "ack" else f"{ev[1]} from {self.topo.producer.get(ev[1], '?')}"
            raise RecordingError(f"lockstep replay: {what} arrived between steps; a node published without an "
                                 f"input or a clock tick")

    def step(self, key: str, encoding: str, payload: bytes, log_time_ns: int, seq: int = 0,
             clock_ns: int | None = None) -> int:
        """Publish one recorded message and wait until the graph has finished with it; returns the
        number of outputs written (with those of the clock tick it needed, if any). The graph's time
        for it is log_time_ns, or clock_ns where the recording's own clock gives the time."""
        t0 = time.monotonic()
        self._no_strays()
        n = 0
        now = log_time_ns if clock_ns is None else clock_ns
        if now != self._last_tick:
            n += self._tick(now, log_time_ns, self.step_timeout_s)
        self._pubs.get(key, encoding).put(payload)
        n += self._settle(collections.Counter(self.topo.readers.get(key, ())), set(), log_time_ns,
                          self.step_timeout_s, f"step at log_time {log_time_ns} ({key} seq {seq})", key)
        self.stats.steps += 1
        self.stats.wall_s += time.monotonic() - t0
        return n

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self._pubs.close()


# What a deterministic replay does with each node of the graph, by the module it runs (one place):
# sources (the camera, GNSS and steering drivers, simulated or real) are replaced by the recording;
# the recorder by the replay's own writer; viewers (a picture, a Foxglove server) are not run, they
# publish nothing the replay could compare. Every other node is processing: it is re-run.
SOURCE_MODULES = frozenset({
    "rowpilot.drivers.sim_camera", "rowpilot.drivers.sim_gnss", "rowpilot.drivers.sim_steer",
    "rowpilot.drivers.oakd", "rowpilot.drivers.files", "rowpilot.drivers.gnss", "rowpilot.drivers.steer",
    "rowpilot.drivers.demo.source",
})
RECORDER_MODULES = frozenset({"rowpilot.recorder"})
VIEWER_MODULES = frozenset({"rowpilot.drivers.monitor", "rowpilot.drivers.live", "rowpilot.drivers.demo.sink"})


def node_role(decl) -> str:
    """'source', 'recorder', 'viewer' or 'processing'. A module outside the tables (a user's own
    driver, a `cmd:` program) is a source when it has no inputs: what it publishes comes from
    outside the graph; otherwise it is processing."""
    run = (decl.run or "").removesuffix(".node")
    if run in SOURCE_MODULES:
        return "source"
    if run in RECORDER_MODULES:
        return "recorder"
    if run in VIEWER_MODULES:
        return "viewer"
    return "processing" if decl.inputs else "source"


def rerun_nodes(graph, only: tuple[str, ...] = ()) -> list:
    """The nodes a replay re-runs: every processing node, or the named ones (each must be one)."""
    processing = [d for d in graph.nodes if node_role(d) == "processing"]
    if not only:
        return processing
    names = {d.name: d for d in graph.nodes}
    for n in only:
        if n not in names:
            raise ConfigError(graph.file, None, "--nodes", f"no node named {n!r} (nodes: {', '.join(names)})")
        if node_role(names[n]) != "processing":
            raise ConfigError(graph.file, None, "--nodes", f"{n} is a {node_role(names[n])} ({names[n].run}): "
                              f"a replay feeds its recorded outputs instead; re-run one of "
                              f"{', '.join(d.name for d in processing)}")
    return [d for d in processing if d.name in only]


def lockstep_graph(graph, hub: str, only: tuple[str, ...] = ()):
    """The graph to launch for a deterministic replay: the re-run nodes (`rerun_nodes`) with a driven
    clock, the lockstep env, every input FIFO and unbounded (nothing may be replaced or dropped),
    on a private hub."""
    keep = []
    for d in rerun_nodes(graph, only):
        inputs = {n: dataclasses.replace(i, queue="fifo", depth=1_000_000) for n, i in d.inputs.items()}
        keep.append(dataclasses.replace(d, inputs=inputs, env={**d.env, LOCKSTEP_ENV: "1"}))
    bus = dataclasses.replace(graph.bus, hub=hub)
    return dataclasses.replace(graph, nodes=keep, clock="driven", bus=bus)


def env_lockstep() -> bool:
    return os.environ.get(LOCKSTEP_ENV) == "1"
