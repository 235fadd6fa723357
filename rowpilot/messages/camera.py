"""Camera messages: frames (header + pixel buffer) and the calibration.

Frames do not go through JSON. On the wire (Zenoh) a frame is FRAME_HEADER followed by the pixel
bytes; on one host they travel through shared memory (rowpilot.frames) and reach each subscriber as
a numpy view, without a copy per subscriber.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Annotated

import msgspec
import numpy as np

from rowpilot.errors import DecodeError, ShapeError
from rowpilot.messages import Message, Positive, PositiveInt, declare_keys, register

# encoding -> (dtype, channels). Names follow ROS/Foxglove image encodings.
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "bgr8": (np.dtype(np.uint8), 3),
    "rgb8": (np.dtype(np.uint8), 3),
    "mono8": (np.dtype(np.uint8), 1),
    "mono16": (np.dtype(np.uint16), 1),
    "16UC1": (np.dtype(np.uint16), 1),  # depth in millimetres, 0 = no return
}

# magic, version, stamp_ns, seq, encoding (16 bytes, NUL padded), width, height, step
FRAME_HEADER = struct.Struct("<4sHqQ16sIII")
FRAME_MAGIC = b"RPFR"
FRAME_VERSION = 1


# a second, forward-looking camera (front/*) is the headland node's
declare_keys("Frame", "camera/rgb", "camera/depth", "camera/left", "camera/right", "front/rgb", "front/depth")


@dataclass(frozen=True)
class Frame:
    """One image. `data` is (H, W, C) or (H, W) with the dtype of `encoding`.

    When the frame came through shared memory, `data` is a view into the shared buffer, valid while
    this Frame object is alive: keep the Frame (or `copy()` it), not just the array.
    """

    stamp_ns: int
    seq: int
    encoding: str
    data: np.ndarray
    _keepalive: object = field(default=None, repr=False, compare=False)

    @property
    def height(self) -> int:
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        return int(self.data.shape[1])

    @property
    def step(self) -> int:
        return int(self.data.strides[0])

    def copy(self) -> "Frame":
        return Frame(self.stamp_ns, self.seq, self.encoding, self.data.copy())


def frame_shape(encoding: str, width: int, height: int) -> tuple[tuple[int, ...], np.dtype]:
    if encoding not in ENCODINGS:
        raise ShapeError(f"unknown frame encoding {encoding!r}; expected one of {sorted(ENCODINGS)}")
    dtype, channels = ENCODINGS[encoding]
    shape = (height, width, channels) if channels > 1 else (height, width)
    return shape, dtype


def check_frame_array(encoding: str, data: np.ndarray) -> None:
    shape, dtype = frame_shape(encoding, data.shape[1] if data.ndim >= 2 else 0, data.shape[0])
    if data.shape != shape or data.dtype != dtype:
        raise ShapeError(f"{encoding} frame must be {shape} {dtype}, found {data.shape} {data.dtype}")


def pack_frame_header(stamp_ns: int, seq: int, encoding: str, width: int, height: int, step: int) -> bytes:
    return FRAME_HEADER.pack(FRAME_MAGIC, FRAME_VERSION, stamp_ns, seq, encoding.encode(), width, height, step)


def unpack_frame(buf: bytes | memoryview, key: str = "?", keepalive: object = None) -> Frame:
    """Header + pixels -> Frame (a view into `buf`, no copy). Raises DecodeError on a bad buffer."""
    mv = memoryview(buf)
    if len(mv) < FRAME_HEADER.size:
        raise DecodeError(key, None, f"frame of {len(mv)} bytes is shorter than its {FRAME_HEADER.size}-byte header")
    magic, version, stamp_ns, seq, enc, width, height, step = FRAME_HEADER.unpack_from(mv)
    if magic != FRAME_MAGIC or version != FRAME_VERSION:
        raise DecodeError(key, None, f"not a rowpilot frame (magic {magic!r}, version {version})")
    encoding = enc.rstrip(b"\0").decode(errors="replace")
    try:
        shape, dtype = frame_shape(encoding, width, height)
    except ShapeError as e:
        raise DecodeError(key, seq, str(e)) from None
    row_bytes = width * dtype.itemsize * (shape[2] if len(shape) == 3 else 1)
    need = FRAME_HEADER.size + step * height
    if step < row_bytes or len(mv) < need:
        raise DecodeError(key, seq, f"{encoding} {width}x{height} step {step} needs {need} bytes, found {len(mv)}")
    flat = np.frombuffer(mv, dtype=np.uint8, count=step * height, offset=FRAME_HEADER.size)
    rows = flat.reshape(height, step)[:, :row_bytes]
    data = rows.view(dtype).reshape(shape)
    return Frame(stamp_ns, seq, encoding, data, keepalive if keepalive is not None else buf)


def pack_frame(frame: Frame) -> bytes:
    data = np.ascontiguousarray(frame.data)
    return pack_frame_header(frame.stamp_ns, frame.seq, frame.encoding, data.shape[1], data.shape[0],
                             data.strides[0]) + data.tobytes()


@register(keys=("camera/info", "front/info"))
class CameraInfo(Message, frozen=True):
    """Calibration of one camera, on `camera/info` (Foxglove CameraCalibration carries the same).

    Intrinsics in pixels for the image of `width` x `height`; distortion as OpenCV's
    (k1, k2, p1, p2, k3[, ...]) for model "plumb_bob" / "rational_polynomial".
    T_vehicle_camera: 4x4 row-major, maps camera optical-frame points (x right, y down, z forward)
    into the vehicle frame (x forward, y left, z up, origin on the ground under the rear axle).
    """

    width: PositiveInt
    height: PositiveInt
    fx: Positive
    fy: Positive
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    D: list[float] = msgspec.field(default_factory=lambda: [0.0] * 5)
    T_vehicle_camera: Annotated[list[float], msgspec.Meta(min_length=16, max_length=16)] = msgspec.field(default_factory=lambda: [float(x) for x in np.eye(4).ravel()])
    baseline_m: Positive | None = None  # stereo baseline, where the camera is a stereo pair
    frame_id: str = "camera"

    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1]], dtype=np.float64)

    def dist(self) -> np.ndarray:
        return np.asarray(self.D, dtype=np.float64)

    def T(self) -> np.ndarray:
        return np.asarray(self.T_vehicle_camera, dtype=np.float64).reshape(4, 4)
