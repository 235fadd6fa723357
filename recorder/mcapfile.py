"""MCAP writing with per-channel chunks, per-channel compression and time-bounded flushing.

The `mcap` package's Writer puts every channel into one chunk stream with one compression for the
whole file. A recording mixes 2.7 MB colour frames (zstd saves a quarter, lz4 nothing), depth frames
(both save three quarters) and 200-byte JSON messages (zstd saves most), so here every channel may
have its own chunk group and codec. MCAP allows this: compression is a property of each chunk.

Crash safety: a chunk is closed and handed to the OS once it holds `chunk_bytes` or spans
`chunk_span_ns` of log time, or when `flush_older_than` is called (the recorder calls it with the
wall clock twice a second). Schema and Channel records go to the data section the moment they are
registered, so that everything written before a `kill -9` stands on its own; `recover.py` then
only has to add the summary.

Record layouts follow https://mcap.dev/spec (v0). Records outside chunks are written with the
`mcap` package's own record classes; messages, which are the hot path, are packed here.
"""
from __future__ import annotations

import os
import struct
import time
from dataclasses import dataclass, field
from typing import BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

try:  # python-isal: the same CRC-32 as zlib's, ~10x faster here (27 vs 2.5 GB/s on a 4.6 MB frame pair)
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a dependency; zlib gives identical values, slower
    from zlib import crc32

MAGIC = b"\x89MCAP0\r\n"
LIBRARY = "rowpilot-recorder/1"

_MSG_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel_id, sequence, log_time, publish_time
_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed_size, uncompressed_crc

CODECS = ("", "lz4", "zstd")  # MCAP's names; "" is no compression


def compress(codec: str, data: bytes, zstd_level: int = 1) -> bytes:
    if codec == "":
        return data
    if codec == "lz4":
        return lz4.frame.compress(data)
    if codec == "zstd":
        return zstandard.ZstdCompressor(level=zstd_level).compress(data)
    raise ValueError(f"unknown MCAP compression {codec!r}; expected one of {CODECS} or 'auto'")


@dataclass
class CodecTrial:
    """What one codec did to one chunk: ratio (out/in) and throughput (uncompressed MB/s)."""

    codec: str
    ratio: float
    mb_per_s: float


def choose_codec(data: bytes, *, min_mb_per_s: float = 250.0, min_gain: float = 0.10,
                 zstd_level: int = 1) -> tuple[str, list[CodecTrial]]:
    """Pick a codec for a channel by compressing one of its chunks with each.

    Rule: start from no compression; take lz4, then zstd, if it runs at `min_mb_per_s` or faster
    (measured in this thread's CPU time)
    (so a 138 MB/s 720p RGB-D stream costs at most about half a core) and writes at least
    `min_gain` fewer bytes than the choice so far. On a real 720p colour frame (BoniRob JAI) lz4
    saves 3.5 % and zstd-1 28 % at ~560 MB/s, so colour gets zstd; on real depth both save ~75 %.
    """
    trials = [CodecTrial("", 1.0, float("inf"))]
    for codec in ("lz4", "zstd"):
        t0 = time.thread_time()  # CPU time: other processes on a shared machine do not make a codec look slow
        out = compress(codec, data, zstd_level)
        dt = max(time.thread_time() - t0, 1e-6)
        trials.append(CodecTrial(codec, len(out) / max(len(data), 1), len(data) / dt / 1e6))
    best = trials[0]
    for t in trials[1:]:
        if t.mb_per_s >= min_mb_per_s and t.ratio <= best.ratio * (1.0 - min_gain):
            best = t
    return best.codec, trials


@dataclass
class _Group:
    """An open chunk: the messages of one or more channels that share a codec."""

    name: str
    codec: str  # "", "lz4", "zstd" or "auto"
    parts: list = field(default_factory=list)
    size: int = 0
    start: int = 0
    end: int = 0
    n: int = 0
    opened_wall: float = 0.0
    index: dict = field(default_factory=dict)  # channel id -> [(log_time, offset)]
    chosen: str | None = None  # codec picked by an "auto" trial
    chunks_since_trial: int = 0
    trials: list = field(default_factory=list)
    bytes_in: int = 0
    bytes_out: int = 0


class McapWriter:
    """Append-only MCAP writer. Not thread safe: one writer thread owns it.

    path: the output file (created, truncated; with `exclusive`, never an existing one).
    chunk_bytes: a chunk is closed when its uncompressed size reaches this.
    chunk_span_ns: ... or when its messages span this much log time.
    retrial_chunks: an "auto" group re-measures its codec every this many chunks (scenes change).
    deterministic: no wall-clock flushing and no timing-based codec choice ("auto" means zstd), so
        that the same messages always give the same bytes.
    """

    def __init__(self, path: str, *, chunk_bytes: int = 8 << 20, chunk_span_ns: int = 500_000_000,
                 retrial_chunks: int = 64, zstd_level: int = 1, min_mb_per_s: float = 250.0,
                 deterministic: bool = False, profile: str = "", library: str = LIBRARY,
                 pressure=None, pressure_high: float = 0.25, exclusive: bool = False):
        self.path = str(path)
        # exclusive: FileExistsError rather than truncating a file that is there (the recorder's names)
        self._f: BinaryIO = open(self.path, "xb" if exclusive else "wb", buffering=0)
        self.chunk_bytes = chunk_bytes
        self.chunk_span_ns = chunk_span_ns
        self.retrial_chunks = retrial_chunks
        self.zstd_level = zstd_level
        self.min_mb_per_s = min_mb_per_s
        self.deterministic = deterministic
        self.pressure = pressure  # () -> fill of the recorder's queue in [0, 1]
        self.pressure_high = pressure_high
        self.downgraded_chunks = 0
        self._pos = 0
        self._crc = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._groups: dict[str, _Group] = {}
        self._channel_group: dict[int, _Group] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._counts: dict[int, int] = {}
        self.message_count = 0
        self.start_time = 0
        self.end_time = 0
        self.closed = False
        self._write(MAGIC)
        self._write_record(Header(profile=profile, library=library))

    # -- low level ------------------------------------------------------------------------------
    def _write(self, *bufs) -> None:
        fd = self._f.fileno()
        for i in range(0, len(bufs), 512):  # writev takes at most IOV_MAX (1024) buffers
            batch = bufs[i:i + 512]
            total = 0
            for b in batch:
                self._crc = crc32(b, self._crc)
                total += len(b)
            n = os.writev(fd, batch)
            if n < total:  # a short write (a signal, a full disk's last bytes): write the rest
                rest = memoryview(b"".join(batch))[n:]
                while len(rest):
                    rest = rest[os.write(fd, rest):]
            self._pos += total

    def _write_record(self, record) -> int:
        rb = RecordBuilder()
        record.write(rb)
        data = rb.end()
        offset = self._pos
        self._write(data)
        return offset

    @property
    def bytes_written(self) -> int:
        return self._pos

    # -- registration ---------------------------------------------------------------------------
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        schema = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._schemas[sid] = schema
        self._write_record(schema)
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None,
                    *, group: str | None = None, codec: str = "zstd") -> int:
        """Register a channel. Channels with the same `group` share chunks (and their codec)."""
        if codec not in CODECS and codec != "auto":
            raise ValueError(f"unknown MCAP compression {codec!r}; expected one of {CODECS} or 'auto'")
        cid = len(self._channels) + 1
        channel = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self._channels[cid] = channel
        self._counts[cid] = 0
        gname = group if group is not None else f"channel:{cid}"
        g = self._groups.get(gname)
        if g is None:
            g = self._groups[gname] = _Group(gname, codec)
        self._channel_group[cid] = g
        self._write_record(channel)
        return cid

    # -- messages -------------------------------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, publish_time: int, sequence: int, *data) -> None:
        """Append one message; `data` is one or more bytes-like parts (concatenated, not copied here)."""
        g = self._channel_group[channel_id]
        n = 0
        for d in data:
            n += len(d)
        if g.n == 0:
            g.start = g.end = log_time
            g.opened_wall = time.monotonic()
        elif g.n and (log_time - g.start >= self.chunk_span_ns):
            self._finalize(g)
            g.start = g.end = log_time
            g.opened_wall = time.monotonic()
        idx = g.index.get(channel_id)
        if idx is None:
            idx = g.index[channel_id] = []
        idx.append((log_time, g.size))
        g.parts.append(_MSG_HEAD.pack(Opcode.MESSAGE, 2 + 4 + 8 + 8 + n, channel_id, sequence & 0xFFFFFFFF,
                                      log_time, publish_time))
        g.parts.extend(data)
        g.size += _MSG_HEAD.size + n
        g.n += 1
        if log_time < g.start:
            g.start = log_time
        if log_time > g.end:
            g.end = log_time
        self._counts[channel_id] += 1
        if self.message_count == 0:
            self.start_time = self.end_time = log_time
        else:
            self.start_time = min(self.start_time, log_time)
            self.end_time = max(self.end_time, log_time)
        self.message_count += 1
        if g.size >= self.chunk_bytes:
            self._finalize(g)

    def flush_older_than(self, age_s: float) -> None:
        """Close every chunk opened more than `age_s` ago (wall clock); a no-op when deterministic."""
        if self.deterministic:
            return
        now = time.monotonic()
        for g in self._groups.values():
            if g.n and now - g.opened_wall >= age_s:
                self._finalize(g)

    def flush(self) -> None:
        for g in self._groups.values():
            if g.n:
                self._finalize(g)

    def _codec_for(self, g: _Group, data: bytes) -> str:
        if g.codec != "auto":
            return g.codec
        if self.deterministic:
            return "zstd"
        if g.chosen is None or g.chunks_since_trial >= self.retrial_chunks:
            g.chosen, g.trials = choose_codec(data, min_mb_per_s=self.min_mb_per_s, zstd_level=self.zstd_level)
            g.chunks_since_trial = 0
        g.chunks_since_trial += 1
        if g.chosen == "zstd" and self.pressure is not None and self.pressure() > self.pressure_high:
            # falling behind (a starved CPU): a cheaper codec now beats a dropped frame later
            self.downgraded_chunks += 1
            ratio = {t.codec: t.ratio for t in g.trials}
            return "lz4" if ratio.get("lz4", 1.0) <= 0.9 else ""
        return g.chosen

    def _finalize(self, g: _Group) -> None:
        # Compress part by part (no joined copy of the chunk): one pass for the CRC, one for the codec.
        size = g.size
        if g.codec == "auto" and not self.deterministic and (g.chosen is None or g.chunks_since_trial >= self.retrial_chunks):
            codec = self._codec_for(g, b"".join(g.parts))
        else:
            codec = self._codec_for(g, b"")
        crc = 0
        if codec == "":
            for part in g.parts:
                crc = crc32(part, crc)
            packed_parts = g.parts
        else:
            if codec == "zstd":
                c = zstandard.ZstdCompressor(level=self.zstd_level).compressobj(size=size)
                packed_parts = []
            else:
                c = lz4.frame.LZ4FrameCompressor()
                packed_parts = [c.begin(size)]
            for part in g.parts:
                crc = crc32(part, crc)
                out = c.compress(part)
                if out:
                    packed_parts.append(out)
            packed_parts.append(c.flush())
        packed_len = sum(len(p) for p in packed_parts)
        cbytes = codec.encode()
        length = 8 + 8 + 8 + 4 + 4 + len(cbytes) + 8 + packed_len
        head = _CHUNK_HEAD.pack(Opcode.CHUNK, length, g.start, g.end, size, crc)
        chunk_start = self._pos
        self._write(head, struct.pack("<I", len(cbytes)), cbytes, struct.pack("<Q", packed_len), *packed_parts)
        chunk_length = self._pos - chunk_start
        offsets = {}
        rb = RecordBuilder()
        mi_start = self._pos
        for cid in sorted(g.index):
            offsets[cid] = mi_start + rb.count
            MessageIndex(channel_id=cid, records=g.index[cid]).write(rb)
        mi = rb.end()
        self._write(mi)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=g.start, message_end_time=g.end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=len(mi),
            compression=codec, compressed_size=packed_len, uncompressed_size=size))
        g.bytes_in += size
        g.bytes_out += packed_len
        g.parts = []
        g.size = 0
        g.n = 0
        g.index = {}

    # -- the end --------------------------------------------------------------------------------
    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._pos
        self._write_record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=self._pos - offset, name=name))

    def group_stats(self) -> dict[str, dict]:
        """Per chunk group: codec, bytes in and out, the last codec trial."""
        out = {"downgraded_chunks": self.downgraded_chunks} if self.downgraded_chunks else {}
        for g in self._groups.values():
            out[g.name] = {"codec": g.chosen if g.codec == "auto" else g.codec, "bytes_in": g.bytes_in,
                           "bytes_out": g.bytes_out,
                           "trials": [(t.codec, round(t.ratio, 4), round(t.mb_per_s, 1)) for t in g.trials]}
        return out

    def close(self) -> None:
        """Close open chunks, write the summary and the footer."""
        if self.closed:
            return
        self.flush()
        self._write_record(DataEnd(data_section_crc=self._crc))
        summary_start = self._pos
        rb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode, records):
            start = rb.count
            for r in records:
                r.write(rb)
            if rb.count > start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=rb.count - start))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=self.message_count, schema_count=len(self._schemas),
            channel_count=len(self._channels), attachment_count=0, metadata_count=len(self._metadata_indexes),
            chunk_count=len(self._chunk_indexes), message_start_time=self.start_time,
            message_end_time=self.end_time, channel_message_counts=dict(self._counts))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + rb.count
        for o in offsets:
            o.write(rb)
        summary = rb.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start)
        summary_crc = crc32(footer_head, crc32(summary))
        self._f.write(summary)
        self._f.write(footer_head + struct.pack("<I", summary_crc))
        self._f.write(MAGIC)
        self._f.close()
        self.closed = True

    def abandon(self) -> None:
        """Close the file without a summary (what a crash leaves; used by tests)."""
        self.flush()
        self._f.close()
        self.closed = True
