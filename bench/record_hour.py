"""Memory of the recorder over an hour of the default graph's traffic, in minutes of wall time.

    python bench/record_hour.py [--template out/session_000.mcap] [--minutes 60] [--camera-hz 5]
                                [--image-format jpeg] [--split-s 600] [--keep DIR]

Traffic: every key of a recording of the default graph (`rowpilot launch graph.yaml` writes
out/session_000.mcap), each at its recorded rate, its recorded payloads cycled and re-stamped (JSON
messages decoded and re-encoded with fresh stamp_ns and seq; frames decoded back to pixels from the
recording's JPEG/PNG, so they are the simulator's real 640x480 images, re-encoded by the recorder).
The camera and what follows it (camera/*, sim/truth, rows, bolls, edge, headland) run at the
graph's camera rate (`--camera-hz`, default graph.yaml's camera rate_hz) rather than the rate of the
template, whose simulator may have run slow on a loaded machine.

The real recorder (rowpilot.recorder.writer.Recorder, the graph's params: image_format jpeg, split
every 600 s) takes it through `put()`, its entry point after the Zenoh / shared-memory callbacks
(the bus is not part of this: no subscriber, no transport), with synthetic log times: one simulated
second is put, then the writer is waited for, so the queue holds about a second of traffic as it
does live, and the hour passes as fast as the writer can write it. Closed split files are checked
(summary readable, message counts) and deleted as it goes (`--keep DIR` keeps them there).

RSS (psutil, the whole process: the template frames and the producer included) is sampled every
50 ms: at the start (template loaded, recorder started), its maximum, at the end (before stop), and
the growth per simulated 10 minutes (least-squares slope of RSS against simulated time, after the
first file). Python's own allocations (tracemalloc would slow this 3x) are not separated here;
tests/recorder/test_memory.py does that.

Last line: `summary: rss_start_mb=<x> rss_max_mb=<x> rss_end_mb=<x> rss_growth_mb_per_10min=<x>
simulated_s=<n> messages=<n> files=<n>`.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import yaml

REPO = Path(__file__).resolve().parents[1]
CAMERA_FOLLOWERS = ("camera/", "sim/truth", "rows", "bolls", "edge", "headland")  # relative keys at the camera rate
T0 = 1_800_000_000_000_000_000


def graph_params() -> dict:
    g = yaml.safe_load((REPO / "graph.yaml").read_text())
    nodes = {n["name"]: n for n in g["nodes"]}
    return {"namespace": g.get("namespace", ""), "camera_hz": float(nodes["camera"]["params"].get("rate_hz", 5)),
            "recorder": dict(nodes["recorder"]["params"])}


def streams_from_recording(path: str, namespace: str, camera_hz: float, max_templates: int = 40):
    """One Stream per recorded key (derived Foxglove channels left out), at its recorded rate (the
    camera's followers at camera_hz), with up to max_templates of its recorded payloads."""
    import msgspec

    from rowpilot.messages import type_from_encoding
    from rowpilot.messages.camera import unpack_frame
    from rowpilot.recorder.reader import McapReader
    from rowpilot.recorder.replay import outgoing
    from rowpilot.recorder.testkit import Stream

    per_key: dict[str, list] = {}
    enc_of: dict[str, str] = {}
    with McapReader(path) as rd:
        s = rd.require_summary()
        span_s = max((s.statistics.message_end_time - s.statistics.message_start_time) / 1e9, 1e-3)
        counts = {s.channels[c].topic: n for c, n in s.statistics.channel_message_counts.items()}
        for m in rd.messages():
            out = outgoing(m)
            if out is None:
                continue
            lst = per_key.setdefault(out.key, [])
            if len(lst) < max_templates:
                lst.append(out.payload)
                enc_of[out.key] = out.encoding
    streams = []
    for key, payloads in per_key.items():
        rel = key[len(namespace) + 1:] if namespace and key.startswith(namespace + "/") else key
        rate = counts.get(key, len(payloads)) / span_s
        if rel.startswith(CAMERA_FOLLOWERS):
            rate = camera_hz
        elif counts.get(key, 0) < 3:  # a log line or two: once a minute
            rate = 1 / 60
        enc = enc_of[key]
        cls = type_from_encoding(enc)
        templates = []
        for p in payloads:
            if rel.startswith("camera/") and p[:4] == b"RPFR":
                f = unpack_frame(p, key)
                templates.append(type(f)(0, 0, f.encoding, np.ascontiguousarray(f.data)))
            elif cls is not None:
                try:
                    templates.append(msgspec.json.decode(p, type=cls))
                except (msgspec.DecodeError, msgspec.ValidationError):
                    templates.append(p)
            else:
                templates.append(p)
        streams.append(Stream(key, enc, rate, templates))
    return sorted(streams, key=lambda st: st.key), span_s


def mb(x: float) -> float:
    return x / 2**20


def main(argv=None) -> int:
    gp = graph_params()
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--template", default=str(REPO / "out" / "session_000.mcap"),
                    help="a recording of the default graph (rowpilot launch graph.yaml writes out/session_000.mcap)")
    ap.add_argument("--minutes", type=float, default=60.0, help="simulated minutes")
    ap.add_argument("--camera-hz", type=float, default=gp["camera_hz"])
    ap.add_argument("--image-format", default=gp["recorder"].get("image_format", "raw"))
    ap.add_argument("--split-s", type=float, default=float(gp["recorder"].get("split_s", 600)))
    ap.add_argument("--keep", help="keep the split files in this folder (default: checked, then deleted)")
    a = ap.parse_args(argv)

    from rowpilot.messages.camera import Frame
    from rowpilot.recorder.reader import McapReader
    from rowpilot.recorder.testkit import push_traffic
    from rowpilot.recorder.writer import Recorder, RecorderParams

    if not Path(a.template).exists():
        print(f"no template recording at {a.template}: run the default graph once "
              f"(`rowpilot launch graph.yaml --duration 60` writes out/session_000.mcap) or pass --template",
              file=sys.stderr)
        return 2
    proc = psutil.Process()
    rss0 = proc.memory_info().rss
    streams, span = streams_from_recording(a.template, gp["namespace"], a.camera_hz)
    per_s = sum(st.rate_hz for st in streams)
    frame_streams = [st for st in streams if isinstance(st.templates[0], Frame)]
    print(f"template: {a.template} ({span:.1f} s, {len(streams)} keys), {per_s:.0f} messages/s at "
          f"camera {a.camera_hz:g} Hz; frames: " + ", ".join(
              f"{st.key} {st.templates[0].data.shape[1]}x{st.templates[0].data.shape[0]} {st.templates[0].encoding}"
              for st in frame_streams))
    print(f"recorder: image_format={a.image_format} split_s={a.split_s:g}; process RSS before the template "
          f"{mb(rss0):.0f} MB")

    out_dir = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="record_hour_"))
    out_dir.mkdir(parents=True, exist_ok=True)
    params = RecorderParams(output=str(out_dir / "hour.mcap"), image_format=a.image_format, split_s=a.split_s)
    rec = Recorder(params).start()
    total_s = int(round(a.minutes * 60))
    # the largest RSS seen during each simulated second, allocated up front: a list appended to
    # every 50 ms would itself grow by ~4 MB over the hour's 25 minutes of wall time
    per_second = np.zeros(total_s + 1, dtype=np.int64)
    peak = [0]
    stop = threading.Event()
    sim_now = [0]

    def sampler():
        while not stop.is_set():
            r = proc.memory_info().rss
            peak[0] = max(peak[0], r)
            i = sim_now[0]
            if r > per_second[i]:
                per_second[i] = r
            stop.wait(0.05)

    checked: dict[str, int] = {}
    disk = [0]

    def check_closed(final: bool = False):
        for f in (rec.files if final else rec.files[:-1]):
            if f in checked or not os.path.exists(f):
                continue
            with McapReader(f) as rd:
                s = rd.require_summary()  # a closed file has its summary and footer
                checked[f] = s.statistics.message_count
            disk[0] += os.path.getsize(f)
            if not a.keep:
                os.remove(f)

    wall0 = time.monotonic()
    last_print = [wall0]

    def on_second(done_s: int):
        sim_now[0] = done_s
        check_closed()
        if done_s % 600 == 0 or time.monotonic() - last_print[0] > 30:
            last_print[0] = time.monotonic()
            print(f"  simulated {done_s:5d} s ({done_s / 60:4.1f} min) after {time.monotonic() - wall0:6.1f} s wall: "
                  f"RSS {mb(proc.memory_info().rss):6.1f} MB, files {len(rec.files)}, queue high water "
                  f"{mb(rec.queue_high_water):.1f} MB", flush=True)

    rss_start = proc.memory_info().rss
    th = threading.Thread(target=sampler, daemon=True)
    th.start()
    n = push_traffic(rec, streams, T0, total_s, on_second=on_second)
    rss_end = proc.memory_info().rss
    stop.set()
    th.join()
    wall = time.monotonic() - wall0
    rec.stop()
    check_closed(final=True)
    rss_after_stop = proc.memory_info().rss

    written = sum(checked.values())
    main_written = sum(s.count for s in rec.stats.values())
    print(f"pushed {n} samples ({sum(st.sent_bytes for st in streams) / 1e9:.2f} GB) for {total_s} simulated s "
          f"in {wall:.1f} s wall ({total_s / wall:.1f}x real time); written {main_written} "
          f"(+{written - main_written} derived Foxglove messages), dropped {rec.dropped}, errors {rec.errors}"
          f"{' (' + str(rec.last_error) + ')' if rec.last_error else ''}; {len(rec.files)} files, "
          f"{disk[0] / 1e9:.2f} GB on disk ({'kept in ' + str(out_dir) if a.keep else 'each deleted once checked'})")
    # growth: slope of RSS over simulated time, after the first file (the first split is the warm-up);
    # within a file the chunk index builds up and a split frees it: whole files average that out
    warm = int(min(a.split_s, total_s / 2))
    xs = np.arange(total_s + 1)[warm:]
    ys = per_second[warm:].astype(np.float64)
    keep = ys > 0
    slope = float(np.polyfit(xs[keep], ys[keep], 1)[0]) if keep.sum() > 10 else float("nan")
    growth = mb(slope * 600)
    print("largest RSS in each simulated 10 minutes: " + ", ".join(
        f"{t // 60}-{min(t + 600, total_s) // 60} min {mb(per_second[t:t + 600].max()):.1f} MB"
        for t in range(0, total_s, 600)))
    print(f"RSS start {mb(rss_start):.1f} MB, max {mb(peak[0]):.1f} MB, end {mb(rss_end):.1f} MB, after stop "
          f"{mb(rss_after_stop):.1f} MB; growth {growth:+.2f} MB per simulated 10 min (after the first {warm:.0f} s)")
    if not a.keep:
        shutil.rmtree(out_dir, ignore_errors=True)
    ok = rec.dropped == 0 and main_written == n and not rec.errors
    print(f"summary: rss_start_mb={mb(rss_start):.1f} rss_max_mb={mb(peak[0]):.1f} rss_end_mb={mb(rss_end):.1f} "
          f"rss_growth_mb_per_10min={growth:.2f} simulated_s={total_s} messages={n} files={len(rec.files)}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
