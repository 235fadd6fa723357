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
- Where a Foxglove well-known schema fits a small message, derived channels carry it:
  CameraInfo as `<key>/foxglove` foxglove.CameraCalibration, a GNSS fix as `<key>/foxglove`
  foxglove.LocationFix, rows, bolls, edge and headland as `<key>/annotations`
  foxglove.ImageAnnotations (on the camera image; edge and headland are projected through the
  latest CameraInfo) and `<key>/scene` foxglove.SceneUpdate (3-D, frame `vehicle`); CameraInfo as
  `<key>/transform` foxglove.FrameTransform vehicle -> camera, State as `<key>/transform`
  field -> vehicle, so the 3-D panel places the camera, the image and the scenes together.
  Replay skips derived channels (metadata `rowpilot.derived_from`).
- Anything else is stored as it came, encoding `application/octet-stream`, without a schema.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from typing import Callable

import foxglove.messages as fg
import msgspec
import numpy as np

from rowpilot.errors import DecodeError, RecordingError
from rowpilot.messages import REGISTRY, json_schema, type_from_encoding
from rowpilot.messages.camera import FRAME_HEADER, FRAME_MAGIC, Frame, pack_frame_header, unpack_frame
from rowpilot.recorder import depthcodec

FRAME_ENCODING = "application/x-rowpilot-frame"  # the Zenoh encoding replay puts on frames
DERIVED_SUFFIX = "/foxglove"


def _schema(cls) -> tuple[str, str, bytes]:
    s = cls.get_schema()
    return s.name, s.encoding, bytes(s.data)


RAW_IMAGE_SCHEMA = _schema(fg.RawImage)
COMPRESSED_IMAGE_SCHEMA = _schema(fg.CompressedImage)
CAMERA_CALIBRATION_SCHEMA = _schema(fg.CameraCalibration)
LOCATION_FIX_SCHEMA = _schema(fg.LocationFix)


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


def _fg_time(stamp_ns: int):
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return fg.Timestamp(sec=sec, nsec=nsec)


# -- derived Foxglove channels ---------------------------------------------------------------------
def camera_calibration(msg, camera=None) -> bytes:
    K = [msg.fx, 0.0, msg.cx, 0.0, msg.fy, msg.cy, 0.0, 0.0, 1.0]
    P = [msg.fx, 0.0, msg.cx, 0.0, 0.0, msg.fy, msg.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    R = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    return fg.CameraCalibration(timestamp=_fg_time(msg.stamp_ns), frame_id=msg.frame_id, width=msg.width,
                                height=msg.height, distortion_model=msg.distortion_model, D=list(msg.D),
                                K=K, R=R, P=P).encode()


def _first(msg, *names, default=None):
    for n in names:
        v = getattr(msg, n, None)
        if v is not None:
            return v
    return default


def location_fix(msg, camera=None) -> bytes | None:
    """A GNSS fix (rowpilot.messages.gnss.Fix) as foxglove.LocationFix; None when it has no position.

    Covariance is diagonal in East-North-Up from the GST sigmas (lon_sigma_m east, lat_sigma_m
    north, alt_sigma_m up) where the receiver gave them, else "unknown".
    """
    lat = _first(msg, "lat_deg", "latitude_deg")
    lon = _first(msg, "lon_deg", "longitude_deg")
    if lat is None or lon is None:
        return None
    alt = _first(msg, "alt_m", "altitude_m", default=0.0)
    cov = [0.0] * 9
    ctype = fg.LocationFixPositionCovarianceType.Unknown
    se, sn, su = _first(msg, "lon_sigma_m"), _first(msg, "lat_sigma_m"), _first(msg, "alt_sigma_m")
    if se is not None and sn is not None:
        cov[0], cov[4] = float(se) ** 2, float(sn) ** 2
        cov[8] = float(su) ** 2 if su is not None else 0.0
        ctype = fg.LocationFixPositionCovarianceType.DiagonalKnown
    return fg.LocationFix(timestamp=_fg_time(msg.stamp_ns), frame_id="gnss", latitude=float(lat),
                          longitude=float(lon), altitude=float(alt), position_covariance=cov,
                          position_covariance_type=ctype).encode()


IMAGE_ANNOTATIONS_SCHEMA = _schema(fg.ImageAnnotations)
SCENE_UPDATE_SCHEMA = _schema(fg.SceneUpdate)
_ROW_COLOUR = fg.Color(r=0.1, g=0.9, b=0.2, a=1.0)
_BOLL_COLOUR = fg.Color(r=1.0, g=0.95, b=0.3, a=1.0)
_IDENTITY = fg.Pose(position=fg.Vector3(x=0.0, y=0.0, z=0.0), orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
ROW_DRAW_LENGTH_M = 10.0  # how far ahead a row line is drawn in 3-D


def rows_image_annotations(msg, camera=None) -> bytes | None:
    """RowsMsg -> foxglove.ImageAnnotations: each row's polyline_px on the camera image."""
    t = _fg_time(msg.stamp_ns)
    points = [fg.PointsAnnotation(timestamp=t, type=fg.PointsAnnotationType.LineStrip, thickness=3.0,
                                  outline_color=_ROW_COLOUR,
                                  points=[fg.Point2(x=float(u), y=float(v)) for u, v in r.polyline_px])
              for r in msg.rows if len(r.polyline_px) >= 2]
    return fg.ImageAnnotations(points=points).encode() if points else None


def rows_scene(msg, camera=None) -> bytes | None:
    """RowsMsg -> foxglove.SceneUpdate: each row as a ground line y = offset + tan(heading)·x in the
    vehicle frame, from x = 0 to ROW_DRAW_LENGTH_M."""
    import math

    lines = []
    for r in msg.rows:
        k = math.tan(r.heading_rad)
        pts = [fg.Point3(x=x, y=r.offset_m + k * x, z=0.0) for x in (0.0, ROW_DRAW_LENGTH_M)]
        lines.append(fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=_IDENTITY, thickness=0.05,
                                      scale_invariant=False, points=pts, color=_ROW_COLOUR))
    entity = fg.SceneEntity(timestamp=_fg_time(msg.stamp_ns), frame_id="vehicle", id="rows", lines=lines,
                            frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


def bolls_image_annotations(msg, camera=None) -> bytes | None:
    """BollsMsg -> foxglove.ImageAnnotations: a circle on each boll seen in this frame."""
    t = _fg_time(msg.stamp_ns)
    circles = [fg.CircleAnnotation(timestamp=t, position=fg.Point2(x=float(b.u_px), y=float(b.v_px)), diameter=16.0,
                                   thickness=2.0, outline_color=_BOLL_COLOUR, fill_color=fg.Color(r=0, g=0, b=0, a=0))
               for b in msg.bolls if b.observed]
    return fg.ImageAnnotations(circles=circles).encode() if circles else None


def bolls_scene(msg, camera=None) -> bytes | None:
    """BollsMsg -> foxglove.SceneUpdate: a 4 cm sphere at each boll with a 3-D position (vehicle frame)."""
    spheres = [fg.SpherePrimitive(pose=fg.Pose(position=fg.Vector3(x=b.x_m, y=b.y_m, z=b.z_m),
                                               orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                                  size=fg.Vector3(x=0.04, y=0.04, z=0.04), color=_BOLL_COLOUR)
               for b in msg.bolls if b.x_m is not None and b.y_m is not None and b.z_m is not None]
    entity = fg.SceneEntity(timestamp=_fg_time(msg.stamp_ns), frame_id="vehicle", id="bolls", spheres=spheres,
                            frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


# -- edge, headland --------------------------------------------------------------------------------
FRAME_TRANSFORM_SCHEMA = _schema(fg.FrameTransform)
_EDGE_COLOUR = fg.Color(r=0.0, g=0.8, b=1.0, a=1.0)
_INLIER_COLOUR = fg.Color(r=0.2, g=1.0, b=0.2, a=1.0)
_OUTLIER_COLOUR = fg.Color(r=1.0, g=0.2, b=0.2, a=1.0)
_HEADLAND_COLOUR = fg.Color(r=1.0, g=0.5, b=0.0, a=1.0)
_PATH_COLOUR = fg.Color(r=1.0, g=0.25, b=0.25, a=1.0)
_TEXT_BG = fg.Color(r=0.0, g=0.0, b=0.0, a=0.6)
_WHITE = fg.Color(r=1.0, g=1.0, b=1.0, a=1.0)
_CLEAR = fg.Color(r=0.0, g=0.0, b=0.0, a=0.0)
HEADLAND_DRAW_HALF_M = 3.0  # the headland line is drawn this far either side of its measured point
LINE_SAMPLES = 61  # a ground line is projected into the image as this many points (curves under distortion)


def _pts2(uv) -> list:
    return [fg.Point2(x=float(u), y=float(v)) for u, v in uv]


def _image_runs(camera, p_vehicle):
    """Runs of consecutive in-view pixels of vehicle-frame points (a line leaving the image and
    coming back is two runs, never a segment across the outside, where distortion folds)."""
    from rowpilot.geometry import project_vehicle_points  # cv2: only where there is something to draw

    uv, ok = project_vehicle_points(camera, np.asarray(p_vehicle, dtype=np.float64))
    runs, run = [], []
    for p, good in zip(uv, ok):
        if good:
            run.append(p)
        elif run:
            runs.append(run)
            run = []
    if run:
        runs.append(run)
    return [r for r in runs if len(r) >= 2]


def _ground_line(offset_m: float, heading_rad: float, x0: float, x1: float, n: int = LINE_SAMPLES) -> np.ndarray:
    """(n, 3) points of y = offset + tan(heading)·x, z = 0, for x from x0 to x1 (vehicle frame)."""
    x = np.linspace(x0, x1, n)
    return np.column_stack([x, offset_m + np.tan(heading_rad) * x, np.zeros(n)])


def _label(stamp, text: str):
    return fg.TextAnnotation(timestamp=stamp, position=fg.Point2(x=8.0, y=20.0), text=text, font_size=16.0,
                             text_color=_WHITE, background_color=_TEXT_BG)


def _line_strip(stamp, uv, colour, thickness=3.0, kind=None):
    return fg.PointsAnnotation(timestamp=stamp, type=kind or fg.PointsAnnotationType.LineStrip, thickness=thickness,
                               outline_color=colour, points=_pts2(uv))


def edge_image_annotations(msg, camera=None) -> bytes | None:
    """EdgeMsg -> foxglove.ImageAnnotations, projected through the latest CameraInfo (with its
    distortion): the edge line on the ground from 0 to ROW_DRAW_LENGTH_M ahead (cyan), the scan-line
    candidates (points: green inliers, red outliers) and a label. None without a CameraInfo."""
    if camera is None:
        return None
    t = _fg_time(msg.stamp_ns)
    points = []
    if msg.lateral_offset_m is not None and msg.heading_rad is not None:
        for run in _image_runs(camera, _ground_line(msg.lateral_offset_m, msg.heading_rad, 0.0, ROW_DRAW_LENGTH_M)):
            points.append(_line_strip(t, run, _EDGE_COLOUR))
    n = min(len(msg.candidates_x_m), len(msg.candidates_y_m))
    if n:
        from rowpilot.geometry import project_vehicle_points

        inlier = list(msg.candidates_inlier[:n]) + [False] * (n - len(msg.candidates_inlier[:n]))
        uv, ok = project_vehicle_points(camera, np.column_stack([msg.candidates_x_m[:n], msg.candidates_y_m[:n]]))
        for want, colour in ((True, _INLIER_COLOUR), (False, _OUTLIER_COLOUR)):
            sel = [p for p, good, inl in zip(uv, ok, inlier) if good and inl == want]
            if sel:
                points.append(_line_strip(t, sel, colour, 4.0, fg.PointsAnnotationType.Points))
    text = f"edge {msg.state} {msg.quality} {msg.confidence:.2f}" + (f" ({msg.reason})" if msg.reason else "")
    return fg.ImageAnnotations(points=points, texts=[_label(t, text)]).encode()


def _ground_primitive(pts: np.ndarray, colour, thickness=0.05):
    return fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=_IDENTITY, thickness=thickness,
                            scale_invariant=False, points=[fg.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in pts],
                            color=colour)


def _sphere(x, y, z, size, colour):
    return fg.SpherePrimitive(pose=fg.Pose(position=fg.Vector3(x=float(x), y=float(y), z=float(z)),
                                           orientation=fg.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                              size=fg.Vector3(x=size, y=size, z=size), color=colour)


def edge_scene(msg, camera=None) -> bytes | None:
    """EdgeMsg -> foxglove.SceneUpdate (frame `vehicle`): the edge line on the ground from x = 0 to
    ROW_DRAW_LENGTH_M, and a 3 cm sphere on the ground at each candidate (green inlier, red outlier)."""
    lines = []
    if msg.lateral_offset_m is not None and msg.heading_rad is not None:
        lines.append(_ground_primitive(_ground_line(msg.lateral_offset_m, msg.heading_rad, 0.0, ROW_DRAW_LENGTH_M, 2),
                                       _EDGE_COLOUR))
    n = min(len(msg.candidates_x_m), len(msg.candidates_y_m))
    inlier = list(msg.candidates_inlier[:n]) + [False] * (n - len(msg.candidates_inlier[:n]))
    spheres = [_sphere(x, y, 0.0, 0.03, _INLIER_COLOUR if inl else _OUTLIER_COLOUR)
               for x, y, inl in zip(msg.candidates_x_m[:n], msg.candidates_y_m[:n], inlier)]
    entity = fg.SceneEntity(timestamp=_fg_time(msg.stamp_ns), frame_id="vehicle", id="edge", lines=lines,
                            spheres=spheres, frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


def headland_line(msg) -> np.ndarray | None:
    """(2, 3): the headland line on the ground, through the measured headland point, across the rows
    (perpendicular to row_heading_rad, 0 when unknown), HEADLAND_DRAW_HALF_M either side."""
    if msg.x_m is None or msg.y_m is None:
        return None
    h = msg.row_heading_rad or 0.0
    d = np.array([-np.sin(h), np.cos(h), 0.0]) * HEADLAND_DRAW_HALF_M
    c = np.array([msg.x_m, msg.y_m, 0.0])
    return np.stack([c - d, c + d])


def headland_image_annotations(msg, camera=None) -> bytes | None:
    """HeadlandMsg -> foxglove.ImageAnnotations: the turn path as the node projected it (path_u_px,
    path_v_px, red), the headland region (bbox_px, orange box), and with a CameraInfo the headland
    line on the ground and a circle on the measured point; a label with the distance."""
    t = _fg_time(msg.stamp_ns)
    points, circles = [], []
    n = min(len(msg.path_u_px), len(msg.path_v_px))
    if n >= 2:
        points.append(_line_strip(t, zip(msg.path_u_px[:n], msg.path_v_px[:n]), _PATH_COLOUR))
    if len(msg.bbox_px) == 4:
        u0, v0, u1, v1 = msg.bbox_px
        points.append(_line_strip(t, [(u0, v0), (u1, v0), (u1, v1), (u0, v1)], _HEADLAND_COLOUR, 2.0,
                                  fg.PointsAnnotationType.LineLoop))
    line = headland_line(msg)
    if camera is not None and line is not None:
        from rowpilot.geometry import project_vehicle_points

        a, b = line
        for run in _image_runs(camera, a + (b - a) * np.linspace(0.0, 1.0, LINE_SAMPLES)[:, None]):
            points.append(_line_strip(t, run, _HEADLAND_COLOUR))
        uv, ok = project_vehicle_points(camera, np.array([[msg.x_m, msg.y_m, msg.z_m or 0.0]]))
        if ok[0]:
            circles.append(fg.CircleAnnotation(timestamp=t, position=fg.Point2(x=float(uv[0, 0]), y=float(uv[0, 1])),
                                               diameter=14.0, thickness=2.0, outline_color=_HEADLAND_COLOUR,
                                               fill_color=_CLEAR))
    if msg.detected and msg.distance_m is not None:
        text = f"headland {msg.distance_m:.1f} m {msg.state}" + (f", turn {msg.turn} ({msg.pattern})" if msg.turn else "")
    else:
        text = f"headland: none {msg.state}" + (f" ({msg.reason})" if msg.reason else "")
    return fg.ImageAnnotations(points=points, circles=circles, texts=[_label(t, text)]).encode()


def headland_scene(msg, camera=None) -> bytes | None:
    """HeadlandMsg -> foxglove.SceneUpdate (frame `vehicle`): the headland line on the ground, a
    6 cm sphere on the measured point, and the turn path (path_x_m, path_y_m) on the ground."""
    lines, spheres = [], []
    line = headland_line(msg)
    if line is not None:
        lines.append(_ground_primitive(line, _HEADLAND_COLOUR))
        spheres.append(_sphere(msg.x_m, msg.y_m, msg.z_m or 0.0, 0.06, _HEADLAND_COLOUR))
    n = min(len(msg.path_x_m), len(msg.path_y_m))
    if n >= 2:
        lines.append(_ground_primitive(np.column_stack([msg.path_x_m[:n], msg.path_y_m[:n], np.zeros(n)]),
                                       _PATH_COLOUR))
    entity = fg.SceneEntity(timestamp=_fg_time(msg.stamp_ns), frame_id="vehicle", id="headland", lines=lines,
                            spheres=spheres, frame_locked=True)
    return fg.SceneUpdate(entities=[entity]).encode()


# -- transforms ------------------------------------------------------------------------------------
def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation matrix (Shepperd's method; w >= 0)."""
    R = np.asarray(R, dtype=np.float64)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = ((R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s)
    elif R[0, 0] >= R[1, 1] and R[0, 0] >= R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = (0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s)
    elif R[1, 1] >= R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = ((R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s)
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = ((R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s)
    q = np.asarray(q) / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def _frame_transform(stamp_ns: int, parent: str, child: str, R: np.ndarray, t) -> bytes:
    x, y, z, w = quaternion_xyzw(R)
    return fg.FrameTransform(timestamp=_fg_time(stamp_ns), parent_frame_id=parent, child_frame_id=child,
                             translation=fg.Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                             rotation=fg.Quaternion(x=x, y=y, z=z, w=w)).encode()


def camera_transform(msg, camera=None) -> bytes | None:
    """CameraInfo -> foxglove.FrameTransform `vehicle` -> the camera's frame_id (its optical frame,
    x right, y down, z forward, as Foxglove's CameraCalibration expects), from T_vehicle_camera."""
    T = np.asarray(msg.T_vehicle_camera, dtype=np.float64)
    if T.size != 16:
        raise ValueError(f"T_vehicle_camera has {T.size} values, not 16")
    T = T.reshape(4, 4)
    return _frame_transform(msg.stamp_ns, "vehicle", msg.frame_id or "camera", T[:3, :3], T[:3, 3])


FIELD_FRAME = "field"  # the fuser's local tangent plane (ENU at the datum)


def state_transform(msg, camera=None) -> bytes | None:
    """State -> foxglove.FrameTransform `field` (ENU at the datum, metres) -> `vehicle`: the fused
    position on the ground (z = 0) and yaw about z."""
    c, s = np.cos(msg.yaw_rad), np.sin(msg.yaw_rad)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return _frame_transform(msg.stamp_ns, FIELD_FRAME, "vehicle", R, (msg.x_east_m, msg.y_north_m, 0.0))


# type name -> derived channels: (topic suffix, schema, converter(message, camera) -> Foxglove bytes,
# or None when a message has nothing to draw). `camera` is the latest CameraInfo recorded in the
# message's namespace (any namespace's when there is none there), or None before the first.
DERIVED: dict[str, list[tuple[str, tuple[str, str, bytes], Callable]]] = {
    "CameraInfo": [(DERIVED_SUFFIX, CAMERA_CALIBRATION_SCHEMA, camera_calibration),
                   ("/transform", FRAME_TRANSFORM_SCHEMA, camera_transform)],
    "Fix": [(DERIVED_SUFFIX, LOCATION_FIX_SCHEMA, location_fix)],
    "RowsMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, rows_image_annotations),
                ("/scene", SCENE_UPDATE_SCHEMA, rows_scene)],
    "BollsMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, bolls_image_annotations),
                 ("/scene", SCENE_UPDATE_SCHEMA, bolls_scene)],
    "EdgeMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, edge_image_annotations),
                ("/scene", SCENE_UPDATE_SCHEMA, edge_scene)],
    "HeadlandMsg": [("/annotations", IMAGE_ANNOTATIONS_SCHEMA, headland_image_annotations),
                    ("/scene", SCENE_UPDATE_SCHEMA, headland_scene)],
    "State": [("/transform", FRAME_TRANSFORM_SCHEMA, state_transform)],
}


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
                        type_name=cls.__name__, derived=DERIVED.get(cls.__name__, []), msg_cls=cls,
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
        msg = fg.CompressedImage(timestamp=_fg_time(frame.stamp_ns), frame_id=plan.key, data=data,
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
    msg = fg.CompressedImage(timestamp=_fg_time(frame.stamp_ns), frame_id=plan.key, data=buf.tobytes(),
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
    return fg.CompressedImage(timestamp=_fg_time(frame.stamp_ns), frame_id=key, data=buf.tobytes(),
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
