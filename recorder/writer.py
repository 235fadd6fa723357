"""The recorder: Zenoh keys in, MCAP files out, never blocking a publisher.

A Zenoh callback stamps each sample with its receive time (the MCAP log_time), copies the payload
and appends it to a queue bounded in bytes; when the queue is full the sample is dropped and counted
per key (the publisher is never held up). One writer thread turns queued samples into MCAP
messages (recorder/schemas.py says which channel and schema), closes chunks at most `flush_s` after
they were opened (so a `kill -9` loses at most that, plus whatever was still queued) and starts a
new file when the current one exceeds `split_bytes` or `split_s`.

Drops are counted two ways: `dropped` (samples the recorder itself discarded, queue full) and
`seq_gaps` (sequence numbers missing on arrival: lost before the recorder). Both go into each file's
`rowpilot.recorder` metadata and the recorder's health.
"""
from __future__ import annotations

import json
import os
import threading
import time
import collections
from collections import deque
from dataclasses import dataclass
from typing import Literal

import numpy as np

from rowpilot.errors import DecodeError
from rowpilot.frames import FRAME_ENCODING
from rowpilot.messages.camera import pack_frame_header
from rowpilot.params import param
from rowpilot.recorder.mcapfile import McapWriter
from rowpilot.recorder.images import depth_preview
from rowpilot.recorder.schemas import COMPRESSED_IMAGE_SCHEMA, Plan, frame_message_parts, json_stamp_seq, plan_for
from rowpilot.recorder.depthcodec import FORMATS as ZDEPTH_FORMATS


@dataclass(frozen=True)
class RecorderParams:
    """Every tunable of the recorder (graph.yaml `params:` of a recorder node, or the CLI flags)."""

    output: str = param("recording.mcap", output_path=True)  # file; with splitting, <stem>_000.mcap, <stem>_001.mcap, ...
    keys: tuple[str, ...] = ("**",)  # Zenoh key expressions to record
    frame_keys: tuple[str, ...] = ()  # full keys of frame streams to take from shared memory (rowpilot.frames)
    namespace: str = ""  # the graph's namespace (for frames_exclusive)
    frames_domain: str = ""  # the graph's BusConfig.frames_domain (where its shared-memory frames are)
    frames_exclusive: bool = False  # keep Zenoh patterns off frame_keys (see zenoh_patterns): cheaper, may miss keys
    queue_bytes: int = param(256 << 20, gt=0)  # bound on samples waiting for the writer; beyond it samples drop
    chunk_bytes: int = param(8 << 20, gt=0)  # a chunk closes at this uncompressed size ...
    flush_s: float = param(0.5, gt=0)  # ... or this long after it opened: the crash-loss bound (issue: <= 1 s)
    split_bytes: int = param(0, ge=0)  # start a new file past this size (0 = never)
    split_s: float = param(0.0, ge=0)  # start a new file past this duration of log time (0 = never)
    frame_codec: str = "auto"  # "auto" measures zstd/lz4/none per frame channel (mcapfile.choose_codec)
    json_codec: str = "zstd"  # small messages: zstd-1 (JSON shrinks to a fraction, at little CPU)
    image_format: str = "raw"  # frames: "raw" (lossless RawImage) | "jpeg" | "png" (CompressedImage)
    jpeg_quality: int = param(90, ge=1, le=100)  # "jpeg" frames; 720p BoniRob colour: 161 kB a frame at 90, 126 kB at 85, 106 kB at 80
    depth_format: Literal["auto", "raw", "png", "zdepth", "zdepth-lossy"] = "auto"  # 16-bit frames: "auto" (as image_format; "jpeg" gives "zdepth") | "raw" | "png" | "zdepth" (lossless, zstd over row differences) | "zdepth-lossy"
    depth_rel_step: float = param(0.01, ge=0.001, le=0.1)  # zdepth-lossy: ln-depth grid step; error <= sqrt(1 + step) - 1 of the depth + 0.5 mm
    depth_preview_hz: float = param(2.0, ge=0)  # zdepth channels: a colour-mapped JPEG on <key>/preview this often, for Foxglove (0: none)
    depth_preview_max_m: float = param(8.0, gt=0)  # the preview's colour scale: 0 (blue) .. this (red)
    min_codec_mb_per_s: float = param(250.0, gt=0)  # auto codec: slowest acceptable compression throughput
    notes_s: float = param(5.0, gt=0)  # drop counts are written into the file this often (they survive a crash)
    deterministic: bool = False  # no wall-clock chunking, fixed codecs (deterministic replay's output)


def _next_free_index(stem: str, ext: str) -> int:
    """One past the highest `<stem>_NNN<ext>` there (0 if none): a new session counts on."""
    import glob
    import re

    pattern = re.compile(re.escape(os.path.basename(stem)) + r"_(\d{3,})" + re.escape(ext) + "$")
    found = [int(m.group(1)) for f in glob.glob(glob.escape(stem) + "_*" + ext)
             if (m := pattern.match(os.path.basename(f)))]
    return max(found) + 1 if found else 0


def shm_frame_keys(namespace: str, patterns: tuple[str, ...]) -> tuple[str, ...]:
    """The graph's frame streams (rowpilot.messages.KEY_TYPES) under `namespace` that `patterns` cover."""
    import zenoh

    from rowpilot.keys import full_key
    from rowpilot.messages import KEY_TYPES

    keys = [full_key(namespace, k) for k, t in KEY_TYPES.items() if t == "Frame"]
    return tuple(k for k in keys if any(zenoh.KeyExpr(p).intersects(zenoh.KeyExpr(k)) for p in patterns))


def zenoh_patterns(namespace: str, patterns: tuple[str, ...], frame_keys: tuple[str, ...]) -> tuple[str, ...]:
    """The Zenoh subscriptions that record `patterns` when `frame_keys` come through shared memory.

    A Zenoh subscriber whose key expression covers a frame key makes that frame's publisher put a
    Zenoh copy of every frame (rowpilot.frames sends them while anyone matches), which the recorder
    would only throw away: for 720p RGB-D that is ~140 MB/s through TCP. So a pattern that covers a
    frame key is replaced by the graph's other well-known keys (rowpilot.messages.KEY_TYPES), the
    nodes' health/log/ack (`node/**`) and the launcher's status (`launch/**`) under `namespace`. Keys
    outside those are then not recorded: list them explicitly, or record with frames over Zenoh.
    """
    import zenoh

    from rowpilot.keys import full_key
    from rowpilot.messages import KEY_TYPES

    if not frame_keys:
        return tuple(patterns)
    fk = [zenoh.KeyExpr(k) for k in frame_keys]
    known = [full_key(namespace, k) for k, t in KEY_TYPES.items() if t != "Frame"]
    known += [full_key(namespace, "node/**"), full_key(namespace, "launch/**")]
    out: list[str] = []
    for p in patterns:
        ke = zenoh.KeyExpr(p)
        if any(ke.intersects(f) for f in fk):
            out += [k for k in known if ke.intersects(zenoh.KeyExpr(k)) and k not in out]
        elif p not in out:
            out.append(p)
    return tuple(out)


@dataclass
class KeyStats:
    count: int = 0
    bytes: int = 0
    dropped: int = 0
    seq_gaps: int = 0
    last_seq: int | None = None
    errors: int = 0


@dataclass
class _Item:
    key: str
    encoding: str
    payload: bytes
    log_time: int


class Recorder:
    """Records into files named after `params.output`. `start(session)` subscribes; `stop()` closes.

    `put(key, encoding, payload, log_time_ns)` is the same entry point without Zenoh (deterministic
    replay records what it collects through it, with driven times).
    """

    def __init__(self, params: RecorderParams = RecorderParams(), planner=None):
        """planner(key, encoding, payload) -> Plan | None, asked first for each new key (the ROS
        importer gives the channels it knows better itself: raw ROS messages with their schema)."""
        self.params = params
        self._planner = planner
        self.stats: dict[str, KeyStats] = {}
        self.files: list[str] = []
        self.queued_bytes = 0
        self.queue_high_water = 0
        self.errors = 0
        self.last_error: str | None = None
        self._q: deque[_Item] = deque()
        self._cv = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._subs: list = []
        self._plans: dict[str, Plan] = {}
        self._writer: McapWriter | None = None
        self._lock = threading.Lock()  # guards stats updated from both threads
        self._frame_keys = set(params.frame_keys)
        self._recent_frames: dict[str, collections.deque] = {}
        self.duplicates = 0  # frames that arrived twice (both transports) and were written once
        self._cameras: dict[str | None, object] = {}  # namespace -> latest CameraInfo (edge/headland overlays)
        self._broken = False
        self._next_index: int | None = None  # the next file's number (_open_file)

    # -- input ------------------------------------------------------------------------------------
    def start(self, session=None) -> "Recorder":
        """Open the first file (here, so that a bad path raises OSError now), start the writer, subscribe."""
        if self._writer is None and not self.files:
            self._open_file()  # a recording with nothing in it is still a valid (empty) file
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
            self._thread.start()
        if session is not None:
            self.subscribe(session)
        return self

    def subscribe(self, session) -> None:
        """Subscribe to params.keys on Zenoh and params.frame_keys through rowpilot.frames."""
        keys = self.params.keys
        if self.params.frames_exclusive:
            keys = zenoh_patterns(self.params.namespace, keys, self.params.frame_keys)
        for k in keys:
            self._subs.append(session.declare_subscriber(k, self._on_sample))
        if self.params.frame_keys:
            from rowpilot.frames import FrameSubscriber

            for k in self.params.frame_keys:
                self._subs.append(FrameSubscriber(session, k, lambda f, k=k: self._on_frame(k, f),
                                                  on_error=self._on_frame_error, domain=self.params.frames_domain))

    def _on_sample(self, sample) -> None:
        t = time.time_ns()
        key = str(sample.key_expr)
        encoding = str(sample.encoding)
        if key in self._frame_keys and encoding.startswith(FRAME_ENCODING):
            return  # this stream comes through shared memory (a Zenoh copy is the same frame again)
        self.put(key, encoding, sample.payload.to_bytes(), t)

    def _on_frame(self, key: str, frame) -> None:
        """A frame from rowpilot.frames (a view of shared memory): copied out at once, the sample returned.

        A frame seen before (same seq and stamp: the subscriber fell back to Zenoh and back, and both
        transports delivered it) is counted in `duplicates` and not recorded twice."""
        t = time.time_ns()
        recent = self._recent_frames.get(key)
        if recent is None:
            recent = self._recent_frames[key] = collections.deque(maxlen=256)
        ident = (frame.seq, frame.stamp_ns)
        if ident in recent:
            self.duplicates += 1
            return
        recent.append(ident)
        data = np.ascontiguousarray(frame.data)
        head = pack_frame_header(frame.stamp_ns, frame.seq, frame.encoding, data.shape[1], data.shape[0], data.strides[0])
        self.put(key, FRAME_ENCODING, b"".join((head, data.data)), t)

    def _on_frame_error(self, exc: Exception) -> None:
        self.errors += 1
        self.last_error = str(exc)

    def put(self, key: str, encoding: str, payload: bytes, log_time_ns: int, *, block: bool = False) -> bool:
        """Queue one sample; False (and counted as dropped) when the queue is full and not `block`."""
        if not isinstance(log_time_ns, int):
            raise TypeError(f"{key}: log_time_ns must be an int (ns since the epoch), found {type(log_time_ns).__name__}")
        n = len(payload)
        with self._cv:
            while block and self.queued_bytes + n > self.params.queue_bytes and self.queued_bytes and not self._stop:
                self._cv.wait(0.1)
            if self.queued_bytes + n > self.params.queue_bytes and self.queued_bytes:
                st = self.stats.get(key)
                if st is None:
                    st = self.stats[key] = KeyStats()
                st.dropped += 1
                return False
            self._q.append(_Item(key, encoding, payload, log_time_ns))
            self.queued_bytes += n
            if self.queued_bytes > self.queue_high_water:
                self.queue_high_water = self.queued_bytes
            self._cv.notify()
        return True

    # -- the writer thread --------------------------------------------------------------------------
    def _run(self) -> None:
        last_flush = last_notes = time.monotonic()
        tick = min(0.25, self.params.flush_s / 2)
        while True:
            with self._cv:
                while not self._q and not self._stop:
                    self._cv.wait(tick)
                    if time.monotonic() - last_flush >= tick:
                        break
                batch = list(self._q)
                self._q.clear()
                stopping = self._stop
            # queued_bytes counts a sample until it is written: the bound covers this batch too
            for item in batch:
                if self._broken:  # the file cannot be written (disk full, I/O error): count, keep draining
                    self.stats.setdefault(item.key, KeyStats()).dropped += 1
                    with self._cv:
                        self.queued_bytes -= len(item.payload)
                    continue
                try:
                    self._write(item)
                except DecodeError as e:
                    self.errors += 1
                    self.stats.setdefault(item.key, KeyStats()).errors += 1
                    self.last_error = str(e)
                except OSError as e:
                    self._fail_io(e, item.key)
                except Exception as e:  # noqa: BLE001 -- a bug must cost one sample, not the recording
                    self.errors += 1
                    self.stats.setdefault(item.key, KeyStats()).errors += 1
                    self.last_error = f"{item.key}: {type(e).__name__}: {e}"
                finally:
                    with self._cv:
                        self.queued_bytes -= len(item.payload)
                        self._cv.notify_all()
            # let go of the written payloads now, not when the next batch arrives: an idle writer
            # held the last batch (a second of frames, 138 MB at 720p30 colour + depth)
            batch = item = None
            now = time.monotonic()
            if now - last_flush >= tick and not self._broken:
                last_flush = now
                try:
                    self._tick(now, last_notes)
                except OSError as e:
                    self._fail_io(e, None)
                if now - last_notes >= self.params.notes_s:
                    last_notes = now
            if stopping and not self._q:
                break
        if not self._broken:
            try:
                self._close_file()
            except OSError as e:
                self._fail_io(e, None)

    def _fail_io(self, e: OSError, key: str | None) -> None:
        """The file cannot be written (disk full, permission, I/O error): stop writing, say why once,
        count what follows as dropped, and finish the file as far as it goes (its summary if there
        is room; else what is on disk stays readable by `rowpilot recover`)."""
        self.errors += 1
        if key is not None:
            self.stats.setdefault(key, KeyStats()).dropped += 1
        if self._broken:
            return
        self._broken = True
        w, self._writer = self._writer, None
        path = w.path if w else self.params.output
        finished = "its summary written"
        if w is not None:
            try:
                w.close()
            except OSError:
                finished = f"left without its summary (`rowpilot recover {path}`)"
                try:
                    w._f.close()
                except OSError:
                    pass
        self.last_error = (f"{path}: cannot write ({e.strerror or e}); recording stopped, the file "
                           f"{finished}, samples are now dropped")

    def _tick(self, now: float, last_notes: float) -> None:
        if self._writer is not None:
            self._writer.flush_older_than(self.params.flush_s)
            if not self.params.deterministic and now - last_notes >= self.params.notes_s:
                # the drop counts so far, so that a recovered file still has them
                self._writer.add_metadata("rowpilot.recorder", {"json": json.dumps(self.notes(), sort_keys=True)})
            self._maybe_split()

    def _open_file(self) -> McapWriter:
        """The next file, under the next free name: an existing file is never truncated (a restarted
        recorder, or the last launch's session, keeps its recording). Split files count on from the
        highest index there; a single file `x.mcap` that exists gives way to `x_001.mcap`, ..."""
        p = self.params
        stem, ext = os.path.splitext(p.output)
        ext = ext or ".mcap"
        split = bool(p.split_bytes or p.split_s)
        os.makedirs(os.path.dirname(os.path.abspath(p.output)), exist_ok=True)
        if split and self._next_index is None:
            self._next_index = _next_free_index(stem, ext)
        while True:
            if split:
                path = f"{stem}_{self._next_index:03d}{ext}"
                self._next_index += 1
            else:
                path = p.output if self._next_index is None else f"{stem}_{self._next_index:03d}{ext}"
                self._next_index = (self._next_index or 0) + 1
            special = os.path.exists(path) and not os.path.isfile(path)  # a device (/dev/full) or a fifo
            try:
                w = McapWriter(path, chunk_bytes=p.chunk_bytes, chunk_span_ns=int(p.flush_s * 1e9),
                               min_mb_per_s=p.min_codec_mb_per_s, deterministic=p.deterministic,
                               pressure=lambda: self.queued_bytes / self.params.queue_bytes, exclusive=not special)
                break
            except FileExistsError:
                continue
        self.files.append(path)
        for plan in self._plans.values():  # a split file repeats every channel seen so far
            self._register(w, plan)
        self._writer = w
        return w

    def _register(self, w: McapWriter, plan: Plan) -> None:
        sid = w.add_schema(*plan.schema) if plan.schema else 0
        plan.channel_id = w.add_channel(plan.topic, plan.message_encoding, sid, plan.metadata,
                                        group=plan.group, codec=plan.codec)
        plan.derived_channel_ids = []
        for suffix, dschema, _ in plan.derived:
            dsid = w.add_schema(*dschema)
            plan.derived_channel_ids.append(w.add_channel(plan.topic + suffix, "protobuf", dsid,
                                                          {"rowpilot.derived_from": plan.key}, group=plan.group,
                                                          codec=plan.codec))
        if plan.kind == "frame" and plan.image_format in ZDEPTH_FORMATS and self.params.depth_preview_hz > 0:
            psid = w.add_schema(*COMPRESSED_IMAGE_SCHEMA)
            plan.extras["preview_channel"] = w.add_channel(plan.topic + "/preview", "protobuf", psid,
                                                           {"rowpilot.derived_from": plan.key}, group=plan.group,
                                                           codec=plan.codec)
            plan.extras["preview_due"] = 0

    def _write(self, item: _Item) -> None:
        w = self._writer
        if w is not None and self.params.split_s and w.message_count and \
                item.log_time - w.start_time >= self.params.split_s * 1e9:
            self._close_file()  # split by the recorded time: a file holds [start, start + split_s)
            w = None
        w = w or self._open_file()
        plan = self._plans.get(item.key)
        if plan is None:
            p = self.params
            codecs = {"frame": p.frame_codec, "json": p.json_codec, "bytes": p.json_codec}
            plan = self._planner(item.key, item.encoding, item.payload) if self._planner else None
            plan = plan or plan_for(item.key, item.encoding, item.payload, codecs=codecs,
                                    image_formats={"*": p.image_format}, depth_format=p.depth_format,
                                    depth_rel_step=p.depth_rel_step, jpeg_quality=p.jpeg_quality)
            self._plans[item.key] = plan
            self._register(w, plan)
        st = self.stats.get(item.key)
        if st is None:
            st = self.stats[item.key] = KeyStats()
        decoded = None
        if plan.kind == "frame":
            stamp, seq, parts = frame_message_parts(plan, item.payload)
        elif plan.kind == "json":
            stamp, seq, decoded = json_stamp_seq(plan, item.payload)
            parts = [item.payload]
        else:
            stamp, seq, parts = 0, 0, [item.payload]
        if plan.kind != "bytes" and seq:
            if st.last_seq is not None and seq > st.last_seq + 1:
                st.seq_gaps += seq - st.last_seq - 1
            st.last_seq = seq
        w.add_message(plan.channel_id, item.log_time, stamp or item.log_time, seq, *parts)
        if "preview_channel" in plan.extras and item.log_time >= plan.extras["preview_due"]:
            # by log time, so a deterministic replay writes the same previews
            plan.extras["preview_due"] = item.log_time + int(1e9 / self.params.depth_preview_hz)
            w.add_message(plan.extras["preview_channel"], item.log_time, stamp, seq,
                          depth_preview(item.payload, item.key, self.params.depth_preview_max_m))
        if decoded is not None:
            if plan.type_name == "CameraInfo":
                self._cameras[plan.namespace] = self._cameras[None] = decoded
            camera = self._cameras.get(plan.namespace) or self._cameras.get(None)
            for (suffix, dschema, convert), cid in zip(plan.derived, plan.derived_channel_ids):
                try:
                    derived = convert(decoded, camera)
                except Exception as e:  # noqa: BLE001 -- a converter's failure costs its derived message only
                    self.errors += 1
                    self.last_error = f"{item.key}: no {dschema[0]} ({e})"
                    continue
                if derived is not None:  # e.g. a fix without a position, a frame without rows
                    w.add_message(cid, item.log_time, stamp, seq, derived)
        st.count += 1
        st.bytes += len(item.payload)

    def _maybe_split(self) -> None:
        p, w = self.params, self._writer
        if w is None:
            return
        if p.split_bytes and w.bytes_written >= p.split_bytes:
            self._close_file()  # (split_s is checked on each message's log time, in _write)

    def notes(self) -> dict:
        """What goes into a file's `rowpilot.recorder` metadata."""
        with self._cv:  # the Zenoh thread may add a key meanwhile
            items = sorted(self.stats.items())
        return {
            "keys": {k: {"count": s.count, "dropped": s.dropped, "seq_gaps": s.seq_gaps, "errors": s.errors}
                     for k, s in items},
            "queue_high_water_bytes": self.queue_high_water,
            "duplicate_frames": self.duplicates,
            "codecs": self._writer.group_stats() if self._writer else {},
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.params.__dict__.items()},
        }

    def _close_file(self) -> None:
        w = self._writer
        if w is None:
            return
        notes = self.notes()
        if self.params.deterministic:
            notes.pop("queue_high_water_bytes")
            notes.pop("duplicate_frames")
            notes.pop("codecs")
            notes["params"].pop("output")  # the same run written to two paths gives the same bytes
        w.add_metadata("rowpilot.recorder", {"json": json.dumps(notes, sort_keys=True)})
        w.close()
        self._writer = None

    # -- control ------------------------------------------------------------------------------------
    def drain(self, timeout_s: float = 10.0) -> bool:
        """Wait until everything queued so far is written (not flushed). True if it got there."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self.queued_bytes and time.monotonic() < deadline:
                self._cv.wait(0.05)
            return not self.queued_bytes

    def stop(self) -> list[str]:
        """Unsubscribe, write what is queued, close the file. Returns the files written."""
        for s in self._subs:
            try:
                s.close() if hasattr(s, "close") else s.undeclare()
            except Exception:  # zenoh raises if the session closed first; the subscriber is gone either way
                pass
        self._subs.clear()
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join()
        else:
            self._close_file()
        return list(self.files)

    @property
    def broken(self) -> bool:
        """True once the file could not be written (disk full, I/O error)."""
        return self._broken

    @property
    def dropped(self) -> int:
        return sum(s.dropped for s in self.stats.values())

    @property
    def received(self) -> int:
        return sum(s.count + s.dropped for s in self.stats.values())


def params_markdown() -> str:
    """The README's parameter table, made from RecorderParams (its defaults and comments), so the two agree."""
    from rowpilot.params import param_table

    return param_table(RecorderParams, spaces="trim", bar="\\|")
