"""What a recorded key becomes in the MCAP file: its channel, schema and message bytes.

- Small messages (Zenoh encoding `application/json;<TypeName>`) are stored as the JSON bytes that
  were on the wire, on a channel named after the key, with the type's JSON Schema. Replay publishes
  those same bytes.
- Frames (rowpilot.messages.camera: FRAME_HEADER + pixels) are stored as foxglove.RawImage
  (protobuf), lossless, so Foxglove shows them and replay rebuilds the identical frame
  (stamp = publish_time, seq = the MCAP sequence). The RawImage bytes are packed around the
  pixel buffer, without copying it (recorder/images.py); tests check them against foxglove-sdk's
  own encoder.
  `image_format="jpeg"` (colour) or `"png"` (colour or 16-bit depth) stores foxglove.CompressedImage
  instead: far smaller, but JPEG is lossy, so a replay of it is not bit-exact. 16-bit depth under
  "jpeg" (or `depth_format="zdepth"`) is stored lossless as CompressedImage format "zdepth" (zstd
  over row differences, `depthcodec.py`), or on a 1 % ln-depth grid as "zdepth-lossy"; Foxglove
  cannot draw those, so a derived `<key>/preview` channel carries a colour-mapped JPEG of the depth
  at a lower rate (`images.depth_preview`).
- Where a Foxglove well-known schema fits a small message, derived channels `<key><suffix>` carry
  it, as rowpilot.messages.foxglove.VIEWS converts it (the live view uses the same conversions):
  CameraInfo as `/foxglove` CameraCalibration and `/transform`, a GNSS fix as `/foxglove`
  LocationFix, rows, bolls, edge and headland as `/annotations` and `/scene`, State as `/transform`.
  Replay skips derived channels (metadata `rowpilot.derived_from`).
- Anything else is stored as it came, encoding `application/octet-stream`, without a schema.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import foxglove.messages as fg
import msgspec
import numpy as np

from rowpilot.errors import DecodeError
from rowpilot.frames import FRAME_ENCODING  # the Zenoh encoding replay puts on frames (re-exported)
from rowpilot.messages import REGISTRY, json_schema, type_from_encoding
from rowpilot.messages.camera import FRAME_HEADER, FRAME_MAGIC, unpack_frame
from rowpilot.messages.foxglove import DERIVED_SUFFIX, VIEWS, fg_time, schema_of
from rowpilot.recorder import depthcodec
from rowpilot.recorder.images import raw_image_parts

RAW_IMAGE_SCHEMA = schema_of(fg.RawImage)
COMPRESSED_IMAGE_SCHEMA = schema_of(fg.CompressedImage)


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


def json_stamp_seq(plan: Plan, payload) -> tuple[int, int, object | None]:
    """(stamp_ns, seq, decoded message or None) of a JSON payload; (0, 0, None) when it does not decode."""
    if plan.msg_cls is not None:
        try:
            m = msgspec.json.decode(payload, type=plan.msg_cls)
        except (msgspec.DecodeError, msgspec.ValidationError):  # recorded as it was on the wire all the same
            return 0, 0, None
        return int(m.stamp_ns), int(m.seq), m
    return 0, 0, None


__all__ = ["Plan", "plan_for", "frame_message_parts", "json_stamp_seq", "REGISTRY", "FRAME_ENCODING", "DERIVED_SUFFIX",
           "is_frame", "namespace_of", "DEPTH_FORMATS"]
