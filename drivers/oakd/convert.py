"""depthai host-side types -> rowpilot messages. No device needed: tests build real dai.ImgFrame and
dai.CalibrationHandler objects on the host.

Time: depthai stamps every frame with the device's clock already mapped to the host's steady clock
(`ImgFrame.getTimestamp()`, a timedelta on `dai.Clock.now()`'s time base). `StampMapper` turns that
into the graph's time (ns since the Unix epoch, from the runtime clock) with one offset measured at
start-up, so frames keep the device's spacing, not the host's arrival jitter.
"""
from __future__ import annotations

import datetime

import depthai as dai
import numpy as np

from rowpilot.errors import DecodeError
from rowpilot.messages.camera import CameraInfo

_T = dai.ImgFrame.Type


def image_from_imgframe(img: dai.ImgFrame) -> tuple[str, np.ndarray]:
    """(encoding, array) of a colour, mono or depth ImgFrame; the array owns its memory.

    BGR888i/RGB888i -> bgr8 (H, W, 3); BGR888p/RGB888p (planar) and NV12 -> bgr8;
    GRAY8/RAW8 -> mono8; RAW16 (StereoDepth's depth, mm) -> 16UC1 (H, W) uint16.
    """
    t, w, h = img.getType(), img.getWidth(), img.getHeight()
    if t in (_T.BGR888i, _T.RGB888i, _T.BGR888p, _T.RGB888p, _T.NV12):
        bgr = img.getCvFrame()  # depthai converts planar / NV12 / RGB to interleaved BGR
        if bgr.shape != (h, w, 3):
            raise DecodeError("oakd", img.getSequenceNum(), f"{t.name} frame of {w}x{h} converted to {bgr.shape}")
        return "bgr8", np.ascontiguousarray(bgr)
    if t in (_T.GRAY8, _T.RAW8):
        return "mono8", np.ascontiguousarray(img.getFrame().reshape(h, w))
    if t == _T.RAW16:
        data = np.asarray(img.getData())
        stride = img.getStride() or 2 * w
        if data.size < stride * h:
            raise DecodeError("oakd", img.getSequenceNum(), f"RAW16 {w}x{h} stride {stride} needs {stride * h} bytes, has {data.size}")
        rows = data[: stride * h].reshape(h, stride)[:, : 2 * w]
        return "16UC1", np.ascontiguousarray(rows).view(np.uint16).reshape(h, w)
    raise DecodeError("oakd", img.getSequenceNum(), f"unsupported ImgFrame type {t.name}; expected BGR888i/p, "
                      "RGB888i/p, NV12, GRAY8, RAW8 or RAW16")


class StampMapper:
    """Device timestamps (host steady time base) -> graph time in ns since the epoch."""

    def __init__(self, graph_now_ns: int, steady_now: datetime.timedelta | None = None):
        steady = dai.Clock.now() if steady_now is None else steady_now
        self.offset_ns = graph_now_ns - _td_ns(steady)

    def __call__(self, img: dai.ImgFrame) -> int:
        return _td_ns(img.getTimestamp()) + self.offset_ns


def _td_ns(td: datetime.timedelta) -> int:
    return (td.days * 86400 + td.seconds) * 1_000_000_000 + td.microseconds * 1000


def camera_info_from_calibration(calib: dai.CalibrationHandler, width: int, height: int,
                                 T_vehicle_camera: np.ndarray, socket=dai.CameraBoardSocket.CAM_A,
                                 stereo=(dai.CameraBoardSocket.CAM_B, dai.CameraBoardSocket.CAM_C),
                                 stamp_ns: int = 0, frame_id: str = "oakd") -> CameraInfo:
    """The calibration the device carries, scaled to the published image size, as a CameraInfo.

    Depth is aligned to `socket` on the device, so these intrinsics serve colour and depth alike.
    baseline_m is the stereo pair's (depthai reports centimetres).
    """
    K = np.asarray(calib.getCameraIntrinsics(socket, width, height), dtype=np.float64)
    D = [float(x) for x in calib.getDistortionCoefficients(socket)]
    # OpenCV's rational model has 8+ terms; plumb_bob is the first five
    model = "rational_polynomial" if any(abs(x) > 0 for x in D[5:8]) else "plumb_bob"
    D = D[:8] if model == "rational_polynomial" else D[:5]
    try:
        baseline_m = float(calib.getBaselineDistance(stereo[1], stereo[0], True)) / 100.0
    except RuntimeError:
        baseline_m = None
    return CameraInfo(stamp_ns=stamp_ns, width=width, height=height, fx=float(K[0, 0]), fy=float(K[1, 1]),
                      cx=float(K[0, 2]), cy=float(K[1, 2]), distortion_model=model, D=D,
                      T_vehicle_camera=[float(x) for x in np.asarray(T_vehicle_camera, dtype=np.float64).ravel()],
                      baseline_m=baseline_m, frame_id=frame_id)
