"""The recorder as a graph node: `run: rowpilot.recorder` in graph.yaml.

```yaml
  - name: recorder
    run: rowpilot.recorder
    params: {output: field.mcap, keys: ["rover/1/**"], split_s: 600}
```

It subscribes to its key expressions directly on the node's Zenoh session (it records whatever is
on the bus, not declared inputs) and reports its counts through the node's health: received,
processed (written), dropped (queue full) and the `seq_gaps` counter.
"""
from __future__ import annotations

import dataclasses
import os
import time

from rowpilot.messages import encode
from rowpilot.messages.common import Health
from rowpilot.recorder.writer import Recorder, RecorderParams, shm_frame_keys

Params = RecorderParams


def health_message(rec: Recorder, name: str, rate_hz: float, seq: int) -> bytes:
    """The recorder's heartbeat (rowpilot.messages.common.Health), JSON bytes."""
    written = sum(s.count for s in rec.stats.values())
    return encode(Health(
        stamp_ns=time.time_ns(), seq=seq, node=name, state="running", pid=os.getpid(), rate_hz=float(rate_hz),
        received=rec.received, processed=written, dropped=rec.dropped, errors=rec.errors,
        last_error=rec.last_error,
        counters={"seq_gaps": sum(s.seq_gaps for s in rec.stats.values()), "files": len(rec.files),
                  "queue_high_water_bytes": rec.queue_high_water, "duplicate_frames": rec.duplicates}))


def _session_of(node):
    for attr in ("session", "zenoh", "bus"):
        s = getattr(node, attr, None)
        if s is not None and hasattr(s, "declare_subscriber"):
            return s
    raise RuntimeError("the node runtime exposes no Zenoh session (node.session) for the recorder to subscribe with")


def main(node) -> None:
    """Records until stopped. A file that cannot be written (disk full, permission) is said once, with
    its cause, in the log and in health (state "error", errors, last_error); the recorder stays up
    (the graph drives on) and exits 1 at the end, so the launcher's exit code says a node failed."""
    params = node.params(Params)
    if not params.frame_keys:  # the graph's camera streams through shared memory, not Zenoh copies
        params = dataclasses.replace(params, frame_keys=shm_frame_keys(node.namespace, params.keys),
                                     namespace=node.namespace)
    params = dataclasses.replace(params, frames_domain=node.spec.bus.frames_domain)
    rec = Recorder(params)
    try:
        rec.start(_session_of(node))
    except OSError as e:
        node.report_state("error")
        node.error(f"{params.output}: cannot record ({e.strerror or e}); nothing is recorded", log=False)
        node.log.error("%s", node.last_error)
        for _ in node.every(0.5):
            pass
        raise SystemExit(1)
    node.log.info("recording to %s", rec.files[0])
    reported = {"dropped": 0, "seq_gaps": 0, "written": 0, "errors": 0}
    said_broken = False
    try:
        for _ in node.every(0.5):
            now = {"dropped": rec.dropped, "seq_gaps": sum(s.seq_gaps for s in rec.stats.values()),
                   "written": sum(s.count for s in rec.stats.values()), "errors": rec.errors}
            for k, v in now.items():
                if v > reported[k] and k != "errors":
                    node.count(k, v - reported[k])
            if now["errors"] > reported["errors"]:
                # a broken file is said once (a log line); other errors (a sample that did not
                # decode) only count, with the last one in last_error
                node.error(rec.last_error, n=now["errors"] - reported["errors"], log=False)
                if rec.broken and not said_broken:
                    said_broken = True
                    node.report_state("error")
                    node.log.error("%s", rec.last_error)
            reported = now
            if node.stopping:
                break
    finally:
        files = rec.stop()
        if rec.broken:
            node.log.error("recording failed: %s", rec.last_error)
        else:
            node.log.info("recorded %s", ", ".join(files))
    if rec.broken:
        raise SystemExit(1)
