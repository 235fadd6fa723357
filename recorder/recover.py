"""Rewrite a recording that was cut short (kill -9, power loss, full disk) as a valid MCAP file.

The recorder closes a chunk at most `flush_s` after it opened and writes Schema and Channel records
the moment it sees a new key, so everything up to the last complete chunk stands on its own. Recovery
walks the data section record by record, keeps every complete record (a chunk only when it
decompresses and its CRC matches), copies the chunks byte for byte (no recompression), writes fresh
message indexes after each, and adds the summary and footer the recorder never wrote. A chunk whose
bytes are damaged but whose framing is intact is skipped and counted; the first record that runs past
the end of the file (or does not parse) ends the recovery.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, DataEnd, MessageIndex, MetadataIndex, Statistics, SummaryOffset

from rowpilot.errors import RecordingError
from rowpilot.recorder.mcapfile import MAGIC, crc32
from rowpilot.recorder.reader import McapReader

_MSG = struct.Struct("<HIQQ")


@dataclass(frozen=True)
class Recovered:
    output: str
    messages: int
    chunks: int
    skipped_chunks: int
    kept_bytes: int  # of the input, up to the last record kept
    input_bytes: int
    start_ns: int
    end_ns: int
    stopped: str  # why the walk stopped: "footer", "end of file" or the error at the first bad byte
    already_valid: bool


def recover(path: str, output: str | None = None) -> Recovered:
    """Write `output` (default `<stem>.recovered.mcap`) from the readable part of `path`."""
    output = output or f"{os.path.splitext(path)[0]}.recovered.mcap"
    if os.path.abspath(output) == os.path.abspath(path):
        raise RecordingError(f"{path}: recover writes a new file; give an output path other than the input")
    with McapReader(path) as rd:
        already_valid = False
        try:
            already_valid = rd.summary() is not None
        except RecordingError:
            already_valid = False
        out = open(output, "wb")
        pos = 0
        crc = 0

        def write(*bufs):
            nonlocal pos, crc
            for b in bufs:
                out.write(b)
                crc = crc32(b, crc)
                pos += len(b)

        write(MAGIC)
        schemas, channels, chunk_indexes, meta_indexes = [], [], [], []
        counts: dict[int, int] = {}
        seen_schemas: set[int] = set()
        seen_channels: set[int] = set()
        n_messages = skipped = 0
        start_ns = end_ns = None
        kept_end = len(MAGIC)
        stopped = "end of file"
        it = rd.records(check_crcs=False, stop_at_data_end=True)
        while True:
            try:
                off, op, content = next(it)
            except StopIteration:
                break
            except RecordingError as e:
                stopped = str(e)
                break
            rec_end = off + 9 + len(content)
            raw = rd.buf[off:rec_end]
            if op in (Opcode.DATA_END, Opcode.FOOTER):
                stopped = "footer"
                break
            if op == Opcode.HEADER:
                write(raw)
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                rd._learn(op, content)
                (sid,) = struct.unpack_from("<H", content, 0)
                seen = seen_schemas if op == Opcode.SCHEMA else seen_channels
                if sid not in seen:
                    seen.add(sid)
                    (schemas if op == Opcode.SCHEMA else channels).append(bytes(raw))
                write(raw)
            elif op == Opcode.METADATA:
                moff = pos
                write(raw)
                (nlen,) = struct.unpack_from("<I", content, 0)
                meta_indexes.append(MetadataIndex(offset=moff, length=len(raw),
                                                  name=bytes(content[4:4 + nlen]).decode(errors="replace")))
            elif op == Opcode.CHUNK:
                try:
                    inner = list(rd.chunk_records(off, content, check_crcs=True))
                except RecordingError:
                    skipped += 1
                    kept_end = rec_end
                    continue
                index: dict[int, list] = {}
                q = 0
                t0 = t1 = None
                for cop, cc in inner:
                    if cop == Opcode.MESSAGE:
                        cid, _seq, log_time, _pt = _MSG.unpack_from(cc, 0)
                        index.setdefault(cid, []).append((log_time, q))
                        counts[cid] = counts.get(cid, 0) + 1
                        n_messages += 1
                        t0 = log_time if t0 is None else min(t0, log_time)
                        t1 = log_time if t1 is None else max(t1, log_time)
                    elif cop in (Opcode.SCHEMA, Opcode.CHANNEL):  # other writers put these in chunks
                        rd._learn(cop, cc)
                        (sid,) = struct.unpack_from("<H", cc, 0)
                        seen = seen_schemas if cop == Opcode.SCHEMA else seen_channels
                        if sid not in seen:
                            seen.add(sid)
                            (schemas if cop == Opcode.SCHEMA else channels).append(
                                struct.pack("<BQ", cop, len(cc)) + bytes(cc))
                    q += 9 + len(cc)
                if t0 is not None:
                    start_ns = t0 if start_ns is None else min(start_ns, t0)
                    end_ns = t1 if end_ns is None else max(end_ns, t1)
                cstart = pos
                write(raw)
                rb = RecordBuilder()
                mi_start = pos
                offsets = {}
                for cid in sorted(index):
                    offsets[cid] = mi_start + rb.count
                    MessageIndex(channel_id=cid, records=index[cid]).write(rb)
                mi = rb.end()
                write(mi)
                s, e, usize, _ucrc = struct.unpack_from("<QQQI", content, 0)
                (clen,) = struct.unpack_from("<I", content, 28)
                codec = bytes(content[32:32 + clen]).decode()
                (rlen,) = struct.unpack_from("<Q", content, 32 + clen)
                chunk_indexes.append(ChunkIndex(
                    message_start_time=s, message_end_time=e, chunk_start_offset=cstart, chunk_length=len(raw),
                    message_index_offsets=offsets, message_index_length=len(mi), compression=codec,
                    compressed_size=rlen, uncompressed_size=usize))
            elif op == Opcode.MESSAGE:
                raise RecordingError(f"{rd.where(off)}: unchunked messages are not supported by recover")
            # message indexes, attachments and anything else of the old file are dropped: rebuilt above
            kept_end = rec_end

        rb = RecordBuilder()
        DataEnd(data_section_crc=crc).write(rb)
        write(rb.end())
        summary_start = pos
        sb = RecordBuilder()
        groups: list[SummaryOffset] = []

        def group(opcode, raws=None, records=None):
            gs = sb.count
            for r in raws or ():
                sb.write(r)
            for r in records or ():
                r.write(sb)
            if sb.count > gs:
                groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + gs,
                                            group_length=sb.count - gs))

        group(Opcode.SCHEMA, raws=schemas)
        group(Opcode.CHANNEL, raws=channels)
        group(Opcode.STATISTICS, records=[Statistics(
            message_count=n_messages, schema_count=len(schemas), channel_count=len(channels), attachment_count=0,
            metadata_count=len(meta_indexes), chunk_count=len(chunk_indexes),
            message_start_time=start_ns or 0, message_end_time=end_ns or 0,
            channel_message_counts={cid: counts.get(cid, 0) for cid in sorted(rd.channels)})])
        group(Opcode.CHUNK_INDEX, records=chunk_indexes)
        group(Opcode.METADATA_INDEX, records=meta_indexes)
        summary_offset_start = summary_start + sb.count
        for g in groups:
            g.write(sb)
        summary = sb.end()
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start)
        out.write(summary)
        out.write(footer_head + struct.pack("<I", crc32(footer_head, crc32(summary))))
        out.write(MAGIC)
        out.close()
        return Recovered(output, n_messages, len(chunk_indexes), skipped, kept_end, rd.size, start_ns or 0,
                         end_ns or 0, stopped, already_valid)
