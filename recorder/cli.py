"""`rowpilot record | replay | info | recover`: argv in, exit code out (see rowpilot/cli.py)."""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time

from rowpilot.errors import RecordingError, RowpilotError

MB = 1 << 20


def _bus(connect: list[str] | None, listen: list[str] | None = None):
    from rowpilot.bus import BusConfig

    kw = {}
    if connect:
        kw["hub"] = connect[0]
        kw["connect"] = tuple(connect[1:])
    if listen:
        kw["listen"] = tuple(listen)
    return BusConfig(**kw)


def _session(connect: list[str] | None, listen: list[str] | None = None):
    from rowpilot.bus import open_session

    return open_session(_bus(connect, listen))


def _fail(prog: str, e: Exception) -> int:
    print(f"rowpilot {prog}: {e}", file=sys.stderr)
    return 1


# -- record ----------------------------------------------------------------------------------------
def record_main(argv: list[str]) -> int:
    from rowpilot.recorder.writer import Recorder, RecorderParams

    ap = argparse.ArgumentParser(prog="rowpilot record", description="Record Zenoh keys to MCAP.")
    ap.add_argument("keys", nargs="*", default=["**"], help="key expressions (default: everything)")
    ap.add_argument("-o", "--output", required=True, help="FILE.mcap (with splitting: FILE_000.mcap, ...)")
    ap.add_argument("--namespace", default="", help="prefix for relative key patterns and the health key")
    ap.add_argument("--connect", action="append", help="Zenoh endpoint of the graph (default tcp/127.0.0.1:7447)")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0: until Ctrl-C)")
    ap.add_argument("--split-size-mb", type=float, default=0.0, help="new file past this size")
    ap.add_argument("--split-duration", type=float, default=0.0, help="new file past this many seconds")
    ap.add_argument("--frame-codec", default="auto", choices=["auto", "zstd", "lz4", "none"])
    ap.add_argument("--json-codec", default="zstd", choices=["zstd", "lz4", "none"])
    ap.add_argument("--image-format", default="raw", choices=["raw", "jpeg", "png"])
    ap.add_argument("--jpeg-quality", type=int, default=90, help="of --image-format jpeg frames (1-100)")
    ap.add_argument("--depth-format", default="auto", choices=["auto", "raw", "png", "zdepth", "zdepth-lossy"],
                    help="16-bit depth frames: auto follows --image-format (jpeg: zdepth, lossless zstd over row "
                         "differences); zdepth-lossy: a 1 %% ln-depth grid (error <= 0.5 %% + 0.5 mm)")
    ap.add_argument("--depth-rel-step", type=float, default=0.01, help="zdepth-lossy grid step (relative)")
    ap.add_argument("--depth-preview-hz", type=float, default=2.0,
                    help="zdepth channels: a viewable colour-mapped JPEG on <key>/preview this often (0: none)")
    ap.add_argument("--queue-mb", type=float, default=256.0, help="bound on buffered samples")
    ap.add_argument("--flush-s", type=float, default=0.5, help="longest a chunk stays open (crash-loss bound)")
    ap.add_argument("--health-name", default="record", help="publish health on node/<name>/health")
    ap.add_argument("--frames-exclusive", action="store_true",
                    help="with shared-memory frames: keep the Zenoh patterns off the frame keys (no Zenoh copies "
                         "of frames are made; keys outside rowpilot.messages.KEY_TYPES, node/** and launch/** are "
                         "then not recorded)")
    ap.add_argument("--no-shm", action="store_true",
                    help="take frames over Zenoh only (default with --namespace: the namespace's camera streams "
                         "through shared memory)")
    a = ap.parse_args(argv)
    from rowpilot.keys import full_key

    ns = a.namespace.strip("/")
    # relative patterns (camera/**) go under the namespace; absolute ones (rover/1/**, **, /x) stay
    keys = tuple(full_key(ns, k) if ns and not (k.startswith("**") or k.startswith("/") or k == ns
                                                 or k.startswith(ns + "/")) else k.lstrip("/") for k in a.keys)
    codec = {"none": ""}
    from rowpilot.recorder.writer import shm_frame_keys

    frame_keys = shm_frame_keys(a.namespace, keys) if a.namespace and not a.no_shm else ()
    params = RecorderParams(frame_keys=frame_keys, namespace=a.namespace, frames_exclusive=a.frames_exclusive,
        frames_domain=_bus(a.connect).frames_domain,
        output=a.output, keys=keys, queue_bytes=int(a.queue_mb * MB), flush_s=a.flush_s,
        split_bytes=int(a.split_size_mb * MB), split_s=a.split_duration,
        frame_codec=codec.get(a.frame_codec, a.frame_codec), json_codec=codec.get(a.json_codec, a.json_codec),
        image_format=a.image_format, jpeg_quality=a.jpeg_quality, depth_format=a.depth_format, depth_rel_step=a.depth_rel_step,
        depth_preview_hz=a.depth_preview_hz)
    try:
        rec = Recorder(params).start()  # the file first: a path that cannot be written fails at once
    except OSError as e:
        return _fail("record", f"{e.filename or a.output}: cannot write ({e.strerror})")
    try:
        session = _session(a.connect)
    except Exception as e:  # zenoh raises ZError on a bad endpoint
        rec.stop()
        return _fail("record", f"cannot open the Zenoh session: {e}")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    rec.subscribe(session)
    health_key = full_key(a.namespace, f"node/{a.health_name}/health")
    from rowpilot.recorder.node import health_message

    pub = session.declare_publisher(health_key, encoding=_health_encoding())
    t0 = time.monotonic()
    last_count, last_t, seq = 0, t0, 0
    print(f"recording {', '.join(keys)} to {a.output}", file=sys.stderr)
    try:
        while not stop.wait(0.5):
            now = time.monotonic()
            n = rec.received
            rate = (n - last_count) / (now - last_t)
            last_count, last_t = n, now
            seq += 1
            pub.put(health_message(rec, "record", rate, seq))
            sys.stderr.write(f"\r{now - t0:7.1f} s  {n} msgs  {sum(s.bytes for s in rec.stats.values()) / 1e6:9.1f} MB  "
                             f"dropped {rec.dropped}  ")
            sys.stderr.flush()
            if a.duration and now - t0 >= a.duration:
                break
    finally:
        files = rec.stop()
        pub.undeclare()
        session.close()
    sys.stderr.write("\n")
    for f in files:
        print(f)
    if rec.last_error:
        print(f"rowpilot record: {rec.last_error}", file=sys.stderr)
    return 1 if rec.broken else 0


def _health_encoding():
    import zenoh

    from rowpilot.messages import encoding_for
    from rowpilot.messages.common import Health

    return zenoh.Encoding(encoding_for(Health))


# -- info ------------------------------------------------------------------------------------------
def info_main(argv: list[str]) -> int:
    from rowpilot.recorder.info import format_info, recording_info

    ap = argparse.ArgumentParser(prog="rowpilot info", description="Summarise MCAP recordings.")
    ap.add_argument("files", nargs="+")
    ap.add_argument("--json", action="store_true", help="one JSON object per file")
    ap.add_argument("--scan", action="store_true", help="read every message instead of the summary")
    a = ap.parse_args(argv)
    rc = 0
    for f in a.files:
        try:
            info = recording_info(f, scan=a.scan)
        except RowpilotError as e:
            rc = _fail("info", e)
            continue
        print(json.dumps(info.to_json()) if a.json else format_info(info))
        if info.problem:  # the readable part is printed; the damage is an error all the same
            rc = _fail("info", info.problem)
        elif not info.complete:
            rc = _fail("info", f"{f}: offset {info.size_bytes}: no footer (was the recorder killed?); "
                               f"run `rowpilot recover {f}`")
    return rc


# -- recover ---------------------------------------------------------------------------------------
def recover_main(argv: list[str]) -> int:
    from rowpilot.recorder.recover import recover

    ap = argparse.ArgumentParser(prog="rowpilot recover", description="Rewrite a truncated MCAP recording as a valid file.")
    ap.add_argument("file")
    ap.add_argument("-o", "--output", help="default: <stem>.recovered.mcap")
    a = ap.parse_args(argv)
    try:
        r = recover(a.file, a.output)
    except RowpilotError as e:
        return _fail("recover", e)
    if r.already_valid:
        print(f"{a.file} was already complete; rewritten anyway", file=sys.stderr)
    lost = r.input_bytes - r.kept_bytes
    print(f"{r.output}: {r.messages} messages in {r.chunks} chunks, "
          f"{(r.end_ns - r.start_ns) / 1e9:.3f} s; discarded {lost} bytes at the end"
          + (f", skipped {r.skipped_chunks} damaged chunks" if r.skipped_chunks else "")
          + (f" (stopped: {r.stopped})" if r.stopped not in ("footer", "end of file") else ""))
    return 0


# -- replay ----------------------------------------------------------------------------------------
def replay_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot replay", description="Publish an MCAP recording onto its keys.")
    ap.add_argument("file")
    ap.add_argument("--rate", type=float, default=1.0, help="speed factor; 0 = as fast as possible")
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--start", type=float, help="seconds after the first message")
    ap.add_argument("--end", type=float, help="seconds after the first message")
    ap.add_argument("--keys", nargs="+", default=[], help="replay only these key expressions")
    ap.add_argument("--remap", action="append", default=[], help="FROM=TO key prefix")
    ap.add_argument("--replace", action="store_true", help="only the sources (camera, GNSS): the live graph does the rest")
    ap.add_argument("--clock", metavar="KEY", help="publish Clock(stamp_ns=recorded time) on KEY before each message")
    ap.add_argument("--connect", action="append", help="Zenoh endpoint of the graph (default tcp/127.0.0.1:7447)")
    ap.add_argument("--through", metavar="GRAPH", help="deterministic replay through this graph.yaml")
    ap.add_argument("-o", "--output", help="with --through: the MCAP file of the graph's outputs (overwritten)")
    ap.add_argument("--profile", help="with --through: a profile of the graph (e.g. vehicle)")
    ap.add_argument("--nodes", action="append", default=[], metavar="A,B",
                    help="with --through: re-run only these nodes (default: every processing node)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="with --through: override a parameter of the graph")
    ap.add_argument("--swap", action="append", default=[], metavar="NODE=MODULE",
                    help="with --through: run another module for a node (its params go with it)")
    ap.add_argument("--verify", nargs="?", const="", metavar="REFERENCE",
                    help="with --through: then diff the outputs against REFERENCE.mcap (default: those recorded "
                         "in FILE); exit 1 when they differ")
    ap.add_argument("--foxglove", type=int, metavar="PORT",
                    help="serve the recording over the Foxglove WebSocket on PORT, under Foxglove's playback "
                         "controls (play, pause, seek, speed; --rate is the first speed); nothing goes on Zenoh. "
                         "With --through: the re-run, paced and paused from Foxglove")
    ap.add_argument("--foxglove-host", default="127.0.0.1", metavar="HOST",
                    help="where the --foxglove server listens (default loopback: reach it through an SSH tunnel)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--wait-subscribers", type=float, default=0.0, metavar="S",
                    help="first wait up to S seconds until every replayed key has a subscriber")
    _ros_map_args(ap, "a ROS 2 .mcap bag: ")
    a = ap.parse_args(argv)
    if not os.path.exists(a.file):
        return _fail("replay", RecordingError(f"{a.file}: no such file"))
    from rowpilot.recorder.ros import is_ros2_mcap

    if a.file.endswith(".mcap") and is_ros2_mcap(a.file):
        import tempfile

        # a ROS 2 bag goes through the importer's mapping first (into a session beside nothing else)
        with tempfile.TemporaryDirectory(prefix="rowpilot-replay-") as tmp:
            try:
                a.file = _import(a.file, os.path.join(tmp, "session.mcap"), a, progress=not a.no_progress)
            except RowpilotError as e:
                return _fail("replay", e)
            return _replay(a)
    return _replay(a)


def _replay(a) -> int:
    from rowpilot.recorder.replay import Replayer, ReplayOptions, parse_remap

    try:
        remap = parse_remap(a.remap)
    except ValueError as e:
        return _fail("replay", e)
    if a.through:
        from rowpilot.recorder.deterministic import deterministic_main

        return deterministic_main(a)
    if a.rate < 0:
        return _fail("replay", ValueError(f"--rate must be >= 0, found {a.rate}"))
    if a.foxglove is not None:
        return _replay_foxglove(a)
    opt = ReplayOptions(rate=a.rate, loop=a.loop, start_s=a.start, end_s=a.end, keys=tuple(a.keys), remap=remap,
                        sources_only=a.replace, clock_key=a.clock, progress=not a.no_progress,
                        wait_subscribers_s=a.wait_subscribers)
    try:
        session = _session(a.connect)
    except Exception as e:  # zenoh raises ZError on a bad endpoint
        return _fail("replay", f"cannot open the Zenoh session: {e}")
    rp = Replayer(a.file, session, opt)
    try:
        st = rp.run()
    except RowpilotError as e:
        return _fail("replay", e)
    finally:
        rp.close()
        session.close()
    print(f"published {st.published} messages ({st.bytes / 1e6:.1f} MB), {st.recorded_s:.2f} s of recording "
          f"in {st.wall_s:.2f} s ({st.realtime_x:.2f}x real time)", file=sys.stderr)
    return 0


def _replay_foxglove(a) -> int:
    from rowpilot.recorder.foxglove_replay import serve

    if a.rate == 0:
        return _fail("replay", ValueError("--foxglove plays at a speed: --rate must be > 0"))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        n = serve(a.file, a.foxglove, host=a.foxglove_host, rate=a.rate, start_s=a.start, end_s=a.end,
                  loop=a.loop, keys=tuple(a.keys), stop=stop)
    except RowpilotError as e:
        return _fail("replay", e)
    except RuntimeError as e:  # foxglove-sdk: "FoxgloveError: Failed to bind port: ..."
        return _fail("replay", f"--foxglove {a.foxglove_host}:{a.foxglove}: cannot listen ({e})")
    print(f"sent {n} messages over the Foxglove WebSocket", file=sys.stderr)
    return 0


# -- ROS bags --------------------------------------------------------------------------------------
def _ros_map_args(ap, prefix: str = "") -> None:
    ap.add_argument("--map", action="append", default=[], metavar="TOPIC=KEY",
                    help=prefix + "ROS topic (or topic prefix) to key, e.g. /fix=gnss/fix (repeatable)")
    ap.add_argument("--map-file", metavar="YAML", help=prefix + "rules as a YAML mapping {topic: key}")
    ap.add_argument("--namespace", default="rover/1", help=prefix + "keys go under it (default rover/1)")


def _import(bag: str, output: str, a, progress: bool) -> str:
    from rowpilot.recorder.ros import import_bag, parse_rules

    r = import_bag(bag, output, rules=parse_rules(a.map, a.map_file), namespace=a.namespace, progress=progress)
    for line in r.lines():
        print(line, file=sys.stderr)
    return r.output


def import_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot import", description=(
        "A ROS 1 .bag, ROS 2 .db3 or ROS 2 .mcap bag (or rosbag2 folder) as a rowpilot session (MCAP), "
        "without ROS. Exits 1 when part of the bag could not be read (it says what and where)."))
    ap.add_argument("bag")
    ap.add_argument("-o", "--output", required=True, help="OUT.mcap (overwritten)")
    ap.add_argument("--no-progress", action="store_true")
    _ros_map_args(ap)
    a = ap.parse_args(argv)
    from rowpilot.recorder.ros import import_bag, parse_rules

    try:
        r = import_bag(a.bag, a.output, rules=parse_rules(a.map, a.map_file), namespace=a.namespace,
                       progress=not a.no_progress and sys.stderr.isatty())
    except RowpilotError as e:
        return _fail("import", e)
    for line in r.lines():
        print(line)
    return 1 if r.skipped or any(t.skipped for t in r.topics.values()) else 0


def export_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot export", description=(
        "A rowpilot session as a ROS 2 bag (MCAP storage, CDR, standard message types)."))
    ap.add_argument("--ros2", action="store_true", required=True, help="write a ROS 2 bag (the one format)")
    ap.add_argument("input", help="IN.mcap, a rowpilot session")
    ap.add_argument("output", help="OUT: the bag folder to create")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    from rowpilot.recorder.ros import export_ros2

    if not os.path.exists(a.input):
        return _fail("export", RecordingError(f"{a.input}: no such file"))
    try:
        r = export_ros2(a.input, a.output, progress=not a.no_progress and sys.stderr.isatty())
    except RowpilotError as e:
        return _fail("export", e)
    for line in r.lines():
        print(line)
    return 1 if r.skipped else 0
