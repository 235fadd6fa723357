"""`rowpilot replay FILE --through graph.yaml -o OUT.mcap`: the recording through the graph, in lockstep.

Launches the graph's algorithm nodes (recorder/lockstep.py says which, and the protocol) with a
driven clock on a private hub, feeds them the recording one message at a time and writes what they
publish to OUT.mcap with the recorded times, deterministically (recorder.writer with
deterministic=True: chunks cut by size and log time only, fixed codecs).
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import threading
import time

from rowpilot.errors import ConfigError, RecordingError, RowpilotError
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.replay import key_matches, outgoing

CALIBRATION_TYPES = ("CameraInfo",)  # fed before the rest (see run_through)
REPLAY_INFO_KEY = "replay/graph"  # under the namespace: one JSON message saying what was replayed, and how


@dataclasses.dataclass
class DeterministicResult:
    output: str
    steps: int
    outputs: int
    wall_s: float
    nodes: tuple[str, ...]
    fed: tuple[str, ...] = ()  # the recorded keys fed to the nodes (the sources' outputs)
    produced: tuple[str, ...] = ()  # the keys the re-run nodes publish: what --verify compares
    producers: dict = dataclasses.field(default_factory=dict)  # key -> node
    window: tuple[int | None, int | None] = (None, None)  # log times replayed, [start, end)
    clock: str = "log time"  # where the graph's time came from: "log time" or the recorded clock key

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else float("inf")


def parse_swaps(items) -> tuple[tuple[str, str], ...]:
    out = []
    for it in items:
        node, sep, module = it.partition("=")
        if not sep or not node or not module:
            raise ConfigError("--swap", None, it, "expected NODE=MODULE (a node of the graph and the Python module to run instead)")
        out.append((node, module))
    return tuple(out)


def replay_graph(graph_path: str, *, profile: str | None = None, sets=(), swaps=()):
    """The graph as the replay runs it: the profile and --set applied, each --swap NODE=MODULE put
    in, and then every node's module and parameters checked (a swapped module with the node's params)."""
    from rowpilot.graph import load_graph
    from rowpilot.params import check_params
    from rowpilot.spec import resolve_module

    graph = load_graph(graph_path, profile=profile, sets=list(sets), check_modules=False)
    names = [d.name for d in graph.nodes]
    for node, module in swaps:
        if node not in names:
            raise ConfigError("--swap", None, node, f"no node named {node!r} (nodes: {', '.join(names)})")
        graph.nodes[names.index(node)] = dataclasses.replace(graph.node(node), run=module, cmd=None)
    for d in graph.nodes:
        if d.run is None:
            continue
        try:
            _, _, Params = resolve_module(d.run)
        except Exception as e:  # noqa: BLE001 -- whatever the import raised, it is the user's to see
            raise ConfigError(d.where or graph_path, None, f"nodes.{d.name}.run",
                              f"module {d.run!r} does not import: {type(e).__name__}: {e}") from None
        problems = check_params(Params, d.params) if Params is not None else {}
        if problems:
            p, why = next(iter(problems.items()))
            raise ConfigError(d.where or graph_path, None, f"nodes.{d.name}.params.{p}", f"{d.run}: {why}")
    return graph


def run_through(recording: str, graph_path: str, output: str, *, keys: tuple[str, ...] = (),
                start_s: float | None = None, end_s: float | None = None, sets: tuple[str, ...] = (),
                swaps: tuple[tuple[str, str], ...] = (), nodes: tuple[str, ...] = (), profile: str | None = None,
                max_messages: int | None = None,
                step_timeout_s: float = 10.0, progress: bool = False, log=None, gate=None) -> DeterministicResult:
    """gate: paces the feeding and sees what is fed and made (recorder/foxglove_replay.py's ThroughGate:
    `replay --through --foxglove`); None feeds as fast as the nodes go."""
    from rowpilot.bus import BusConfig, free_port, open_session
    from rowpilot.frames import FRAME_ENCODING
    from rowpilot.keys import full_key
    from rowpilot.launch import Launcher
    from rowpilot.messages import decode
    from rowpilot.messages.common import Clock
    from rowpilot.recorder.lockstep import LockstepDriver, Topology, lockstep_graph
    from rowpilot.recorder.writer import Recorder, RecorderParams

    graph = replay_graph(graph_path, profile=profile, sets=sets, swaps=swaps)
    g = lockstep_graph(graph, f"tcp/127.0.0.1:{free_port()}", nodes)
    if not g.nodes:
        raise ConfigError(graph_path, None, "nodes", "the graph has no processing node to re-run (all are "
                          "sources, recorders or viewers: recorder/lockstep.py's node_role)")
    topo = Topology.from_graph(g)
    clock_key = full_key(graph.namespace, "clock")
    with McapReader(recording) as rd:
        s = rd.require_summary()
        channels = [c for c in s.channels.values() if "rowpilot.derived_from" not in c.metadata]
        recorded = {c.metadata.get("zenoh.key", c.topic) for c in channels}
        # fed: what the re-run nodes read and none of them makes (the sources' outputs, and those of
        # nodes left out by --nodes); the recorded outputs of re-run nodes are the reference
        fed = {k for k in recorded if k in topo.readers and k not in topo.producer
               and (not keys or key_matches(keys, k))}
        if not fed:
            raise RecordingError(f"{recording}: none of its keys is read by the re-run nodes "
                                 f"{', '.join(topo.nodes)} (they read {', '.join(sorted(topo.readers))})")
        # a graph whose source drives the clock (the simulator's sim_steer): its recorded ticks are
        # the nodes' time, as they were live; otherwise each message's log time is
        recorded_clock = clock_key in recorded and clock_key not in topo.producer
        topics = {c.topic for c in channels if c.metadata.get("zenoh.key", c.topic) in fed
                  or (recorded_clock and c.metadata.get("zenoh.key", c.topic) == clock_key)}
        encodings = {}
        for c in channels:
            k = c.metadata.get("zenoh.key", c.topic)
            if k in fed:
                enc = c.metadata.get("zenoh.encoding", "")
                if c.metadata.get("rowpilot.kind") == "frame" and enc in ("", "zenoh/bytes"):
                    enc = FRAME_ENCODING
                encodings[k] = enc
        t_first = s.statistics.message_start_time if s.statistics else 0
        start_ns = t_first + int(start_s * 1e9) if start_s is not None else None
        end_ns = t_first + int(end_s * 1e9) if end_s is not None else None
        first = next((m for m in rd.messages(start_ns, end_ns, topics)
                      if m.channel.metadata.get("zenoh.key", m.channel.topic) in fed), None)
        if first is None:
            raise RecordingError(f"{recording}: no message of {', '.join(sorted(fed))} in the window")
        first_tick = next((m for m in rd.messages(start_ns, end_ns, topics)
                           if m.channel.metadata.get("zenoh.key", m.channel.topic) == clock_key), None)
        if first_tick is None:
            recorded_clock = False
        now_ns = decode(first_tick.data, Clock).stamp_ns - 1 if recorded_clock else first.log_time - 1

        if os.path.isfile(output):  # -o names the file: a replay's output is overwritten, not kept beside
            os.remove(output)
        launcher = Launcher(g, out=log or sys.stderr)
        lt = threading.Thread(target=launcher.run, name="launcher", daemon=True)
        lt.start()
        session = None
        rec = Recorder(RecorderParams(output=output, keys=(), deterministic=True, json_codec="zstd",
                                      frame_codec="zstd", queue_bytes=512 << 20)).start()
        driver = None
        try:
            deadline = time.monotonic() + 20
            while launcher.session is None and time.monotonic() < deadline:
                time.sleep(0.02)
            session = open_session(BusConfig(hub=g.bus.hub))
            def sink(k, e, p, t):
                ok = rec.put(k, e, p, t, block=True)
                if gate is not None:
                    gate.emit(k, e, p, t)
                return ok

            driver = LockstepDriver(session, g.namespace, topo, sink, step_timeout_s=step_timeout_s)
            driver.wait_ready(sorted(encodings.items()), prime_ns=now_ns)
            # what was replayed, and how: `rowpilot diff` names the publishers and the change from it
            rec.put(full_key(graph.namespace, REPLAY_INFO_KEY), "application/json",
                    json.dumps({"recording": recording, "graph": graph_path, "profile": profile, "sets": list(sets),
                                "swaps": [f"{n}={m}" for n, m in swaps], "fed": sorted(fed),
                                "nodes": {d.name: {"run": d.run, "outputs": sorted(d.outputs.values())} for d in g.nodes}},
                               sort_keys=True).encode(), min(first.log_time, first_tick.log_time if recorded_clock else first.log_time),
                    block=True)
            if gate is not None:
                t_last = s.statistics.message_end_time if s.statistics else first.log_time
                gate.start(first.log_time, min(end_ns, t_last) if end_ns is not None else t_last,
                           name=f"rowpilot replay {recording} --through {graph_path}", summary=s,
                           keys=fed | set(topo.producer))
            t0 = time.monotonic()
            # each camera's first calibration goes first: nodes wait for it before they take a frame
            # (a frame recorded before it would wait for a node that waits for the calibration)
            early = {}
            for m in rd.messages(start_ns, end_ns, topics):
                key = m.channel.metadata.get("zenoh.key", m.channel.topic)
                if m.channel.metadata.get("rowpilot.type") in CALIBRATION_TYPES and key in fed and key not in early:
                    early[key] = (m.log_time, m.sequence)
                    if gate is not None:
                        gate.emit(key, encodings[key], bytes(m.data), first.log_time)
                    driver.step(key, encodings[key], bytes(m.data), first.log_time, m.sequence,
                                clock_ns=now_ns if recorded_clock else None)
            for m in rd.messages(start_ns, end_ns, topics):
                key = m.channel.metadata.get("zenoh.key", m.channel.topic)
                if early.get(key) == (m.log_time, m.sequence):
                    continue
                if key == clock_key and recorded_clock:
                    now_ns = decode(m.data, Clock).stamp_ns
                    driver.clock(now_ns, m.log_time)
                    continue
                out = outgoing(m)
                if out is None:
                    continue
                if gate is not None:
                    gate.before(m.log_time)
                    gate.emit(out.key, out.encoding, out.payload, m.log_time)
                driver.step(out.key, out.encoding, out.payload, m.log_time, m.sequence,
                            clock_ns=now_ns if recorded_clock else None)
                if max_messages is not None and driver.stats.steps >= max_messages:
                    break
                if progress and driver.stats.steps % 10 == 0:
                    sys.stderr.write(f"\r{driver.stats.steps} steps, {driver.stats.outputs} outputs")
                    sys.stderr.flush()
            wall = time.monotonic() - t0
        finally:
            if driver is not None:
                driver.close()
            rec.stop()
            launcher.request_stop()
            lt.join(15)
            if session is not None:
                session.close()
        if progress:
            sys.stderr.write("\n")
        if gate is not None:
            gate.finish()
        if rec.last_error:
            raise RecordingError(rec.last_error)
        return DeterministicResult(rec.files[0] if rec.files else output, driver.stats.steps, driver.stats.outputs, wall, topo.nodes,
                                   fed=tuple(sorted(fed)), produced=tuple(sorted(topo.producer)),
                                   producers=dict(topo.producer), window=(start_ns, end_ns),
                                   clock=clock_key if recorded_clock else "log time")


def deterministic_main(a) -> int:
    """`rowpilot replay FILE --through GRAPH -o OUT [--verify [REF]]` (argparse namespace from recorder.cli)."""
    if not a.output:
        print("rowpilot replay: --through needs -o OUT.mcap (where the graph's outputs go)", file=sys.stderr)
        return 2
    gate = None
    if getattr(a, "foxglove", None) is not None:
        from rowpilot.recorder.foxglove_replay import ThroughGate

        if a.rate <= 0:
            print("rowpilot replay: --foxglove plays at a speed: --rate must be > 0", file=sys.stderr)
            return 2
        gate = ThroughGate(a.foxglove, a.foxglove_host, a.rate)
    try:
        r = run_through(a.file, a.through, a.output, keys=tuple(a.keys), start_s=a.start, end_s=a.end,
                        sets=tuple(a.set), swaps=parse_swaps(a.swap), profile=a.profile,
                        nodes=tuple(n for item in a.nodes for n in item.split(",") if n),
                        progress=not a.no_progress and gate is None, gate=gate)
    except RowpilotError as e:
        print(f"rowpilot replay: {e}", file=sys.stderr)
        return 1
    except RuntimeError as e:  # foxglove-sdk: "FoxgloveError: Failed to bind port: ..."
        if gate is None or gate.server is not None:
            raise
        print(f"rowpilot replay: --foxglove {a.foxglove_host}:{a.foxglove}: cannot listen ({e})", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("rowpilot replay: interrupted; the output is what the nodes made so far", file=sys.stderr)
        return 130
    print(f"{r.output}: {r.steps} recorded messages through {', '.join(r.nodes)}, {r.outputs} outputs, "
          f"{r.wall_s:.2f} s ({r.steps_per_s:.1f} messages/s); fed {', '.join(r.fed)}; time from {r.clock}",
          file=sys.stderr)
    if a.verify is None:
        return 0
    from rowpilot.recorder.diff import diff_files, format_report

    reference = a.verify or a.file
    try:
        d = diff_files(reference, r.output, keys=r.produced, window=r.window, producers=r.producers)
    except RowpilotError as e:
        print(f"rowpilot replay: --verify: {e}", file=sys.stderr)
        return 1
    print(format_report(d))
    return 0 if d.identical else 1
