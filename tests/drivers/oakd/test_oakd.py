"""The oakd driver without hardware: real depthai host-side types, and the no-device path."""
import datetime

import cv2
import depthai as dai
import numpy as np
import pytest

from rowpilot.drivers.oakd.convert import StampMapper, camera_info_from_calibration, image_from_imgframe
from rowpilot.errors import DecodeError
from rowpilot.testing import launch_graph

S = dai.CameraBoardSocket


def imgframe(data: np.ndarray, kind, width, height, stride=None) -> dai.ImgFrame:
    f = dai.ImgFrame()
    f.setData(data.reshape(-1).view(np.uint8))
    f.setType(kind)
    f.setWidth(width)
    f.setHeight(height)
    if stride is not None:
        f.setStride(stride)
    return f


def test_bgr_interleaved_planar_and_nv12_all_become_bgr8():
    rng = np.random.default_rng(1)
    bgr = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    enc, out = image_from_imgframe(imgframe(bgr, dai.ImgFrame.Type.BGR888i, 64, 48))
    assert enc == "bgr8" and np.array_equal(out, bgr)
    planar = np.ascontiguousarray(bgr.transpose(2, 0, 1))
    enc, out = image_from_imgframe(imgframe(planar, dai.ImgFrame.Type.BGR888p, 64, 48))
    assert enc == "bgr8" and np.array_equal(out, bgr)
    flat = np.full((48, 64, 3), (40, 160, 90), np.uint8)  # NV12 is lossy: use a flat colour
    nv12 = cv2.cvtColor(flat, cv2.COLOR_BGR2YUV_I420)  # I420 -> NV12: interleave the U and V planes
    y, u, v = nv12[:48], nv12[48:60].reshape(-1), nv12[60:].reshape(-1)
    nv12 = np.concatenate([y.reshape(-1), np.stack([u, v], 1).reshape(-1)])
    enc, out = image_from_imgframe(imgframe(nv12, dai.ImgFrame.Type.NV12, 64, 48))
    assert enc == "bgr8" and np.abs(out.astype(int) - flat).max() <= 3


def test_raw16_depth_with_padded_stride_becomes_16uc1_mm():
    depth = np.arange(48 * 64, dtype=np.uint16).reshape(48, 64) + 500
    padded = np.zeros((48, 72), np.uint16)
    padded[:, :64] = depth
    enc, out = image_from_imgframe(imgframe(padded, dai.ImgFrame.Type.RAW16, 64, 48, stride=72 * 2))
    assert enc == "16UC1" and out.dtype == np.uint16 and np.array_equal(out, depth)


def test_short_or_unsupported_frames_raise_decode_error():
    with pytest.raises(DecodeError, match="RAW16 64x48 stride 128 needs 6144 bytes, has 100"):
        image_from_imgframe(imgframe(np.zeros(50, np.uint16), dai.ImgFrame.Type.RAW16, 64, 48))
    with pytest.raises(DecodeError, match="unsupported ImgFrame type RAW10"):
        image_from_imgframe(imgframe(np.zeros(100, np.uint8), dai.ImgFrame.Type.RAW10, 8, 8))


def test_calibration_from_a_device_json_scales_to_the_published_size(tmp_path):
    calib = dai.CalibrationHandler()
    K = [[1030.0, 0, 640.0], [0, 1030.0, 360.0], [0, 0, 1]]
    calib.setCameraIntrinsics(S.CAM_A, K, 1280, 720)
    calib.setDistortionCoefficients(S.CAM_A, [0.11, -0.05, 0.001, 0.002, 0.01] + [0.0] * 9)
    for cam in (S.CAM_B, S.CAM_C):
        calib.setCameraIntrinsics(cam, K, 1280, 720)
    eye = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
    calib.setCameraExtrinsics(S.CAM_B, S.CAM_C, eye, [-7.5, 0, 0], [-7.5, 0, 0])  # OAK-D: 7.5 cm baseline
    calib.setCameraExtrinsics(S.CAM_C, S.CAM_A, eye, [3.75, 0, 0], [3.75, 0, 0])
    path = tmp_path / "calib.json"
    calib.eepromToJsonFile(str(path))
    loaded = dai.CalibrationHandler(str(path))  # as read back from a device's EEPROM dump
    T = np.eye(4)
    info = camera_info_from_calibration(loaded, 640, 360, T, stamp_ns=5)
    assert (info.fx, info.fy, info.cx, info.cy) == pytest.approx((515.0, 515.0, 320.0, 180.0))
    assert info.D == pytest.approx([0.11, -0.05, 0.001, 0.002, 0.01], abs=1e-6)
    assert info.distortion_model == "plumb_bob"
    assert info.baseline_m == pytest.approx(0.075)
    assert (info.width, info.height, info.stamp_ns) == (640, 360, 5)


def test_device_time_maps_to_graph_time_keeping_the_device_spacing():
    mapper = StampMapper(graph_now_ns=1_700_000_000_000_000_000, steady_now=datetime.timedelta(seconds=100))
    f = dai.ImgFrame()
    f.setTimestamp(datetime.timedelta(seconds=100, microseconds=33_333))
    assert mapper(f) == 1_700_000_000_000_000_000 + 33_333_000


def test_no_device_stops_with_a_message_saying_what_is_missing(tmp_path):
    graph = """\
nodes:
  - name: camera
    run: rowpilot.drivers.oakd
    outputs: {rgb: camera/rgb, depth: camera/depth, info: camera/info}
    restart: never
"""
    with launch_graph(graph, tmp_path) as g:
        out = g.wait_output("camera: process", timeout_s=60)
        assert "DeviceError: no OAK-D camera found" in out and "rowpilot devices" in out
        assert "Traceback" not in out
