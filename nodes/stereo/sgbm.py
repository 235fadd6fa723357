"""Host-side stereo depth: rectification from the calibration, OpenCV StereoSGBM, depth in mm.

Depth is aligned to the *rectified* left image; `Rectification.info` is the CameraInfo that goes
with it (the rectified intrinsics, no distortion, and T_vehicle_camera turned by the rectifying
rotation), so downstream nodes get a calibration that matches the depth they read.
Holes (no match, occlusion, beyond max_depth_m) are 0, as every depth image in rowpilot.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import msgspec
import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.messages.camera import CameraInfo
from rowpilot.nodes.stereo.params import StereoParams

_MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh": cv2.STEREO_SGBM_MODE_HH}


@dataclass(frozen=True)
class Rectification:
    map_left: tuple[np.ndarray, np.ndarray] | None  # cv2.remap maps, None when the pair is already rectified
    map_right: tuple[np.ndarray, np.ndarray] | None
    f_px: float  # rectified focal length
    baseline_m: float
    info: CameraInfo  # calibration of the rectified left image (and so of the depth)


def rectification(left: CameraInfo, right: CameraInfo | None, rectify: bool = True) -> Rectification:
    """From the left camera's info and the right's (or the left's baseline_m alone: an ideal pair).

    With both infos, the right camera's pose relative to the left comes from their T_vehicle_camera.
    """
    if right is None or not rectify:
        if not left.baseline_m:
            raise ShapeError("stereo needs the right camera's info or the left info's baseline_m; found neither")
        return Rectification(None, None, left.fx, float(left.baseline_m), left)
    size = (left.width, left.height)
    T_right_left = np.linalg.inv(right.T()) @ left.T()  # left optical frame -> right optical frame
    R, t = np.ascontiguousarray(T_right_left[:3, :3]), np.ascontiguousarray(T_right_left[:3, 3]).reshape(3, 1)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(left.K(), left.dist(), right.K(), right.dist(), size, R, t,
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    map_l = cv2.initUndistortRectifyMap(left.K(), left.dist(), R1, P1, size, cv2.CV_16SC2)
    map_r = cv2.initUndistortRectifyMap(right.K(), right.dist(), R2, P2, size, cv2.CV_16SC2)
    f = float(P1[0, 0])
    baseline = float(abs(P2[0, 3] / P2[0, 0]))
    T_vehicle_rect = left.T().copy()
    T_vehicle_rect[:3, :3] = left.T()[:3, :3] @ R1.T  # a rectified-frame point, turned back, then into the vehicle
    info = msgspec.structs.replace(left, fx=f, fy=float(P1[1, 1]), cx=float(P1[0, 2]), cy=float(P1[1, 2]),
                                   D=[0.0] * 5, distortion_model="plumb_bob", baseline_m=baseline,
                                   T_vehicle_camera=[float(x) for x in T_vehicle_rect.ravel()])
    return Rectification(map_l, map_r, f, baseline, info)


def matcher(p: StereoParams, channels: int = 1) -> cv2.StereoSGBM:
    bs = p.block_size
    return cv2.StereoSGBM_create(minDisparity=p.min_disparity, numDisparities=p.num_disparities, blockSize=bs,
                                 P1=p.p1_scale * channels * bs * bs, P2=p.p2_scale * channels * bs * bs,
                                 disp12MaxDiff=p.disp12_max_diff, uniquenessRatio=p.uniqueness_ratio,
                                 speckleWindowSize=p.speckle_window_size, speckleRange=p.speckle_range,
                                 mode=_MODES[p.mode])


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img


def depth_mm(left: np.ndarray, right: np.ndarray, rect: Rectification, sgbm: cv2.StereoSGBM,
             max_depth_m: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) uint16 mm, 0 = hole, aligned to the rectified left; the rectified left image).

    left, right: (H, W, 3) bgr8 or (H, W) mono8, the same shape.
    Z = f·B/d (d in px from SGBM's fixed-point output /16).
    """
    if left.shape != right.shape:
        raise ShapeError(f"left and right images differ: {left.shape} vs {right.shape}")
    if rect.map_left is not None:
        left = cv2.remap(left, *rect.map_left, cv2.INTER_LINEAR)
        right = cv2.remap(right, *rect.map_right, cv2.INTER_LINEAR)
    disp16 = sgbm.compute(_gray(left), _gray(right))  # int16, disparity × 16, negative = invalid
    valid = disp16 > 0
    z_mm = np.zeros(disp16.shape, np.float32)
    np.divide(rect.f_px * rect.baseline_m * 1000.0 * 16.0, disp16, out=z_mm, where=valid)
    z_mm[z_mm > max_depth_m * 1000.0] = 0
    return z_mm.astype(np.uint16), left
