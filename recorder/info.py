"""What is in a recording: duration, start and end, and per key its schema, count, rate and drops."""
from __future__ import annotations

import datetime as dt
import json
import struct
from dataclasses import asdict, dataclass, field

from mcap.opcode import Opcode

from rowpilot.errors import RecordingError
from rowpilot.recorder.reader import McapReader

_MI = struct.Struct("<QQ")


@dataclass
class KeyInfo:
    topic: str
    schema: str
    message_encoding: str
    count: int
    first_ns: int | None
    last_ns: int | None
    rate_hz: float | None
    dropped: int | None  # discarded by the recorder (queue full); None when the file does not say
    seq_gaps: int  # sequence numbers missing on arrival (lost upstream)
    derived: bool = False


@dataclass
class RecordingInfo:
    path: str
    size_bytes: int
    complete: bool  # has a summary and footer
    start_ns: int
    end_ns: int
    messages: int
    chunks: int
    compression: dict[str, int]
    keys: list[KeyInfo] = field(default_factory=list)
    problem: str | None = None  # where and why reading stopped early (truncated or damaged file)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9 if self.messages else 0.0

    def to_json(self) -> dict:
        d = asdict(self)
        d["duration_s"] = self.duration_s
        return d


def _iso(ns: int) -> str:
    return dt.datetime.fromtimestamp(ns / 1e9, tz=dt.timezone.utc).isoformat(timespec="milliseconds")


def _notes(metadata: dict) -> dict:
    for name in ("rowpilot.recorder", "rowpilot.recover"):
        if name in metadata:
            try:
                return json.loads(metadata[name].get("json", "{}"))
            except ValueError:
                return {}
    return {}


def _scan(rd: McapReader, per: dict, last_seq: dict, metadata: dict) -> None:
    for kind, obj, _off in rd.scan():
        if kind == "message":
            p = per.setdefault(obj.channel.id, {"count": 0, "first": None, "last": None, "gaps": 0})
            p["count"] += 1
            t = obj.log_time
            p["first"] = t if p["first"] is None else min(p["first"], t)
            p["last"] = t if p["last"] is None else max(p["last"], t)
            prev = last_seq.get(obj.channel.id)
            if prev is not None and obj.sequence > prev + 1:
                p["gaps"] += obj.sequence - prev - 1
            last_seq[obj.channel.id] = obj.sequence
        elif kind == "metadata":
            metadata[obj.name] = obj.metadata


def recording_info(path: str, *, scan: bool = False) -> RecordingInfo:
    """Read the summary (or, for a file without one or with `scan`, every message)."""
    with McapReader(path) as rd:
        s = None if scan else rd.summary()
        per: dict[int, dict] = {}
        problem = None
        compression: dict[str, int] = {}
        metadata: dict[str, dict] = {}
        if s is not None:
            metadata = s.metadata
            for ci in s.chunk_indexes:
                compression[ci.compression or "none"] = compression.get(ci.compression or "none", 0) + 1
                for cid, off in ci.message_index_offsets.items():
                    op, start, stop = rd._record_at(off, rd.size)
                    if op != Opcode.MESSAGE_INDEX:
                        continue
                    (n,) = struct.unpack_from("<I", rd.buf, start + 2)
                    p = per.setdefault(cid, {"count": 0, "first": None, "last": None, "gaps": 0})
                    for k in range(n // 16):
                        t, _ = _MI.unpack_from(rd.buf, start + 6 + 16 * k)
                        p["count"] += 1
                        p["first"] = t if p["first"] is None else min(p["first"], t)
                        p["last"] = t if p["last"] is None else max(p["last"], t)
            channels = s.channels
            schemas = s.schemas
            stats = s.statistics
            if stats is not None:  # chunks without message indexes: trust the statistics for counts
                for cid, n in stats.channel_message_counts.items():
                    per.setdefault(cid, {"count": n, "first": None, "last": None, "gaps": 0})["count"] = n
            chunks = len(s.chunk_indexes)
            start, end = (stats.message_start_time, stats.message_end_time) if stats else (0, 0)
            total = stats.message_count if stats else sum(p["count"] for p in per.values())
        else:
            last_seq: dict[int, int] = {}
            chunks = 0
            try:
                _scan(rd, per, last_seq, metadata)
            except RecordingError as e:  # report what was readable, and where it stopped
                problem = str(e)
            try:
                for off, op, content in rd.records(check_crcs=False):
                    if op == Opcode.CHUNK:
                        chunks += 1
                        (clen,) = struct.unpack_from("<I", content, 28)
                        c = bytes(content[32:32 + clen]).decode() or "none"
                        compression[c] = compression.get(c, 0) + 1
            except RecordingError:
                pass
            channels, schemas = rd.channels, rd.schemas
            firsts = [p["first"] for p in per.values() if p["first"] is not None]
            lasts = [p["last"] for p in per.values() if p["last"] is not None]
            start, end = (min(firsts), max(lasts)) if firsts else (0, 0)
            total = sum(p["count"] for p in per.values())
        notes = _notes(metadata).get("keys", {})
        keys = []
        for cid, ch in sorted(channels.items(), key=lambda kv: kv[1].topic):
            p = per.get(cid, {"count": 0, "first": None, "last": None, "gaps": 0})
            sc = schemas.get(ch.schema_id)
            note = notes.get(ch.metadata.get("zenoh.key", ch.topic), {})
            rate = None
            if p["first"] is not None and p["last"] is not None and p["last"] > p["first"] and p["count"] > 1:
                rate = (p["count"] - 1) / ((p["last"] - p["first"]) / 1e9)
            derived = "rowpilot.derived_from" in ch.metadata
            keys.append(KeyInfo(ch.topic, sc.name if sc else "(none)", ch.message_encoding, p["count"], p["first"],
                                p["last"], rate, None if derived else note.get("dropped"),
                                max(p["gaps"], 0 if derived else int(note.get("seq_gaps", 0))), derived))
        return RecordingInfo(path, rd.size, s is not None, start, end, total, chunks, compression, keys, problem)


def format_info(info: RecordingInfo) -> str:
    lines = [f"file:      {info.path} ({info.size_bytes / 1e6:.1f} MB)"
             + ("" if info.complete else "  [no summary: truncated; read by scanning, `rowpilot recover` it]")]
    if info.messages:
        lines.append(f"duration:  {info.duration_s:.3f} s")
        lines.append(f"start:     {_iso(info.start_ns)}  ({info.start_ns} ns)")
        lines.append(f"end:       {_iso(info.end_ns)}  ({info.end_ns} ns)")
    if info.problem:
        lines.append(f"problem:   {info.problem}")
    lines.append(f"messages:  {info.messages} in {info.chunks} chunks ("
                 + ", ".join(f"{k} {v}" for k, v in sorted(info.compression.items())) + ")")
    w = max([len(k.topic) for k in info.keys] + [3])
    ws = max([len(k.schema) for k in info.keys] + [6])
    lines.append(f"{'key':<{w}}  {'schema':<{ws}}  {'count':>8}  {'rate_hz':>8}  {'dropped':>7}  {'seq_gaps':>8}")
    for k in info.keys:
        rate = f"{k.rate_hz:8.2f}" if k.rate_hz is not None else f"{'-':>8}"
        dropped = f"{k.dropped:7d}" if k.dropped is not None else f"{'-':>7}"
        lines.append(f"{k.topic:<{w}}  {k.schema:<{ws}}  {k.count:8d}  {rate}  {dropped}  {k.seq_gaps:8d}")
    return "\n".join(lines)
