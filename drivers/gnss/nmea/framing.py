"""Stage 1, framing: bytes -> candidate sentences (`split`); binary UBX and RTCM3 frames skipped whole.
See the package's docstring (rowpilot.drivers.gnss.nmea) for the readings and departures."""
from __future__ import annotations

import re
from dataclasses import dataclass

from rowpilot.drivers.gnss.nmea.params import NmeaParams


@dataclass(frozen=True)
class FramerState:
    pending: bytes = b""  # bytes of an incomplete sentence or binary frame, kept for the next call


_START = re.compile(rb"[$!\xb5\xd3]")
# body bytes: printable ASCII except the starters and '*'
_SENTENCE = re.compile(rb"[$!][\x20-\x23\x25-\x29\x2b-\x7e]*")
_HEX = b"0123456789ABCDEFabcdef"


def _ubx_ok(frame: bytes) -> bool:
    ck_a = ck_b = 0
    for b in frame[2:-2]:
        ck_a = (ck_a + b) & 0xFF
        ck_b = (ck_b + ck_a) & 0xFF
    return frame[-2] == ck_a and frame[-1] == ck_b


def _crc24q(data: bytes) -> int:
    crc = 0
    for b in data:
        crc ^= b << 16
        for _ in range(8):
            crc <<= 1
            if crc & 0x1000000:
                crc ^= 0x1864CFB
    return crc & 0xFFFFFF


def _binary_frame(buf: bytes, i: int, params: NmeaParams) -> int | None:
    """Length of a valid UBX/RTCM3 frame at buf[i], 0 if none is there, None if more bytes are needed."""
    n = len(buf) - i
    if buf[i] == 0xB5:
        if n < 2:
            return None
        if buf[i + 1] != 0x62:
            return 0
        if n < 6:
            return None
        total = 8 + int.from_bytes(buf[i + 4:i + 6], "little")
    else:  # 0xD3, RTCM 3: 6 reserved bits, 10-bit length, payload, CRC-24Q
        if n < 3:
            return None
        if buf[i + 1] & 0xFC:
            return 0
        total = 6 + (((buf[i + 1] & 0x03) << 8) | buf[i + 2])
    if total > params.max_binary_frame_bytes:
        return 0
    if n < total:
        return None
    frame = buf[i:i + total]
    if buf[i] == 0xB5:
        return total if _ubx_ok(frame) else 0
    return total if _crc24q(frame[:-3]) == int.from_bytes(frame[-3:], "big") else 0


def split(state: FramerState, data: bytes, params: NmeaParams, counts: dict[str, int],
          final: bool = False) -> tuple[FramerState, list[bytes]]:
    """Cut a byte stream into candidate sentences (`$...*hh` or `$...` ended by CR/LF).

    data: the next bytes of the stream, any size; `final=True` at the end of the stream, so that an
    incomplete tail is counted as truncated instead of kept.
    Returns the new state and the sentences found, each without CR/LF; `counts` is updated in place.
    """
    buf = state.pending + bytes(data)
    out: list[bytes] = []
    i, n = 0, len(buf)
    while i < n:
        m = _START.search(buf, i)
        start = m.start() if m else n
        # bytes before the next start are noise (CR/LF do not count)
        gap = buf[i:start]
        if gap:
            counts["skipped_bytes"] += len(gap) - gap.count(b"\r") - gap.count(b"\n")
        if m is None:
            i = n
            break
        i = start
        c = buf[i]
        if c in (0xB5, 0xD3):
            length = _binary_frame(buf, i, params)
            if length is None and not final:
                break  # wait for the rest of the frame
            if length:
                counts["binary_frames"] += 1
                i += length
            else:
                counts["skipped_bytes"] += 1
                i += 1
            continue
        s = _SENTENCE.match(buf, i)
        end = s.end()
        if end - i > params.max_sentence_bytes:
            counts["sentences"] += 1
            counts["oversize"] += 1
            # resume after the run of sentence bytes; its tail cannot start a sentence
            i = end
            continue
        if end == n:
            if final:
                counts["sentences"] += 1
                counts["truncated"] += 1
                i = n
            break  # wait for more
        nxt = buf[end]
        if nxt == 0x2A:  # '*': checksum follows
            if end + 3 > n:
                if final:
                    counts["sentences"] += 1
                    counts["truncated"] += 1
                    i = n
                break
            if buf[end + 1] in _HEX and buf[end + 2] in _HEX:
                if end + 3 - i > params.max_sentence_bytes:
                    counts["sentences"] += 1
                    counts["oversize"] += 1
                else:
                    counts["sentences"] += 1
                    out.append(buf[i:end + 3])
                i = end + 3
                continue
            counts["sentences"] += 1
            counts["truncated"] += 1
            i = end + 1
            continue
        if nxt in (0x0D, 0x0A):
            counts["sentences"] += 1
            out.append(buf[i:end])  # no checksum; parse_sentence decides
        elif end - i < 6:
            counts["skipped_bytes"] += end - i  # a stray '$' (a doubled "$$", a byte of binary)
        else:
            counts["sentences"] += 1
            counts["truncated"] += 1  # cut by a start byte, binary or a control byte
        i = end
    pending = buf[i:]
    if len(pending) > params.max_sentence_bytes + params.max_binary_frame_bytes:
        counts["skipped_bytes"] += len(pending)
        pending = b""
    return FramerState(pending), out

