"""What a recorded key becomes in the MCAP file: its channel, schema and message bytes.

- Small messages (Zenoh encoding `application/json;<TypeName>`) are stored as the JSON bytes that
  were on the wire, on a channel named after the key, with the type's JSON Schema. Replay publishes
  those same bytes.
- Frames (rowpilot.messages.camera: FRAME_HEADER + pixels) are stored as foxglove.RawImage
  (protobuf), lossless, so Foxglove shows them and replay rebuilds the identical frame
  (stamp = publish_time, seq = the MCAP sequence). The RawImage bytes are packed here around the
  pixel buffer, without copying it; tests check them against foxglove-sdk's own encoder.
  `image_format="jpeg"` (colour) or `"png"` (colour or 16-bit depth) stores foxglove.CompressedImage
  instead: far smaller, but JPEG is lossy, so a replay of it is not bit-exact. 16-bit depth under
  "jpeg" (or `depth_format="zdepth"`) is stored lossless as CompressedImage format "zdepth" (zstd
  over row differences, `depthcodec.py`), or on a 1 % ln-depth grid as "zdepth-lossy"; Foxglove
  cannot draw those, so a derived `<key>/preview` channel carries a colour-mapped JPEG of the depth
  at a lower rate (`depth_preview`).
- Where a Foxglove well-known schema fits a small message, derived channels `<key><suffix>` carry
  it, as rowpilot.messages.foxglove.VIEWS converts it (the live view uses the same conversions):
  CameraInfo as `/foxglove` CameraCalibration and `/transform`, a GNSS fix as `/foxglove`
  LocationFix, rows, bolls, edge and headland as `/annotations` and `/scene`, State as `/transform`.
  Replay skips derived channels (metadata `rowpilot.derived_from`).
- Anything else is stored as it came, encoding `application/octet-stream`, without a schema.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field

import foxglove.messages as fg
import msgspec
import numpy as np

from rowpilot.errors import DecodeError, RecordingError
from rowpilot.frames import FRAME_ENCODING  # the Zenoh encoding replay puts on frames (re-exported)
from rowpilot.messages import REGISTRY, json_schema, type_from_encoding
from rowpilot.messages.camera import FRAME_HEADER, FRAME_MAGIC, Frame, pack_frame_header, unpack_frame
from rowpilot.messages.foxglove import DERIVED_SUFFIX, VIEWS, fg_time, schema_of
from rowpilot.recorder import depthcodec

RAW_IMAGE_SCHEMA = schema_of(fg.RawImage)
COMPRESSED_IMAGE_SCHEMA = schema_of(fg.CompressedImage)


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


# -- channel plans ---------------------------------------------------------------------------------
@dataclass
class Plan:
    """How one Zenoh key is written: its main channel, and optionally a derived Foxglove channel."""

    key: str
    kind: str  # "json" | "frame" | "bytes"
    topic: str
    message_encoding: str
    schema: tuple[str, str, bytes] | None
    metadata: dict[str, str]
    codec: str
    group: str | None
    type_name: str | None = None
    image_format: str = "raw"  # frames: "raw" | "jpeg" | "png" | "zdepth" | "zdepth-lossy"
    derived: list = field(default_factory=list)  # [(suffix, schema, converter)]
    msg_cls: type | None = None
    channel_id: int = 0
    derived_channel_ids: list = field(default_factory=list)
    extras: dict = field(default_factory=dict)
    namespace: str | None = None  # for the derived channels' CameraInfo (namespace_of)


def namespace_of(key: str, type_name: str | None) -> str | None:
    """The namespace a key is under, from its well-known suffix (rowpilot.messages.KEY_TYPES):
    ("rover/1/camera/info", "CameraInfo") -> "rover/1"; None when the key is not a well-known one."""
    from rowpilot.messages import KEY_TYPES

    for rel, t in KEY_TYPES.items():
        if t == type_name and (key == rel or key.endswith("/" + rel)):
            return key[:len(key) - len(rel)].rstrip("/")
    return None


def is_frame(payload) -> bool:
    return len(payload) >= FRAME_HEADER.size and bytes(payload[:4]) == FRAME_MAGIC


DEPTH_FORMATS = ("auto", "raw", "png") + depthcodec.FORMATS


def plan_for(key: str, encoding: str, payload, *, codecs: dict[str, str], image_formats: dict[str, str],
             depth_format: str = "auto", depth_rel_step: float = 0.01, jpeg_quality: int = 90) -> Plan:
    """The channel plan for the first sample seen on `key`.

    codecs: {"frame": ..., "json": ..., "bytes": ...} chunk compression per kind ("auto" measures).
    image_formats: key (or "*") -> "raw" | "jpeg" | "png".
    depth_format: what 16-bit frames become: "auto" (as image_formats says, "jpeg" meaning "zdepth":
    JPEG has no 16-bit samples) or one of DEPTH_FORMATS. depth_rel_step: the "zdepth-lossy" grid.
    jpeg_quality: of "jpeg" frames (1-100).
    """
    encoding = str(encoding)
    meta = {"zenoh.key": key, "zenoh.encoding": encoding}
    if is_frame(payload):
        fmt = image_formats.get(key, image_formats.get("*", "raw"))
        frame = unpack_frame(payload, key)
        if frame.data.dtype != np.uint8:
            if depth_format not in DEPTH_FORMATS:
                raise ValueError(f"depth_format must be one of {DEPTH_FORMATS}, found {depth_format!r}")
            fmt = depth_format if depth_format != "auto" else ("zdepth" if fmt == "jpeg" else fmt)
            if fmt in depthcodec.FORMATS and frame.data.ndim != 2:
                fmt = "png"  # zdepth is for one-channel images; a 16-bit colour image goes as PNG
        schema = RAW_IMAGE_SCHEMA if fmt == "raw" else COMPRESSED_IMAGE_SCHEMA
        meta.update({"rowpilot.kind": "frame", "rowpilot.frame_encoding": frame.encoding, "rowpilot.image_format": fmt})
        extras = {"jpeg_quality": int(jpeg_quality)} if fmt == "jpeg" else {}
        if fmt == "zdepth-lossy":
            meta["rowpilot.depth_rel_step"] = repr(depth_rel_step)
            extras["rel_step"] = depth_rel_step
        # each frame stream gets its own chunks: its codec is measured on its own pixels
        return Plan(key, "frame", key, "protobuf", schema, meta, codecs.get("frame", "auto"), key,
                    image_format=fmt, extras=extras)
    cls = type_from_encoding(encoding)
    if encoding.startswith("application/json") or encoding.startswith("text/json"):
        if cls is not None:
            schema = (cls.__name__, "jsonschema", json.dumps(json_schema(cls), sort_keys=True).encode())
            meta.update({"rowpilot.kind": "json", "rowpilot.type": cls.__name__})
            return Plan(key, "json", key, "json", schema, meta, codecs.get("json", "zstd"), "json",
                        type_name=cls.__name__, derived=VIEWS.get(cls.__name__, []), msg_cls=cls,
                        namespace=namespace_of(key, cls.__name__))
        meta["rowpilot.kind"] = "json"
        name = encoding.partition(";")[2] or "json"
        return Plan(key, "json", key, "json", (name, "jsonschema", b"{}"), meta, codecs.get("json", "zstd"), "json")
    meta["rowpilot.kind"] = "bytes"
    return Plan(key, "bytes", key, "application/octet-stream", None, meta, codecs.get("bytes", "zstd"), "json")


def frame_message_parts(plan: Plan, payload) -> tuple[int, int, list]:
    """(publish_time, sequence, message parts) for a frame payload, without copying raw pixels."""
    frame = unpack_frame(payload, plan.key)
    if plan.image_format == "raw":
        mv = memoryview(payload)
        if frame.step * frame.height + FRAME_HEADER.size <= len(mv):
            pixels = mv[FRAME_HEADER.size:FRAME_HEADER.size + frame.step * frame.height]
        else:  # unreachable: unpack_frame checked the size
            pixels = frame.data.tobytes()
        prefix, px, suffix = raw_image_parts(frame.stamp_ns, plan.key, frame.width, frame.height, frame.encoding,
                                             frame.step, pixels)
        return frame.stamp_ns, frame.seq, [prefix, px, suffix]
    if plan.image_format in depthcodec.FORMATS:
        data = depthcodec.encode(frame.data, plan.extras.get("rel_step", 0.0) if plan.image_format == "zdepth-lossy" else 0.0)
        msg = fg.CompressedImage(timestamp=fg_time(frame.stamp_ns), frame_id=plan.key, data=data,
                                 format=plan.image_format).encode()
        return frame.stamp_ns, frame.seq, [msg]
    import cv2  # only for CompressedImage channels

    ext = ".jpg" if plan.image_format == "jpeg" else ".png"
    params = [cv2.IMWRITE_JPEG_QUALITY, plan.extras.get("jpeg_quality", 90)] if ext == ".jpg" else \
        [cv2.IMWRITE_PNG_COMPRESSION, 1]
    data = frame.data
    if frame.encoding == "rgb8":
        data = cv2.cvtColor(data, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(ext, data, params)
    if not ok:
        raise DecodeError(plan.key, frame.seq, f"{frame.encoding} frame does not encode as {plan.image_format}")
    msg = fg.CompressedImage(timestamp=fg_time(frame.stamp_ns), frame_id=plan.key, data=buf.tobytes(),
                             format=plan.image_format).encode()
    return frame.stamp_ns, frame.seq, [msg]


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


def json_stamp_seq(plan: Plan, payload) -> tuple[int, int, object | None]:
    """(stamp_ns, seq, decoded message or None) of a JSON payload; (0, 0, None) when it does not decode."""
    if plan.msg_cls is not None:
        try:
            m = msgspec.json.decode(payload, type=plan.msg_cls)
        except (msgspec.DecodeError, msgspec.ValidationError):  # recorded as it was on the wire all the same
            return 0, 0, None
        return int(m.stamp_ns), int(m.seq), m
    return 0, 0, None


__all__ = ["Plan", "plan_for", "frame_message_parts", "json_stamp_seq", "frame_from_raw_image", "REGISTRY",
           "FRAME_ENCODING", "DERIVED_SUFFIX", "is_frame", "raw_image_parts", "namespace_of", "depth_preview",
           "DEPTH_FORMATS"]
