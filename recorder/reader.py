"""Reading MCAP recordings, with errors that name the file and the byte offset.

`McapReader(path)` reads any MCAP file (ours or another writer's):
- `records()`: every record of the data section in file order, CRCs checked, chunks opened;
  stops with a RecordingError at the first byte that does not parse.
- `summary()`: schemas, channels, statistics, chunk indexes and metadata from the summary section,
  or None when the file has no footer (a recording that was killed: `rowpilot recover` it).
- `messages(start_ns, end_ns, topics)`: messages in log-time order, through the chunk index.
"""
from __future__ import annotations

import heapq
import io
import json
import mmap
import os
import struct
from dataclasses import dataclass, field
from typing import Iterator

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Metadata, Schema, Statistics

from rowpilot.errors import RecordingError
from rowpilot.recorder.mcapfile import MAGIC, crc32

_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary_start, summary_offset_start, summary_crc

OPCODE_NAMES = {int(o): o.name.lower() for o in Opcode}


@dataclass(frozen=True)
class Msg:
    """One message: the channel it belongs to, its times (ns) and its payload."""

    channel: Channel
    sequence: int
    log_time: int
    publish_time: int
    data: memoryview


@dataclass
class Summary:
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    statistics: Statistics | None
    chunk_indexes: list[ChunkIndex]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)


def _parse(cls, content: memoryview):
    return cls.read(ReadDataStream(io.BytesIO(bytes(content))))


def decompress(codec: str, data: memoryview, size: int, where: str) -> bytes:
    try:
        if codec == "":
            return bytes(data)
        if codec == "zstd":
            return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
        if codec == "lz4":
            return lz4.frame.decompress(bytes(data))
    except Exception as e:  # the codecs raise their own types; any of them means a broken chunk
        raise RecordingError(f"{where}: {codec} chunk does not decompress ({e})") from None
    raise RecordingError(f"{where}: unknown chunk compression {codec!r}")


class McapReader:
    """An MCAP file opened for reading (memory-mapped). Use as a context manager or call close()."""

    def __init__(self, path: str | os.PathLike):
        self.path = str(path)
        try:
            self._file = open(self.path, "rb")
        except OSError as e:
            raise RecordingError(f"{self.path}: cannot open ({e.strerror})") from None
        self.size = os.fstat(self._file.fileno()).st_size
        if self.size < len(MAGIC):
            self._file.close()
            raise RecordingError(f"{self.path}: offset 0: {self.size} bytes is too short for an MCAP file "
                                 f"(expected the 8-byte magic {MAGIC!r})")
        self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        self.buf = memoryview(self._map)
        if bytes(self.buf[:8]) != MAGIC:
            head = bytes(self.buf[:8])
            self.close()
            raise RecordingError(f"{self.path}: offset 0: not an MCAP file (expected magic {MAGIC!r}, found {head!r})")
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._summary: Summary | None | bool = False

    def close(self) -> None:
        try:
            self.buf.release()
            self._map.close()
        except (BufferError, ValueError, AttributeError):
            pass
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def where(self, offset: int) -> str:
        return f"{self.path}: offset {offset}"

    # -- records -----------------------------------------------------------------------------------
    def _record_at(self, pos: int, end: int) -> tuple[int, int, int]:
        """(opcode, content start, content end) of the record at pos; RecordingError if it runs past end."""
        if pos + 9 > end:
            raise RecordingError(f"{self.where(pos)}: truncated record header ({end - pos} of 9 bytes); "
                                 f"the file ends early (was the recorder killed? try `rowpilot recover {self.path}`)")
        op, length = _REC.unpack_from(self.buf, pos)
        if pos + 9 + length > end:
            name = OPCODE_NAMES.get(op, f"opcode 0x{op:02x}")
            if op not in OPCODE_NAMES:
                raise RecordingError(f"{self.where(pos)}: garbage: unknown record opcode 0x{op:02x} with length {length}")
            raise RecordingError(f"{self.where(pos)}: truncated {name} record: needs {length} bytes, "
                                 f"{end - pos - 9} left (was the recorder killed? try `rowpilot recover {self.path}`)")
        return op, pos + 9, pos + 9 + length

    def records(self, *, check_crcs: bool = True, stop_at_data_end: bool = True) -> Iterator[tuple[int, int, memoryview]]:
        """(offset, opcode, content) of every top-level record after the magic, in file order."""
        pos = len(MAGIC)
        end = self.size
        while pos < end:
            op, start, stop = self._record_at(pos, end)
            if op not in OPCODE_NAMES:
                raise RecordingError(f"{self.where(pos)}: garbage: unknown record opcode 0x{op:02x}")
            content = self.buf[start:stop]
            if op == Opcode.DATA_END:
                if check_crcs:
                    (crc,) = struct.unpack_from("<I", content, 0)
                    if crc and crc32(self.buf[:pos]) != crc:
                        raise RecordingError(f"{self.where(pos)}: data section CRC mismatch")
                yield pos, op, content
                if stop_at_data_end:
                    return
            elif op == Opcode.FOOTER:
                yield pos, op, content
                return
            else:
                yield pos, op, content
            pos = stop

    def chunk_records(self, offset: int, content: memoryview, *, check_crcs: bool = True) -> Iterator[tuple[int, memoryview]]:
        """(opcode, content) of the records inside the chunk record at `offset`."""
        if len(content) < _CHUNK.size + 4:
            raise RecordingError(f"{self.where(offset)}: chunk record of {len(content)} bytes is too short")
        start, end, usize, ucrc = _CHUNK.unpack_from(content, 0)
        p = _CHUNK.size
        (clen,) = struct.unpack_from("<I", content, p)
        p += 4
        codec = bytes(content[p:p + clen]).decode(errors="replace")
        p += clen
        if p + 8 > len(content):
            raise RecordingError(f"{self.where(offset)}: chunk record cut short")
        (rlen,) = struct.unpack_from("<Q", content, p)
        p += 8
        if p + rlen > len(content):
            raise RecordingError(f"{self.where(offset)}: chunk says {rlen} bytes of records, record holds {len(content) - p}")
        data = decompress(codec, content[p:p + rlen], usize, self.where(offset))
        if len(data) != usize:
            raise RecordingError(f"{self.where(offset)}: chunk decompresses to {len(data)} bytes, header says {usize}")
        if check_crcs and ucrc and crc32(data) != ucrc:
            raise RecordingError(f"{self.where(offset)}: chunk CRC mismatch (stored {ucrc:#010x}, "
                                 f"computed {crc32(data):#010x})")
        mv = memoryview(data)
        q = 0
        while q < len(mv):
            if q + 9 > len(mv):
                raise RecordingError(f"{self.where(offset)}: record at chunk offset {q} is cut short")
            op, length = _REC.unpack_from(mv, q)
            if q + 9 + length > len(mv):
                raise RecordingError(f"{self.where(offset)}: record at chunk offset {q} runs past the chunk")
            yield op, mv[q + 9:q + 9 + length]
            q += 9 + length

    def _message(self, content: memoryview, where: int) -> Msg:
        cid, seq, log_time, publish_time = _MSG.unpack_from(content, 0)
        ch = self._channels.get(cid)
        if ch is None:
            raise RecordingError(f"{self.where(where)}: message on channel {cid}, which no Channel record declared")
        return Msg(ch, seq, log_time, publish_time, content[_MSG.size:])

    def _learn(self, op: int, content: memoryview) -> None:
        if op == Opcode.SCHEMA:
            s = _parse(Schema, content)
            self._schemas[s.id] = s
        elif op == Opcode.CHANNEL:
            c = _parse(Channel, content)
            self._channels[c.id] = c

    def scan(self, *, check_crcs: bool = True) -> Iterator[tuple[str, object, int]]:
        """Everything in file order: ("schema", Schema, off), ("channel", Channel, off),
        ("message", Msg, off), ("metadata", Metadata, off), ("end", None, off)."""
        for off, op, content in self.records(check_crcs=check_crcs):
            if op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._learn(op, content)
                yield ("schema" if op == Opcode.SCHEMA else "channel",
                       (self._schemas if op == Opcode.SCHEMA else self._channels)[
                           struct.unpack_from("<H", content, 0)[0]], off)
            elif op == Opcode.MESSAGE:
                yield "message", self._message(content, off), off
            elif op == Opcode.CHUNK:
                for cop, cc in self.chunk_records(off, content, check_crcs=check_crcs):
                    if cop in (Opcode.SCHEMA, Opcode.CHANNEL):
                        self._learn(cop, cc)
                    elif cop == Opcode.MESSAGE:
                        yield "message", self._message(cc, off), off
            elif op == Opcode.METADATA:
                yield "metadata", _parse(Metadata, content), off
            elif op in (Opcode.DATA_END, Opcode.FOOTER):
                yield "end", None, off

    # -- summary -----------------------------------------------------------------------------------
    def summary(self) -> Summary | None:
        """The summary section, or None when the file has no footer (truncated)."""
        if self._summary is not False:
            return self._summary  # type: ignore[return-value]
        self._summary = None
        fpos = self.size - len(MAGIC) - _FOOTER.size
        if fpos < len(MAGIC) or bytes(self.buf[-8:]) != MAGIC:
            return None
        op, length, sstart, soff, scrc = _FOOTER.unpack_from(self.buf, fpos)
        if op != Opcode.FOOTER or length != 20:
            return None
        if sstart == 0:
            return None
        if not (len(MAGIC) <= sstart <= fpos):
            raise RecordingError(f"{self.where(fpos)}: footer points at summary offset {sstart}, outside the file")
        if scrc and crc32(self.buf[fpos:fpos + 1 + 8 + 16], crc32(self.buf[sstart:fpos])) != scrc:
            raise RecordingError(f"{self.where(sstart)}: summary section CRC mismatch")
        schemas, channels, chunks, meta_idx = {}, {}, [], []
        stats = None
        pos = sstart
        while pos < fpos:
            op, start, stop = self._record_at(pos, fpos)
            content = self.buf[start:stop]
            if op == Opcode.SCHEMA:
                s = _parse(Schema, content)
                schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                c = _parse(Channel, content)
                channels[c.id] = c
            elif op == Opcode.STATISTICS:
                stats = _parse(Statistics, content)
            elif op == Opcode.CHUNK_INDEX:
                chunks.append(_parse(ChunkIndex, content))
            elif op == Opcode.METADATA_INDEX:
                (moff, mlen) = struct.unpack_from("<QQ", content, 0)
                meta_idx.append((moff, mlen))
            pos = stop
        metadata = {}
        for moff, mlen in meta_idx:
            op, start, stop = self._record_at(moff, self.size)
            if op != Opcode.METADATA:
                raise RecordingError(f"{self.where(moff)}: metadata index points at a {OPCODE_NAMES.get(op, op)} record")
            m = _parse(Metadata, self.buf[start:stop])
            metadata[m.name] = m.metadata
        self._schemas.update(schemas)
        self._channels.update(channels)
        self._summary = Summary(schemas, channels, stats, chunks, metadata)
        return self._summary

    def require_summary(self) -> Summary:
        s = self.summary()
        if s is None:
            raise RecordingError(f"{self.where(self.size)}: no footer: the file ends without its summary "
                                 f"(was the recorder killed?); run `rowpilot recover {self.path}`")
        return s

    @property
    def schemas(self) -> dict[int, Schema]:
        return self._schemas

    @property
    def channels(self) -> dict[int, Channel]:
        return self._channels

    # -- messages in log-time order ----------------------------------------------------------------
    def messages(self, start_ns: int | None = None, end_ns: int | None = None,
                 topics: set[str] | None = None, *, check_crcs: bool = True) -> Iterator[Msg]:
        """Messages with start_ns <= log_time < end_ns on `topics`, in log-time order (ties: file order)."""
        s = self.require_summary()
        want = None if topics is None else {c.id for c in s.channels.values() if c.topic in topics}
        chunks = sorted((c for c in s.chunk_indexes
                         if (start_ns is None or c.message_end_time >= start_ns)
                         and (end_ns is None or c.message_start_time < end_ns)
                         and (want is None or not c.message_index_offsets or set(c.message_index_offsets) & want)),
                        key=lambda c: (c.message_start_time, c.chunk_start_offset))
        heap: list = []
        i = 0
        n = 0
        while i < len(chunks) or heap:
            while i < len(chunks) and (not heap or chunks[i].message_start_time <= heap[0][0]):
                ci = chunks[i]
                op, start, stop = self._record_at(ci.chunk_start_offset, self.size)
                if op != Opcode.CHUNK:
                    raise RecordingError(f"{self.where(ci.chunk_start_offset)}: chunk index points at a "
                                         f"{OPCODE_NAMES.get(op, op)} record")
                for cop, cc in self.chunk_records(ci.chunk_start_offset, self.buf[start:stop], check_crcs=check_crcs):
                    if cop == Opcode.MESSAGE:
                        m = self._message(cc, ci.chunk_start_offset)
                        if want is not None and m.channel.id not in want:
                            continue
                        if (start_ns is not None and m.log_time < start_ns) or (end_ns is not None and m.log_time >= end_ns):
                            continue
                        heapq.heappush(heap, (m.log_time, n, m))
                        n += 1
                    elif cop in (Opcode.SCHEMA, Opcode.CHANNEL):
                        self._learn(cop, cc)
                i += 1
            if heap:
                yield heapq.heappop(heap)[2]


def recorder_metadata(summary: Summary | None) -> dict:
    """The recorder's own notes (drops per topic, codecs), or {} for a file not written by us."""
    if summary is None or "rowpilot.recorder" not in summary.metadata:
        return {}
    try:
        return json.loads(summary.metadata["rowpilot.recorder"].get("json", "{}"))
    except ValueError:
        return {}
