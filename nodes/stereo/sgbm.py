"""Host-side stereo depth: rectification from the calibration, OpenCV StereoSGBM, depth in mm.

Hirschmüller, "Stereo processing by semiglobal matching and mutual information", IEEE TPAMI 30(2)
(2008) 328-341, as OpenCV's StereoSGBM implements it. Ours, method "fast": the search covers only
the disparities the mount can see (`disparity_range`), and every `row_step`-th row is matched
(rows area-averaged first; epipolar lines are rows, so disparity keeps full-resolution precision).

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

from rowpilot import geometry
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


def disparity_range(info: CameraInfo, f_px: float, baseline_m: float, crop_height_m: float,
                    max_depth_m: float, margin_px: int = 2) -> tuple[int, int] | None:
    """(min_disparity, num_disparities) covering every depth this mount sees between the ground and
    `crop_height_m` above it, or None where that is unbounded (the camera not above crop_height_m,
    or no pixel looking down).

    info: the calibration of the image matched (T_vehicle_camera gives the mount; z up, origin on
    the ground). A pixel's ray r (optical frame, r_z = 1) falls by s = -(R·r)_z metres per metre of
    depth, so it meets the plane z = c at depth Z = (t_z - c) / s. The nearest depth is the smallest
    over pixels at c = crop_height_m, the farthest the largest at c = 0 (the ground), or max_depth_m
    when a pixel sees the horizon. d = f·B/Z, widened by margin_px each way and rounded to SGBM's 16.
    """
    T = info.T()
    height_m = float(T[2, 3])
    if height_m <= crop_height_m:
        return None
    u, v = np.meshgrid(np.r_[np.arange(0, info.width, 8), info.width - 1].astype(np.float64),
                       np.r_[np.arange(0, info.height, 8), info.height - 1].astype(np.float64))
    rays = geometry.rays(np.stack([u.ravel(), v.ravel()], 1), info.K(), info.dist())
    fall = -(rays @ T[:3, :3].T)[:, 2]  # metres down per metre of optical depth
    if not np.any(fall > 0):
        return None
    z_near_m = (height_m - crop_height_m) / fall.max()
    z_far_m = min(max_depth_m, height_m / fall.min()) if np.all(fall > 0) else max_depth_m
    fb = f_px * baseline_m
    d_min = max(0, int(np.floor(fb / z_far_m)) - margin_px)
    d_max = int(np.ceil(fb / z_near_m)) + margin_px
    return d_min, 16 * int(np.ceil((d_max - d_min + 1) / 16))


@dataclass(frozen=True)
class Matcher:
    sgbm: cv2.StereoSGBM
    row_step: int  # every row_step-th row is matched (1: all)
    min_disparity: int  # px; the search covers [min_disparity, min_disparity + num_disparities)
    num_disparities: int


def matcher(p: StereoParams, rect: Rectification | None = None, channels: int = 1) -> Matcher:
    """The matcher p asks for. method "fast" with `rect` searches `disparity_range` of the rectified
    calibration (p's min/num_disparities where that is unbounded, or without rect) on every
    p.row_step-th row; method "sgbm" searches p's range on every row."""
    bs = p.block_size
    d0, nd, row_step = p.min_disparity, p.num_disparities, 1
    if p.method == "fast":
        row_step = p.row_step
        limited = (disparity_range(rect.info, rect.f_px, rect.baseline_m, p.crop_height_m, p.max_depth_m)
                   if rect is not None else None)
        if limited:
            d0, nd = limited
    sgbm = cv2.StereoSGBM_create(minDisparity=d0, numDisparities=nd, blockSize=bs,
                                 P1=p.p1_scale * channels * bs * bs, P2=p.p2_scale * channels * bs * bs,
                                 disp12MaxDiff=p.disp12_max_diff, uniquenessRatio=p.uniqueness_ratio,
                                 speckleWindowSize=p.speckle_window_size, speckleRange=p.speckle_range,
                                 mode=_MODES[p.mode])
    return Matcher(sgbm, row_step, d0, nd)


def _gray(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img


def depth_mm(left: np.ndarray, right: np.ndarray, rect: Rectification, m: Matcher,
             max_depth_m: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """(depth (H, W) uint16 mm, 0 = hole, aligned to the rectified left; the rectified left image).

    left, right: (H, W, 3) bgr8 or (H, W) mono8, the same shape.
    Z = f·B/d (d in px from SGBM's fixed-point output /16). Disparities outside the matcher's search
    (nearer than it reaches) come out as holes or as a wrong match inside it.
    """
    if left.shape != right.shape:
        raise ShapeError(f"left and right images differ: {left.shape} vs {right.shape}")
    if rect.map_left is not None:
        left = cv2.remap(left, *rect.map_left, cv2.INTER_LINEAR)
        right = cv2.remap(right, *rect.map_right, cv2.INTER_LINEAR)
    gl, gr = _gray(left), _gray(right)
    h, w = gl.shape
    if m.row_step > 1:
        size = (w, max(1, h // m.row_step))
        gl = cv2.resize(gl, size, interpolation=cv2.INTER_AREA)
        gr = cv2.resize(gr, size, interpolation=cv2.INTER_AREA)
    disp16 = m.sgbm.compute(gl, gr)  # int16, disparity × 16; (min_disparity - 1) × 16 = invalid
    if m.row_step > 1:
        disp16 = cv2.resize(disp16, (w, h), interpolation=cv2.INTER_NEAREST)
    valid = disp16 >= max(1, 16 * m.min_disparity)
    z_mm = np.zeros(disp16.shape, np.float32)
    np.divide(rect.f_px * rect.baseline_m * 1000.0 * 16.0, disp16, out=z_mm, where=valid)
    z_mm[z_mm > max_depth_m * 1000.0] = 0
    return z_mm.astype(np.uint16), left
