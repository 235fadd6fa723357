"""The turn path of seed 002 §2.5: circular arc(s) of radius R >= R_min, cubic-spline joins, and
its projection into the image.

Ren et al., Front. Plant Sci. 16 (2025) 1673567, §2.5.1 eqs. (21)-(26), §2.5.2 eqs. (27)-(32).
The paper's world frame (X_W left, Y_W up, Z_W forward) is our vehicle frame with x = Z_W,
y = X_W, z = Y_W ("X_W was negative in the right half of the Z_W axis and positive in the left").

    R = max(min(|X_W|, |Z_W|), R_min)                                   (21, "never below R_min")
    O = (±R, 0, Z_W − R)   when R = |X_W|  (+ for X_W > 0, the turn to the left)   (22)
    O = (±R, 0, 0)         when R = Z_W                                  (23), (24)
    α = β  (β > 0),   α = 180° + β  (β < 0)                              (25)
    S_i(x) = a_i + b_i (x − x_i) + c_i (x − x_i)² + d_i (x − x_i)³       (26, scipy CubicSpline)

Readings and departures:
- Eqs. (22)-(24) lost their signs in the text we have; we read "±" as the side of X_W, and with R
  clamped to R_min the case is chosen by which of |X_W|, |Z_W| is smaller. Where eq. (22) would put
  the centre behind the vehicle (Z_W < R) we use eq. (23)'s (turn at once).
- β of §2.4.3 is the row line's angle to the image's horizontal axis; for rows straight ahead it
  is 90° and α = 90°, a quarter turn onto the headland. With the rows at θ_r (rad, + left) relative
  to the vehicle, the row line makes β = 90° + s·θ_r with the lateral axis on the side s of the
  turn, and α of eq. (25) takes the vehicle's heading onto the headland line exactly.
- The paper stops on the headland; issue 9 goes "into the next row". Ours: when the next row is
  at least 2R away ("u"), a straight along the headland and a second arc of R mirror the first; when
  it is nearer (the usual case: ridges 1.1 m apart, R_min ~ 5 m), the only forward path with
  R >= R_min is a bulb: turn away by φ, round by π + 2φ, back by φ (three arcs of R, cos φ =
  (Δ/2 + R)/2R), which starts lead_m past the row end, on the followed row's centre line.
- The CubicSpline join (eq. 26) runs from the vehicle's pose (heading 0 at the origin) onto the
  arc's start with both end tangents clamped (bc_type first derivatives), so the heading is
  continuous at both ends; the final leg into the next row is the same join (a straight line).
- §2.5.2: the paper projects with K and corrects with cv2.undistortPoints; to put a point where
  the lens images it we apply the distortion (cv2.projectPoints), and clip to the image as the
  paper does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import CubicSpline

from rowpilot.errors import ShapeError
from rowpilot.geometry import project, vehicle_to_camera
from rowpilot.nodes.headland.params import HeadlandParams


def radius_m(X_W: float, Z_W: float, r_min_m: float) -> float:
    """Eq. (21): R = min(|X_W|, |Z_W|), never below R_min."""
    return max(min(abs(X_W), abs(Z_W)), r_min_m)


def arc_centre(X_W: float, Z_W: float, R: float, side: int) -> tuple[float, float]:
    """Eqs. (22)-(24): the centre O as (X_W, Z_W) (Y_W = 0 on the ground). side: +1 left, -1 right."""
    if abs(X_W) <= abs(Z_W):               # R came from |X_W| (22); equal: (24) gives the same O
        return side * R, max(Z_W - R, 0.0)
    return side * R, 0.0                   # R came from Z_W (23)


def arc_angle_rad(beta_rad: float) -> float:
    """Eq. (25): α = β for β > 0, α = π + β for β < 0 (β in (−π, π])."""
    return beta_rad if beta_rad > 0 else math.pi + beta_rad


def beta_from_rows(row_heading_rad: float, side: int) -> float:
    """β of §2.4.3 (eq. 14) for rows at row_heading_rad relative to the vehicle (see module doc)."""
    return math.pi / 2 + side * row_heading_rad


def arc(P: np.ndarray, heading: float, R: float, side: int, angle: float, step_m: float):
    """Points of an arc of radius R turning to `side` (+1 left) by `angle` (rad >= 0) from pose
    (P (2,), heading). Returns (points (N, 2) including both ends, end point (2,), end heading)."""
    c = P + side * R * np.array([-math.sin(heading), math.cos(heading)])
    a0 = math.atan2(P[1] - c[1], P[0] - c[0])
    n = max(2, int(math.ceil(R * angle / step_m)) + 1)
    t = a0 + side * np.linspace(0.0, angle, n)
    pts = c + R * np.stack([np.cos(t), np.sin(t)], 1)
    return pts, pts[-1].copy(), heading + side * angle


def spline_join(P0: np.ndarray, h0: float, P1: np.ndarray, h1: float, step_m: float) -> np.ndarray:
    """Eq. (26): the cubic spline from pose (P0, h0) to (P1, h1), tangents clamped at both ends.

    x(t), y(t) are scipy CubicSplines over t in [0, L] (L the chord) with first derivatives
    (cos h, sin h) at the ends. Returns (N, 2) points including both ends."""
    L = float(np.hypot(*(P1 - P0)))
    if L < 1e-9:
        return np.stack([P0, P1])
    t = np.array([0.0, L])
    sx = CubicSpline(t, [P0[0], P1[0]], bc_type=((1, math.cos(h0)), (1, math.cos(h1))))
    sy = CubicSpline(t, [P0[1], P1[1]], bc_type=((1, math.sin(h0)), (1, math.sin(h1))))
    n = max(2, int(math.ceil(L / step_m)) + 1)
    tt = np.linspace(0.0, L, n)
    return np.stack([sx(tt), sy(tt)], 1)


@dataclass(frozen=True)
class TurnPath:
    """The turn, vehicle frame. points: (N, 2) metres in driving order, from the vehicle's origin
    into the next row. R, centre (x, y) of eq. (22)-(24)'s arc, alpha (eq. 25), side (+1 left),
    pattern "u" | "bulb", next_row (a point (2,) on the next row's centre line and its heading)."""

    points: np.ndarray
    R: float
    centre_xy: tuple[float, float]
    alpha: float
    side: int
    pattern: str
    next_row_point: tuple[float, float]
    next_row_heading: float


def _dedupe(parts: list[np.ndarray]) -> np.ndarray:
    pts = np.concatenate(parts)
    keep = np.ones(len(pts), bool)
    keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > 1e-9
    return pts[keep]


def resample(points: np.ndarray, step_m: float) -> np.ndarray:
    """The polyline at (about) step_m spacing along its length, ends kept."""
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    n = max(2, int(math.ceil(s[-1] / step_m)) + 1)
    ss = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(ss, s, points[:, 0]), np.interp(ss, s, points[:, 1])], 1)


def turn_path(headland_xy: tuple[float, float], row_heading_rad: float = 0.0, row_offset_m: float = 0.0,
              p: HeadlandParams = HeadlandParams()) -> TurnPath:
    """The §2.5 turn from the vehicle's origin (heading 0) into the next row.

    headland_xy: the headland point (x forward, y left), vehicle frame, m: Z_W = x, X_W = y.
    row_heading_rad: the rows' direction relative to the vehicle; row_offset_m: where the followed
    row's centre line crosses the vehicle's y axis. The next row is p.row_spacing_m to the side."""
    Z_W, X_W = float(headland_xy[0]), float(headland_xy[1])
    if not (math.isfinite(Z_W) and math.isfinite(X_W)) or Z_W <= 0:
        raise ShapeError(f"turn_path: the headland must lie ahead (x > 0), found ({Z_W}, {X_W})")
    side = {"left": 1, "right": -1}.get(p.turn, 1 if X_W >= 0 else -1)
    R = radius_m(X_W, Z_W, p.r_min_m)
    OX, OZ = arc_centre(X_W, Z_W, R, side)
    alpha = arc_angle_rad(beta_from_rows(row_heading_rad, side))
    th, e, D, step = row_heading_rad, row_offset_m, p.row_spacing_m, p.path_step_m / 4
    d = np.array([math.cos(th), math.sin(th)])
    nrm = np.array([-math.sin(th), math.cos(th)])
    origin = np.array([0.0, e])

    def to_row(P):
        q = P - origin
        return float(q @ d), float(q @ nrm)

    def from_row(r, q):
        return origin + r * d + q * nrm

    r_h, _ = to_row(np.array([Z_W, X_W]))
    r_entry = r_h - p.entry_m
    zero = np.zeros(2)
    # the paper's arc: from the vehicle's x axis at O's Z_W, sweeping α onto the headland line
    A1 = np.array([OZ, 0.0])
    arc1, E1, h1 = arc(A1, 0.0, R, side, alpha, step)
    r1, q1 = to_row(E1)
    if D - R - side * q1 >= 0:
        parts = [spline_join(zero, 0.0, A1, 0.0, step), arc1]
        S2 = from_row(r1, side * (D - R))
        parts.append(spline_join(E1, h1, S2, h1, step))
        arc2, E2, h2 = arc(S2, h1, R, side, math.pi / 2, step)
        parts.append(arc2)
        # eq. (22)'s arc ends at the headland's depth, so this one ends R back inside the rows
        r_end = min(r_entry, to_row(E2)[0] - p.entry_m)
        parts.append(spline_join(E2, h2, from_row(r_end, side * D), h2, step))
        pattern = "u"
    else:
        # bulb: three arcs of R on the row frame, from lead_m past the row end back to it
        r_s = r_h + p.lead_m
        B0 = from_row(r_s, 0.0)
        if r_s < p.join_min_m:
            B0 = from_row(p.join_min_m, 0.0)
        cos_phi = min(1.0, (D / 2 + R) / (2 * R))
        phi = math.acos(cos_phi)
        parts = [spline_join(zero, 0.0, B0, th, step)]
        a, P, h = arc(B0, th, R, -side, phi, step)
        parts.append(a)
        b, P, h = arc(P, h, R, side, math.pi + 2 * phi, step)
        parts.append(b)
        c, P, h = arc(P, h, R, -side, phi, step)
        parts.append(c)
        parts.append(spline_join(P, h, from_row(r_entry, side * D), th + math.pi, step))
        pattern = "bulb"
    pts = resample(_dedupe(parts), p.path_step_m)
    nxt = from_row(r_h, side * D)
    # O of eqs. (22)-(24) in the vehicle frame: x = Z_W, y = X_W
    return TurnPath(pts, R, (OZ, OX), alpha, side, pattern, (float(nxt[0]), float(nxt[1])),
                    th + math.pi)


def project_path(points_vehicle: np.ndarray, K: np.ndarray, D: np.ndarray, T_vehicle_camera: np.ndarray,
                 width: int, height: int, min_depth_m: float = 0.1) -> np.ndarray:
    """§2.5.2, eqs. (27)-(32): vehicle-frame points (N, 3) -> image pixels (M, 2), M <= N.

    Points behind or too close to the camera, and points whose pinhole image lies far outside the
    image (where a distortion polynomial folds back), are left out; the rest go through
    cv2.projectPoints with the distortion D and are clipped to [0, W−1] × [0, H−1] ("shifted and
    constrained", §2.5.2)."""
    p = np.asarray(points_vehicle, np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ShapeError(f"project_path: expected (N, 3) points, found {p.shape}")
    pc = vehicle_to_camera(p, T_vehicle_camera)                     # eq. (27)
    front = pc[:, 2] > min_depth_m
    pc = pc[front]
    if pc.shape[0] == 0:
        return np.zeros((0, 2))
    u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]                     # eq. (32), pinhole
    v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    near = (u > -0.5 * width) & (u < 1.5 * width) & (v > -0.5 * height) & (v < 1.5 * height)
    pc = pc[near]
    if pc.shape[0] == 0:
        return np.zeros((0, 2))
    uv = project(pc, np.asarray(K, np.float64), np.asarray(D, np.float64))
    uv[:, 0] = np.clip(uv[:, 0], 0, width - 1)
    uv[:, 1] = np.clip(uv[:, 1], 0, height - 1)
    return uv
