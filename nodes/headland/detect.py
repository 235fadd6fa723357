"""The geometric headland detector: where the crop rows end, from the colour image and depth.

No trained weights. Seed 002 (Ren et al. 2025) finds the headland with a YOLO-PFL model (§2.3.2;
see onnx_detect.py for running one) and then takes its 3-D position from depth (§2.3.3). Here the
rows' own end takes the model's place:

1. §2.4.1 green mask: HSV thresholds (eqs. 4-5), erosion then dilation (eq. 6).
2. The ground in front of the vehicle is cut into `strips` lateral bands (vehicle frame, from the
   calibration's ray/ground-plane geometry). In each band, scan line by scan line from near to far,
   the green fraction is a profile; the rows end where a stretch of crop (`before_m`, mean >=
   crop_on) is followed only by bare ground as far as the view reaches (at least `after_m`, mean
   <= crop_off: seed 003 §7.4's "only empty rows follow"); the farthest scan line that qualifies
   is the end (a step along the rows, where seed 003 §7.2 correlates steps across them).
3. §2.3.3 eqs. (1)-(3): the green pixels of the last crop scan lines of each band give the row end's
   3-D point from their depths (each shifted by the ground-plane geometry to the end's scan line,
   so that the window does not pull the point towards the vehicle), in the camera and vehicle frames.
4. The headland line is perpendicular to the rows (heading from the green pixels' ground profile, see
   row_lines, our departure from §2.4; row_lines_contours is §2.4 as printed, rows_method
   "contours"); a first distance along the vehicle's x axis is the median over the largest group
   of bands that agree; then (end_method "rows") each row's own end, its farthest 3-D point
   (row_ends), and the line is their median: the truth (rowpilot.sim Field.headland_x_m) is the
   rows' far canopy edge, median over the rows.
5. Over frames, seed 003 §7.4's start/end-of-crop machine (nodes/edge/states.py, reused) with
   confirmation: `track_step`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import cv2
import numpy as np

from rowpilot import geometry as camera
from rowpilot.errors import ShapeError
from rowpilot.geometry import vehicle_to_camera
from rowpilot.nodes.edge.states import CropExtent, Machine, advance
from rowpilot.nodes.headland.params import HeadlandParams


@dataclass(frozen=True)
class Calib:
    """What the detector needs of a CameraInfo: K (3, 3), D (5,), T_vehicle_camera (4, 4), size."""

    width: int
    height: int
    K: np.ndarray
    D: np.ndarray
    T: np.ndarray

    @staticmethod
    def from_info(info) -> "Calib":
        K = camera.intrinsics(info.fx, info.fy, info.cx, info.cy)
        return Calib(int(info.width), int(info.height), K, np.asarray(info.D, np.float64),
                     np.asarray(info.T_vehicle_camera, np.float64).reshape(4, 4))

    def key(self) -> tuple:
        return (self.width, self.height, tuple(self.K.ravel()), tuple(self.D.ravel()), tuple(self.T.ravel()))


@dataclass(frozen=True)
class Geometry:
    """Per-pixel ray directions (H, W, 3) vehicle frame (optical z = 1) and the ground point of
    each pixel's ray on z = 0: gx, gy (H, W) metres (NaN at and above the horizon)."""

    rays_v: np.ndarray
    gx: np.ndarray
    gy: np.ndarray
    t: np.ndarray


@lru_cache(maxsize=4)
def _geometry(key: tuple) -> Geometry:
    w, h, K, D, T = key
    K = np.asarray(K).reshape(3, 3)
    T = np.asarray(T).reshape(4, 4)
    rc = camera.rays(camera.pixel_grid(w, h), K, np.asarray(D), criteria=camera.EXACT)
    rv = rc @ T[:3, :3].T
    t = T[:3, 3]
    s, _ = camera.ground_hits(rv, t, min_descent=1e-6)
    gx = (t[0] + s * rv[:, 0]).reshape(h, w)
    gy = (t[1] + s * rv[:, 1]).reshape(h, w)
    return Geometry(rv.reshape(h, w, 3).astype(np.float32), gx, gy, t)


def geometry(calib: Calib) -> Geometry:
    return _geometry(calib.key())


def green_mask(bgr: np.ndarray, p: HeadlandParams) -> np.ndarray:
    """§2.4.1: (H, W) uint8 0/255 mask of green pixels, eqs. (4)-(6). bgr: (H, W, 3) uint8."""
    if bgr.ndim != 3 or bgr.shape[2] != 3 or bgr.dtype != np.uint8:
        raise ShapeError(f"bgr must be (H, W, 3) uint8, found {bgr.shape} {bgr.dtype}")
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    mask = cv2.inRange(hsv, (p.h_min, p.s_min, p.v_min), (p.h_max, p.s_max, p.v_max))
    if p.open_kernel_px > 1:
        k = np.ones((p.open_kernel_px, p.open_kernel_px), np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
    return mask


@dataclass(frozen=True)
class RowLines:
    """§2.4.3: the crop rows' heading relative to the vehicle (rad, + left) and the lateral offset
    (m) where the row nearest the vehicle's x axis crosses its y axis; n lines fitted."""

    heading_rad: float
    offset_m: float
    n: int
    centres_m: tuple[float, ...] = ()  # every row's lateral position y − x·tan θ (m), for the row ends


def row_lines(mask: np.ndarray, depth_mm: np.ndarray, calib: Calib, p: HeadlandParams,
              x_max_m: float | None = None) -> RowLines | None:
    """The crop rows' heading and the followed row's offset, vehicle frame, from the green pixels.

    Departure from §2.4.2-2.4.3 (ROI strips, contour centroids, one cv2.fitLine per contour): at
    640 px the three rows of a ridge (0.225 m apart) merge into one contour a few metres out, and a
    line through merged centroids runs between rows. Instead every green pixel with depth goes to
    the ground plane (eqs. 1-3), and the heading is the angle whose lateral profile
    y − x·tan θ is sharpest (a projection profile, like seed 004's Hough over a ground feature
    map); the offset is that profile's peak nearest the vehicle (centroid of ±4 cm around it).
    Points beyond x_max_m (the row end) are left out. None when too few points are seen."""
    g = geometry(calib)
    st = 2
    m = (mask[::st, ::st] > 0) & (depth_mm[::st, ::st] > 0)
    if m.sum() < 200:
        return None
    Z = depth_mm[::st, ::st][m].astype(np.float64) * 1e-3
    rays = g.rays_v[::st, ::st][m].astype(np.float64)
    q = g.t[None, :] + Z[:, None] * rays
    keep = np.abs(q[:, 1]) <= p.band_m
    if x_max_m is not None:
        keep &= q[:, 0] <= x_max_m
    x, y = q[keep, 0], q[keep, 1]
    if x.size < 200 or np.ptp(x) < 0.5:
        return None
    bin_m = 0.01
    edges = np.arange(-p.band_m - 0.5, p.band_m + 0.5 + bin_m, bin_m)
    nb = len(edges) - 1

    def sharpness(th):
        i = np.floor((y - x * math.tan(th) - edges[0]) / bin_m).astype(np.int64)
        h = np.bincount(i[(i >= 0) & (i < nb)], minlength=nb).astype(np.float64)
        return float(h @ h)

    # coarse to fine: 0.5 deg over ±8 deg, then 0.05 deg around the best
    coarse = np.radians(np.arange(-8.0, 8.0 + 1e-9, 0.5))
    th0 = coarse[int(np.argmax([sharpness(t) for t in coarse]))]
    fine = th0 + np.radians(np.arange(-0.5, 0.5 + 1e-9, 0.05))
    th = float(fine[int(np.argmax([sharpness(t) for t in fine]))])
    yp = y - x * math.tan(th)
    h, _ = np.histogram(yp, edges)
    hs = np.convolve(h, np.exp(-0.5 * (np.arange(-6, 7) / 3.0) ** 2), mode="same")
    peaks = np.nonzero((hs[1:-1] > hs[:-2]) & (hs[1:-1] >= hs[2:]) & (hs[1:-1] > 0.2 * hs.max()))[0] + 1
    if peaks.size == 0:
        return None
    centres = (edges[:-1] + edges[1:]) / 2
    c0 = centres[peaks[np.argmin(np.abs(centres[peaks]))]]
    near = np.abs(yp - c0) <= 0.04
    e = float(np.mean(yp[near])) if near.any() else float(c0)
    # the rover follows a row (within a few cm); the next row on the ridge is in_ridge_spacing_m away
    if p.in_ridge_spacing_m > 0:
        e -= p.in_ridge_spacing_m * round(e / p.in_ridge_spacing_m)
    return RowLines(float(th), e, int(peaks.size), tuple(float(c) for c in centres[peaks]))


def row_lines_contours(mask: np.ndarray, depth_mm: np.ndarray, calib: Calib, p: HeadlandParams,
                       x_max_m: float | None = None) -> RowLines | None:
    """§2.4.2-2.4.3 as printed (rows_method="contours", the faithful variant of row_lines).

    cv2.findContours on the mask (contours under contour_min_area_px dropped, §2.4.1); ROIs the
    width of the image, roi_height_px high every roi_step_px (§2.4.2); in each, the intersection
    with each contour (eq. 7) and its centroid (eqs. 8-9), intersections under overlap_min_px
    dropped; per contour cv2.fitLine over its centroids, L2 (eqs. 10-11). The paper reads the angle
    β of each line in the image (eq. 14); the rows' heading relative to the vehicle needs the line on
    the ground, so each line's end points (eqs. 12-13, at the first and last centroid's scan line)
    go to the ground plane at the crop's height (the median height of the green pixels, eqs. 1-3).
    Heading: the median over the contours' lines; offset: the line nearest the vehicle's x axis at
    x = 0. At 640 px the three rows of a ridge merge into one contour a few metres out, so the lines
    run between rows (what rows_method="profile" avoids). Lines beyond x_max_m are left out."""
    g = geometry(calib)
    H, W = mask.shape
    m = (mask > 0) & (depth_mm > 0)
    if m.sum() < 200:
        return None
    vv, uu = np.nonzero(m[::2, ::2])
    Z = depth_mm[::2, ::2][vv, uu].astype(np.float64) * 1e-3
    z_crop = float(np.median((g.t[None, :] + Z[:, None] * g.rays_v[::2, ::2][vv, uu].astype(np.float64))[:, 2]))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    lines = []
    for c in contours:
        if cv2.contourArea(c) < p.contour_min_area_px:
            continue
        blob = np.zeros((H, W), np.uint8)
        cv2.drawContours(blob, [c], -1, 255, thickness=cv2.FILLED)
        blob &= mask
        pts = []
        for v0 in range(0, H, p.roi_step_px):
            roi = blob[v0:v0 + p.roi_height_px]                     # eq. (7): ROI & contour
            ys, xs = np.nonzero(roi)
            if xs.size < p.overlap_min_px:
                continue
            pts.append((xs.mean(), v0 + ys.mean()))                 # eqs. (8)-(9)
        if len(pts) < 2:
            continue
        P = np.asarray(pts, np.float32)
        vx, vy, x0, y0 = cv2.fitLine(P, cv2.DIST_L2, 0, 0.01, 0.01).ravel()   # eqs. (10)-(11)
        ends = []
        for v in (P[:, 1].min(), P[:, 1].max()):
            u = x0 + (v - y0) * vx / vy if abs(vy) > 1e-6 else x0
            ui, vi = int(np.clip(round(u), 0, W - 1)), int(np.clip(round(v), 0, H - 1))
            r = g.rays_v[vi, ui].astype(np.float64)
            if r[2] >= -1e-6:
                break
            s = (z_crop - g.t[2]) / r[2]
            ends.append(g.t[:2] + s * r[:2])
        if len(ends) != 2:
            continue
        (xa, ya), (xb, yb) = ends
        if xa > xb:
            xa, ya, xb, yb = xb, yb, xa, ya
        if xb - xa < 0.3 or (x_max_m is not None and xa > x_max_m):
            continue
        th = math.atan2(yb - ya, xb - xa)
        if abs(th) > math.radians(30):
            continue
        lines.append((th, ya - xa * math.tan(th), xb - xa))
    if not lines:
        return None
    L = np.asarray(lines)
    th = float(np.median(L[:, 0]))
    e = float(L[np.argmin(np.abs(L[:, 1])), 1])
    if p.in_ridge_spacing_m > 0:
        e -= p.in_ridge_spacing_m * round(e / p.in_ridge_spacing_m)
    return RowLines(th, e, len(lines), tuple(float(c) for c in sorted(L[:, 1])))


@dataclass(frozen=True)
class Detection:
    """One frame's answer. detected False: `reason` says why and the geometry fields are None.

    distance_m: along the vehicle's +x to the headland line. p_vehicle / p_camera: the row end
    nearest the vehicle's x axis (3,), metres. ends_vehicle: (K, 3) the bands' row ends.
    bbox_px: (u0, v0, u1, v1) of the region beyond the row ends (the headland in the image).
    rows_seen: crop rows are in view at all (for seed 003's start-of-crop state)."""

    detected: bool
    reason: str = ""
    confidence: float = 0.0
    distance_m: float | None = None
    p_vehicle: np.ndarray | None = None
    p_camera: np.ndarray | None = None
    ends_vehicle: np.ndarray | None = None
    bbox_px: tuple[float, float, float, float] | None = None
    rows: RowLines | None = None
    rows_seen: bool = False
    method: str = "geometric"


def _band_profiles(mask: np.ndarray, g: Geometry, p: HeadlandParams):
    """Green fraction per (band, scan line): f (K, H), pixel counts n (K, H), band of each pixel."""
    H, W = mask.shape
    K = p.strips
    band = np.floor((g.gy + p.band_m) / (2 * p.band_m / K))
    ok = np.isfinite(band) & (band >= 0) & (band < K)
    bidx = np.where(ok, band, -1).astype(np.int32)
    rows = np.broadcast_to(np.arange(H)[:, None], (H, W))
    sel = bidx >= 0
    lin = bidx[sel] * H + rows[sel]
    n = np.bincount(lin, minlength=K * H).reshape(K, H).astype(np.float64)
    gsum = np.bincount(lin, weights=(mask[sel] > 0).astype(np.float64), minlength=K * H).reshape(K, H)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(n > 0, gsum / np.maximum(n, 1), np.nan)
    return f, n, bidx


def _row_end(f: np.ndarray, x: np.ndarray, p: HeadlandParams):
    """In one band: scan lines ordered near -> far (x increasing), f their green fraction.

    Returns (index of the last crop scan line, step) or None."""
    good = np.isfinite(f) & np.isfinite(x)
    idx = np.nonzero(good)[0]
    if idx.size < 4:
        return None
    xs, fs = x[idx], f[idx]
    cs = np.concatenate([[0.0], np.cumsum(fs)])
    lo = np.searchsorted(xs, xs - p.before_m, side="left")
    # seed 003 §7.4: the crop ends where only empty rows follow it, as far as the view reaches (at
    # least after_m of them): a gap in the rows has crop after it and does not qualify
    hi = np.full(xs.size, xs.size)
    i = np.arange(idx.size)
    nb = i + 1 - lo
    na = hi - (i + 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        before = (cs[i + 1] - cs[lo]) / np.maximum(nb, 1)
        after = (cs[hi] - cs[i + 1]) / np.maximum(na, 1)
        if p.after_rule == "every":
            # every after_m stretch beyond must be bare, not only their mean (a view reaching 35 m
            # past the line averages a gap's crop away); after: the greenest of them
            w_hi = np.searchsorted(xs, xs + p.after_m, side="right")
            win = (cs[w_hi] - cs[i + 1]) / np.maximum(w_hi - (i + 1), 1)
            win = np.where(w_hi > i + 1, win, 0.0)
            after = np.maximum.accumulate(win[::-1])[::-1]
            after = np.concatenate([after[1:], [0.0]])
    # both windows inside the view: the near one reaches back before_m, the far one at least after_m
    # (near the vehicle the view's lower edge may cut the crop stretch, to no less than before_min_m)
    full = (xs - min(p.before_m, p.before_min_m) >= xs[0] - 1e-9) & (xs + p.after_m <= xs[-1] + 1e-9) & (na > 0) & (nb > 0)
    ok = full & (before >= p.crop_on) & (after <= p.crop_off) & (fs >= p.crop_off)
    if not ok.any():
        return None
    # the farthest scan line that qualifies: a gap in the rows qualifies too, but nearer than the
    # real end, and within one end the last crop line is the end itself
    j = int(np.nonzero(ok)[0][-1])
    return int(idx[j]), float(before[j] - after[j])


def row_ends(mask: np.ndarray, depth_mm: np.ndarray, calib: Calib, rows: RowLines, d0_m: float,
             p: HeadlandParams) -> np.ndarray:
    """Each crop row's own end near the headland line d0_m (vehicle x, from the bands): (K, 2) x, y.

    The truth is where the rows end as seen (rowpilot.sim `Field.headland_x_m`: the far edge of
    each row's last canopy, median over the rows), so a row's end is the farthest 3-D point
    (eqs. 1-3) of its own green pixels: those within row_halfwidth_m of one of the rows' lateral
    positions (`rows.centres_m`, the peaks of the ground profile), in the run of them from
    d0 − 0.8 m on, cut at the first stretch of `gap` along the row without any (a weed beyond the
    end is not the row); gap = max(end_gap_m, end_gap_lines scan lines' worth of ground at d0).
    Rows with fewer than row_min_points pixels there are left out. (Tried and dropped, sim seed 0:
    depths averaged along the scan line, and the median of the last scan lines' points: both
    land 2-6 % short, the farthest canopy edge is low and seen only by a few pixels.)"""
    if not rows.centres_m:
        return np.zeros((0, 2))
    g = geometry(calib)
    near = (mask > 0) & (depth_mm > 0) & (np.abs(g.gy) <= p.band_m) & (g.gx > d0_m - 1.2) & (g.gx < d0_m + 3.0)
    vv, uu = np.nonzero(near)
    if vv.size == 0:
        return np.zeros((0, 2))
    Z = depth_mm[vv, uu].astype(np.float64) * 1e-3
    q = g.t[None, :] + Z[:, None] * g.rays_v[vv, uu].astype(np.float64)
    tan = math.tan(rows.heading_rad)
    x, yp = q[:, 0], q[:, 1] - q[:, 0] * tan
    keep = (x > d0_m - 0.8) & (x < d0_m + 0.8)
    x, yp = x[keep], yp[keep]
    # profile peaks closer than a row's width are one row
    cs = sorted(rows.centres_m)
    merged = [cs[0]]
    for c in cs[1:]:
        if c - merged[-1] >= 2 * p.row_halfwidth_m:
            merged.append(c)
    # far away one scan line spans several cm of ground (the image's middle column at d0)
    col = g.gx[:, g.gx.shape[1] // 2]
    vok = np.nonzero(np.isfinite(col))[0]
    gap_m = p.end_gap_m
    if vok.size > 2:
        i = int(np.argmin(np.abs(col[vok] - d0_m)))
        if 0 < i < vok.size - 1:
            gap_m = max(gap_m, p.end_gap_lines * abs(col[vok[i - 1]] - col[vok[i + 1]]) / 2)
    ends = []
    for c in merged:
        xs = np.sort(x[np.abs(yp - c) <= p.row_halfwidth_m])
        if xs.size < p.row_min_points:
            continue
        # the run from d0 − 0.8 m on, cut at the first gap past d0 − 0.3 m
        cut = np.nonzero((np.diff(xs) > gap_m) & (xs[:-1] > d0_m - 0.3))[0]
        xe = float(xs[cut[0]]) if cut.size else float(xs[-1])
        if xe < d0_m - 0.5:
            continue
        ends.append((xe, c + xe * tan))
    return np.asarray(ends, np.float64).reshape(-1, 2)


def detect(bgr: np.ndarray, depth_mm: np.ndarray, calib: Calib, p: HeadlandParams = HeadlandParams()) -> Detection:
    """The headland in one colour + aligned depth frame.

    bgr: (H, W, 3) uint8; depth_mm: (H, W) uint16, optical z in mm, 0 = no return, aligned to bgr;
    calib: the frame's calibration. Returns a Detection (detected False with a reason when none).
    crop_feature "height" runs canopy.detect_canopy (tall crops: cotton) instead."""
    if depth_mm.ndim != 2 or depth_mm.dtype != np.uint16:
        raise ShapeError(f"depth_mm must be (H, W) uint16, found {depth_mm.shape} {depth_mm.dtype}")
    if bgr.shape[:2] != depth_mm.shape or bgr.shape[:2] != (calib.height, calib.width):
        raise ShapeError(f"bgr {bgr.shape[:2]}, depth {depth_mm.shape} and calibration "
                         f"{(calib.height, calib.width)} must have the same size")
    if p.crop_feature == "height":
        from rowpilot.nodes.headland.canopy import detect_canopy

        return detect_canopy(bgr, depth_mm, calib, p)
    mask = green_mask(bgr, p)
    g = geometry(calib)
    f, n, bidx = _band_profiles(mask, g, p)
    H, W = mask.shape
    rows_seen = bool(np.nanmax(np.where(n > 20, f, 0.0)) >= p.crop_on) if n.size else False
    ends, steps, bbox = [], [], []
    for k in range(p.strips):
        cols = bidx == k
        has = n[k] > 5
        if has.sum() < 8:
            continue
        vs = np.nonzero(has)[0][::-1]                          # near (bottom) -> far (top)
        cnt = cols[vs].sum(axis=1)
        xk = np.nansum(np.where(cols[vs], g.gx[vs], 0.0), axis=1) / np.maximum(cnt, 1)
        order = np.argsort(xk, kind="stable")
        vs, xk = vs[order], xk[order]
        r = _row_end(f[k, vs], xk, p)
        if r is None:
            continue
        j, step = r
        v_end = int(vs[j])
        # eqs. (1)-(3): green pixels of the band in the window of scan lines at and below the end
        win = vs[max(0, j - p.depth_window_px + 1):j + 1]
        pv, pu = [], []
        for v in win:
            uu = np.nonzero(cols[v] & (mask[v] > 0) & (depth_mm[v] > 0))[0]
            pv.append(np.full(uu.size, v))
            pu.append(uu)
        pv = np.concatenate(pv) if pv else np.zeros(0, int)
        pu = np.concatenate(pu) if pu else np.zeros(0, int)
        if pu.size < 3:
            continue
        Z = depth_mm[pv, pu].astype(np.float64) * 1e-3
        q = g.t[None, :] + Z[:, None] * g.rays_v[pv, pu].astype(np.float64)
        # shift each point to the end's scan line by the ground geometry (the window spans rows)
        q[:, 0] += xk[j] - g.gx[pv, pu]
        ends.append(np.percentile(q, p.end_percentile, axis=0))
        steps.append(step)
        u_band = np.nonzero(cols[v_end])[0]
        bbox.append((u_band.min(), u_band.max(), v_end))
    if len(ends) < p.min_strips:
        return Detection(False, reason=f"rows end in {len(ends)} of {p.strips} bands (need {p.min_strips})",
                         rows_seen=rows_seen)
    E = np.asarray(ends)
    x_end_max = float(np.max(E[:, 0])) + 0.5
    rows = (row_lines_contours if p.rows_method == "contours" else row_lines)(mask, depth_mm, calib, p, x_max_m=x_end_max)
    theta = rows.heading_rad if rows is not None else 0.0
    # the headland line is perpendicular to the rows: x cos θ + y sin θ = c; on the x axis x = c / cos θ
    d = E[:, 0] + E[:, 1] * math.tan(theta)
    # the largest group of bands within agree_m of one of them (the farthest on a tie: gaps in a
    # band's rows end it early, never late)
    votes = (np.abs(d[:, None] - d[None, :]) <= p.agree_m).sum(axis=1)
    best = np.nonzero(votes == votes.max())[0]
    ref = d[best[np.argmax(d[best])]]
    agree = np.abs(d - ref) <= p.agree_m
    if agree.sum() < p.min_strips:
        return Detection(False, reason=f"the bands' row ends disagree (spread {np.ptp(d):.2f} m)",
                         rows_seen=rows_seen, rows=rows)
    dist = float(np.median(d[agree]))
    if p.end_method == "rows" and rows is not None and dist <= p.rows_max_m:
        # the rows' own ends (row_ends): where the depth resolves them, the headland line is their median
        R = row_ends(mask, depth_mm, calib, rows, dist, p)
        if len(R) >= p.min_strips:
            dist = float(np.median(R[:, 0] + R[:, 1] * math.tan(theta)))
    Ea = E[agree]
    near = Ea[np.argmin(np.abs(Ea[:, 1]))]
    p_vehicle = np.array([dist - near[1] * math.tan(theta), near[1], near[2]])
    p_camera = vehicle_to_camera(p_vehicle[None, :], calib.T)[0]
    b = np.asarray(bbox, float)[agree]
    bbox_px = (float(b[:, 0].min()), 0.0, float(b[:, 1].max()), float(b[:, 2].max()))
    conf = float(np.clip(np.median(np.asarray(steps)[agree]) / max(p.crop_on, 1e-6), 0, 1)
                 * agree.sum() / p.strips)
    return Detection(True, confidence=conf, distance_m=dist, p_vehicle=p_vehicle, p_camera=p_camera,
                     ends_vehicle=Ea, bbox_px=bbox_px, rows=rows, rows_seen=True)


@dataclass(frozen=True)
class HeadlandTrack:
    """State between frames: seed 003 §7.4's machine, the run of frames with a row end, and where
    the last one lay in the field frame (end_xy, ENU m; None without a pose)."""

    machine: Machine = Machine()
    hits: int = 0
    end_xy: tuple[float, float] | None = None

    @staticmethod
    def empty() -> "HeadlandTrack":
        return HeadlandTrack()


def track_step(track: HeadlandTrack, det: Detection, p: HeadlandParams,
               end_xy: np.ndarray | None = None) -> tuple[HeadlandTrack, bool]:
    """One frame of the §7.4 machine (detect_start -> guidance -> end) plus confirmation.

    Returns the new track and whether the headland counts as detected this frame: a row end in
    confirm_frames consecutive frames. end_xy: this frame's row end in the field frame (2,) (the
    node's `state` moves det.p_vehicle there): then the run counts only frames whose ends lie
    within confirm_m of the previous one's (a headland stays where it is while the rover drives;
    ends at plant gaps or in the noise jump about); without it, or confirm_m 0, any distance."""
    extent = CropExtent(start_found=det.rows_seen, start_x=None,
                        end_x=det.distance_m if det.detected else None,
                        no_crop=not det.rows_seen)
    machine = advance(track.machine, extent, p)
    hits = track.hits + 1 if det.detected else 0
    xy = None
    if det.detected and end_xy is not None:
        xy = (float(end_xy[0]), float(end_xy[1]))
        if p.confirm_m > 0 and hits > 1 and (
                track.end_xy is None or math.hypot(xy[0] - track.end_xy[0], xy[1] - track.end_xy[1]) > p.confirm_m):
            hits = 1
    return replace(track, machine=machine, hits=hits, end_xy=xy), hits >= p.confirm_frames
