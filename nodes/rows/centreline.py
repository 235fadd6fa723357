"""Crop-row centre lines from an HSV green mask, ROI strips and least squares (seed 002 §2.4).

§2.4.1: HSV green mask (eqs. 4–5), erosion then dilation (eq. 6) cycled for i = 1, 3, 5 with an
erosion kernel (6 − i)² and a dilation kernel i², contours above a minimum area.
§2.4.2: ROI strips the image's width, 40 px high, every 60 px; overlap = ROI & contour (eq. 7); small
overlaps dropped; their centres of mass (eqs. 8–9) are the feature points.
§2.4.3: per contour, cv2.fitLine (L2, eq. 10) through its centroids; the row's angle β = atan2(vy, vx)
(eqs. 14–15).

Not in the paper (ours, `params.py`): the HSV bounds' values, both minimum areas (scaled with the image
area from 1280×720), and the projection of each image line onto the ground for the vehicle frame.
"""
from __future__ import annotations

import cv2
import numpy as np

from rowpilot.errors import ShapeError
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.geometry import Row, RowsResult, summarise
from rowpilot.nodes.rows.params import RowsParams


def green_mask(bgr: np.ndarray, params: RowsParams) -> np.ndarray:
    """eqs. 4–6: (H, W) uint8 mask 0/255 after the erosion/dilation cycles."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ShapeError(f"colour image must be (H, W, 3) uint8, found {bgr.shape} {bgr.dtype}")
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, np.array(params.cl_hsv_min, np.uint8), np.array(params.cl_hsv_max, np.uint8))
    for i in params.cl_open_sizes:
        e = max(6 - i, 1)
        mask = cv2.erode(mask, np.ones((e, e), np.uint8))
        mask = cv2.dilate(mask, np.ones((i, i), np.uint8))
    return mask


def centroids(mask: np.ndarray, params: RowsParams) -> list[np.ndarray]:
    """Per crop region above the minimum area: (n, 2) centroids of its ROI overlaps (eqs. 7–9).

    The regions are the mask's 8-connected components (one labelling pass instead of filling each
    external contour of cv2.findContours: the same pixels except for blobs inside a region's holes).
    """
    H, W = mask.shape
    area_scale = (W / params.cl_ref_width_px) ** 2
    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), connectivity=8)
    big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= params.cl_min_contour_area_px * area_scale)
    big = big[big != 0]
    if len(big) == 0:
        return []
    remap = np.full(n, -1, np.int64)
    remap[big] = np.arange(len(big))
    pts: list[list[tuple[float, float]]] = [[] for _ in big]
    xs = np.arange(W, dtype=np.float64)
    for y0 in range(0, H, params.cl_roi_step_px):
        lab = remap[labels[y0:y0 + params.cl_roi_height_px]]  # ROI & region (eq. 7)
        ok = lab >= 0
        if not ok.any():
            continue
        yy, xx = np.nonzero(ok)
        li = lab[ok]
        m00 = np.bincount(li, minlength=len(big)).astype(np.float64)
        m10 = np.bincount(li, xs[xx], len(big))
        m01 = np.bincount(li, yy.astype(np.float64), len(big))
        for k in np.flatnonzero(m00 >= params.cl_min_overlap_area_px * area_scale):
            pts[k].append((m10[k] / m00[k], y0 + m01[k] / m00[k]))  # eqs. 8–9
    return [np.array(p) for p in pts if len(p) >= 2]


def detect_centreline(bgr: np.ndarray, camera: Camera | None = None, params: RowsParams = RowsParams()) -> RowsResult:
    """bgr: (H, W, 3) uint8. Rows with their image lines, angle β (deg) in detail, vehicle frame if camera."""
    mask = green_mask(bgr, params)
    H, W = mask.shape
    groups = centroids(mask, params)
    if not groups:
        return RowsResult.none("no green contour with two ROI overlaps", 0.0, green_fraction=float((mask > 0).mean()))
    rows, betas = [], []
    for pts in groups:
        vx, vy, x0, y0 = cv2.fitLine(pts.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        betas.append(float(np.degrees(np.arctan2(vy, vx))))  # eqs. 14–15
        # the line across the rows' extent, as an overlay polyline
        t = (np.array([pts[:, 1].min(), pts[:, 1].max()]) - y0) / (vy if abs(vy) > 1e-9 else 1e-9)
        poly = np.column_stack([x0 + vx * t, y0 + vy * t])
        offset = heading = np.nan
        if camera is not None:
            ys = np.linspace(pts[:, 1].min(), pts[:, 1].max(), 8)
            uv = np.column_stack([x0 + vx * (ys - y0) / (vy if abs(vy) > 1e-9 else 1e-9), ys])
            g, ok = camera.pixels_to_ground(uv)
            if ok.sum() >= 2 and np.ptp(g[ok, 0]) > 1e-3:
                m, b = np.polyfit(g[ok, 0], g[ok, 1], 1)
                offset, heading = float(b), float(np.arctan(m))
        rows.append(Row(offset, heading, poly))
    # confidence (ours): the share of ROI strips where the rows are seen, over the rows found
    n_strips = max(1, int(np.ceil(H / params.cl_roi_step_px)))
    conf = float(np.mean([min(1.0, len(p) / (0.5 * n_strips)) for p in groups]))
    quality = "good" if conf >= params.good_confidence else "moderate" if conf >= params.moderate_confidence else "none"
    detail = dict(beta_deg=betas, contours=len(groups))
    if quality == "none":
        return RowsResult.none(f"rows seen in too few ROI strips (confidence {conf:.2f})", conf, **detail)
    if camera is None:
        return RowsResult(quality, conf, tuple(rows), detail=detail)
    rows = [r for r in rows if np.isfinite(r.offset_m)]
    return summarise(rows, quality, conf, **detail)
