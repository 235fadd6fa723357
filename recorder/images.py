"""Frames as Foxglove images, both ways: the foxglove.RawImage protobuf packed around a frame's
pixels without copying them (`raw_image_parts`) and parsed back into the FRAME_HEADER + pixels it
was recorded from; a foxglove.CompressedImage (JPEG, PNG, zdepth) decoded into a Frame; the
colour-mapped JPEG preview of a depth frame. recorder/schemas.py decides which a key gets.
"""
from __future__ import annotations

import struct

import foxglove.messages as fg
import numpy as np

from rowpilot.errors import DecodeError, RecordingError
from rowpilot.messages.camera import Frame, pack_frame_header, unpack_frame
from rowpilot.messages.foxglove import fg_time
from rowpilot.recorder import depthcodec


# -- protobuf, just what RawImage needs ------------------------------------------------------------
def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _timestamp(stamp_ns: int) -> bytes:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    inner = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
    return b"\x0a" + _varint(len(inner)) + inner


def _string(tag: int, s: str) -> bytes:
    b = s.encode()
    return (bytes([tag]) + _varint(len(b)) + b) if b else b""


def raw_image_parts(stamp_ns: int, frame_id: str, width: int, height: int, encoding: str, step: int,
                    pixels) -> tuple[bytes, object, bytes]:
    """foxglove.RawImage protobuf as (prefix, pixels, suffix); b"".join of them is the message.

    Field order is foxglove-sdk's (timestamp, width, height, encoding, step, data, frame_id).
    """
    n = len(pixels) if not isinstance(pixels, memoryview) else pixels.nbytes
    prefix = (_timestamp(stamp_ns) + b"\x15" + struct.pack("<I", width) + b"\x1d" + struct.pack("<I", height)
              + _string(0x22, encoding) + b"\x2d" + struct.pack("<I", step) + (b"\x32" + _varint(n) if n else b""))
    return prefix, pixels, _string(0x3a, frame_id)


def _read_varint(buf: memoryview, p: int) -> tuple[int, int]:
    shift = n = 0
    while True:
        if p >= len(buf):
            raise ValueError("varint runs past the end")
        b = buf[p]
        p += 1
        n |= (b & 0x7F) << shift
        if not b & 0x80:
            return n, p
        shift += 7


def parse_protobuf(buf: memoryview) -> dict[int, object]:
    """Top-level fields of a protobuf message: number -> int (varint/fixed) or memoryview (bytes)."""
    out: dict[int, object] = {}
    p = 0
    while p < len(buf):
        key, p = _read_varint(buf, p)
        num, wt = key >> 3, key & 7
        if wt == 0:
            out[num], p = _read_varint(buf, p)
        elif wt == 1:
            out[num] = struct.unpack_from("<Q", buf, p)[0]
            p += 8
        elif wt == 5:
            out[num] = struct.unpack_from("<I", buf, p)[0]
            p += 4
        elif wt == 2:
            n, p = _read_varint(buf, p)
            if p + n > len(buf):
                raise ValueError(f"field {num} of {n} bytes runs past the end")
            out[num] = buf[p:p + n]
            p += n
        else:
            raise ValueError(f"unsupported protobuf wire type {wt}")
    return out


def raw_image_to_frame_bytes(data: memoryview, seq: int, publish_time: int, topic: str = "?") -> bytes:
    """A foxglove.RawImage message back to the FRAME_HEADER + pixels it was recorded from (one copy)."""
    try:
        f = parse_protobuf(memoryview(data))
        width, height, step = int(f.get(2, 0)), int(f.get(3, 0)), int(f.get(5, 0))
        encoding = bytes(f.get(4, b"")).decode()
        pixels = f.get(6, memoryview(b""))
        out = b"".join((pack_frame_header(publish_time, seq, encoding, width, height, step), pixels))
        unpack_frame(out, topic)  # validates sizes and encoding; a view, no copy
        return out
    except (ValueError, struct.error, UnicodeDecodeError, DecodeError) as e:
        raise RecordingError(f"{topic} (seq {seq}): not a decodable foxglove.RawImage ({e})") from None


def frame_from_raw_image(data: memoryview, seq: int, publish_time: int, topic: str = "?") -> Frame:
    """A foxglove.RawImage message back to the rowpilot Frame it was recorded from."""
    return unpack_frame(raw_image_to_frame_bytes(data, seq, publish_time, topic), topic)


def frame_from_compressed(data: memoryview, seq: int, publish_time: int, topic: str, encoding: str) -> Frame:
    try:
        f = parse_protobuf(memoryview(data))
    except (ValueError, struct.error) as e:
        raise RecordingError(f"{topic} (seq {seq}): not a decodable foxglove.CompressedImage ({e})") from None
    fmt = bytes(f.get(3, b"")).decode(errors="replace")
    if fmt in depthcodec.FORMATS:
        try:
            return Frame(publish_time, seq, encoding, depthcodec.decode(f.get(2, b"")))
        except ValueError as e:
            raise RecordingError(f"{topic} (seq {seq}): {fmt} depth does not decode ({e})") from None
    import cv2  # only for CompressedImage channels: keeps `rowpilot replay` quick to start

    img = cv2.imdecode(np.frombuffer(bytes(f.get(2, b"")), np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingError(f"{topic} (seq {seq}): compressed image does not decode")
    if encoding == "rgb8":  # OpenCV encoded (and decodes) BGR
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return Frame(publish_time, seq, encoding, np.ascontiguousarray(img))


def depth_preview(payload, key: str, max_depth_m: float) -> bytes:
    """A foxglove.CompressedImage JPEG of a depth frame for viewing: half size, 0..max_depth_m on
    OpenCV's TURBO colour map (near blue, far red), holes black."""
    import cv2

    frame = unpack_frame(payload, key)
    d = frame.data[::2, ::2]
    scaled = np.clip(d.astype(np.float32) * (255.0 / (max_depth_m * 1000.0)), 0, 255).astype(np.uint8)
    img = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)
    img[d == 0] = 0
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 80])
    if not ok:
        raise DecodeError(key, frame.seq, "depth preview does not encode as JPEG")
    return fg.CompressedImage(timestamp=fg_time(frame.stamp_ns), frame_id=key, data=buf.tobytes(),
                              format="jpeg").encode()
