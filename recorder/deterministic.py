"""`rowpilot replay FILE --through graph.yaml -o OUT.mcap`: the recording through the graph, in lockstep.

Launches the graph's algorithm nodes (recorder/lockstep.py says which, and the protocol) with a
driven clock on a private hub, feeds them the recording one message at a time and writes what they
publish to OUT.mcap with the recorded times, deterministically (recorder.writer with
deterministic=True: chunks cut by size and log time only, fixed codecs).
"""
from __future__ import annotations

import dataclasses
import sys
import threading
import time

from rowpilot.errors import ConfigError, RecordingError, RowpilotError
from rowpilot.recorder.reader import McapReader
from rowpilot.recorder.replay import key_matches, outgoing


@dataclasses.dataclass
class DeterministicResult:
    output: str
    steps: int
    outputs: int
    wall_s: float
    nodes: tuple[str, ...]

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else float("inf")


def run_through(recording: str, graph_path: str, output: str, *, keys: tuple[str, ...] = (),
                start_s: float | None = None, end_s: float | None = None, sets: tuple[str, ...] = (),
                max_messages: int | None = None,
                step_timeout_s: float = 10.0, progress: bool = False, log=None) -> DeterministicResult:
    from rowpilot.bus import BusConfig, open_session
    from rowpilot.graph import load_graph
    from rowpilot.launch import Launcher
    from rowpilot.recorder.lockstep import LockstepDriver, Topology, lockstep_graph
    from rowpilot.recorder.writer import Recorder, RecorderParams
    from rowpilot.testing import free_port

    graph = load_graph(graph_path, sets=list(sets))
    with McapReader(recording) as rd:
        s = rd.require_summary()
        recorded = {c.metadata.get("zenoh.key", c.topic) for c in s.channels.values()
                    if "rowpilot.derived_from" not in c.metadata}
        g = lockstep_graph(graph, recorded, f"tcp/127.0.0.1:{free_port()}")
        if not g.nodes:
            raise ConfigError(graph_path, None, "nodes", "no node of the graph reads a recorded key")
        topo = Topology.from_graph(g)
        sources = {k for k in recorded if k in topo.readers and k not in topo.producer
                   and (not keys or key_matches(keys, k))}
        if not sources:
            raise RecordingError(f"{recording}: none of its keys is read by the graph's nodes "
                                 f"(they read {', '.join(sorted(topo.readers))})")
        topics = {c.topic for c in s.channels.values() if c.metadata.get("zenoh.key", c.topic) in sources}
        encodings = {}
        for c in s.channels.values():
            if c.topic in topics:
                k = c.metadata.get("zenoh.key", c.topic)
                enc = c.metadata.get("zenoh.encoding", "")
                if c.metadata.get("rowpilot.kind") == "frame" and enc in ("", "zenoh/bytes"):
                    from rowpilot.recorder.schemas import FRAME_ENCODING

                    enc = FRAME_ENCODING
                encodings[k] = enc
        t_first = s.statistics.message_start_time if s.statistics else 0
        start_ns = t_first + int(start_s * 1e9) if start_s is not None else None
        end_ns = t_first + int(end_s * 1e9) if end_s is not None else None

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
            driver = LockstepDriver(session, g.namespace, topo,
                                    lambda k, e, p, t: rec.put(k, e, p, t, block=True),
                                    step_timeout_s=step_timeout_s)
            first = next(iter(rd.messages(start_ns, end_ns, topics)), None)
            if first is None:
                raise RecordingError(f"{recording}: no message of {', '.join(sorted(sources))} in the window")
            driver.wait_ready(sorted(encodings.items()), prime_ns=first.log_time - 1)
            t0 = time.monotonic()
            for m in rd.messages(start_ns, end_ns, topics):
                out = outgoing(m)
                if out is None:
                    continue
                driver.step(out.key, out.encoding, out.payload, m.log_time, m.sequence)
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
        return DeterministicResult(output, driver.stats.steps, driver.stats.outputs, wall, topo.nodes)


def deterministic_main(a) -> int:
    """`rowpilot replay FILE --through GRAPH -o OUT` (argparse namespace from recorder.cli)."""
    if not a.output:
        print("rowpilot replay: --through needs -o OUT.mcap (where the graph's outputs go)", file=sys.stderr)
        return 2
    try:
        r = run_through(a.file, a.through, a.output, keys=tuple(a.keys), start_s=a.start, end_s=a.end,
                        progress=not a.no_progress)
    except RowpilotError as e:
        print(f"rowpilot replay: {e}", file=sys.stderr)
        return 1
    print(f"{r.output}: {r.steps} recorded messages through {', '.join(r.nodes)}, {r.outputs} outputs, "
          f"{r.wall_s:.2f} s ({r.steps_per_s:.1f} messages/s)", file=sys.stderr)
    return 0
