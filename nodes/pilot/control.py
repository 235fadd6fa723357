"""Path-following laws: pure pursuit and Stanley, and the vehicle's steer angle for a curvature.

Pure pursuit (Coulter 1992; as Rains et al. 2014 used on the articulated rover of seed 000): drive
the arc that is tangent to the vehicle's heading at the origin and passes through the goal point
(x_g, y_g), at distance L on the path ahead:
    kappa = 2 y_g / L^2,    L^2 = x_g^2 + y_g^2                              (arc through the goal)
with L = clip(L0 + k_v v - k_e |xte|, L_min, L_max) (#8: grows with speed, shrinks with cross-track).

Stanley (Hoffmann, Tomlin, Montemerlo, Thrun, "Autonomous automobile trajectory tracking for
off-road driving", ACC 2007, eq. (1)):
    delta = psi_e + atan(k e / (k_soft + v))
psi_e the heading of the path relative to the vehicle, e the cross-track error at the front axle,
positive when the path is to the left (our xte is + when the vehicle is left of the path, so e = -xte).

Geometry (vehicle frame x forward, y left; angles counter-clockwise +, so + steers left):
  ackermann:    delta = atan(kappa W)                                 (bicycle model, rear axle)
  articulated:  kappa = sin(g) / (l_f + l_r cos(g))   at the rear axle, so
                g = atan(kappa l_r) + asin(kappa l_f / sqrt(1 + kappa^2 l_r^2))
"""
from __future__ import annotations

import math

import numpy as np

from rowpilot.errors import ShapeError


def lookahead_m(speed_mps: float, xte_m: float, params) -> float:
    L = params.lookahead_base_m + params.lookahead_speed_gain_s * abs(speed_mps) \
        - params.lookahead_xte_gain * abs(xte_m)
    return float(min(max(L, params.lookahead_min_m), params.lookahead_max_m))


def goal_on_line(xte_m: float, heading_error_rad: float, L_m: float) -> tuple[float, float]:
    """Goal point (x, y) in the vehicle frame on a straight line at distance L from the vehicle.

    The vehicle is xte_m left of the line, its yaw is heading_error_rad from the line's. When the
    line is farther than L, the goal is the foot of the perpendicular (steer straight at the line).
    """
    d, e = xte_m, heading_error_rad
    s = math.sqrt(max(L_m * L_m - d * d, 0.0))
    # line frame: vehicle at (0, d) heading e, goal at (s, 0); rotate (s, -d) by -e
    c, sn = math.cos(e), math.sin(e)
    return s * c - d * sn, -s * sn - d * c


def goal_on_arc(xte_m: float, heading_error_rad: float, curvature_1pm: float, L_m: float) -> tuple[float, float]:
    """Goal point (x, y) in the vehicle frame at distance L on a line that bends with curvature
    kappa (+ = left) from the foot of the perpendicular: the line near the vehicle as the circle
    tangent to it there (y = kappa s^2 / 2 to second order, solved for |goal - vehicle| = L by
    fixed-point iteration). kappa = 0 is goal_on_line."""
    d, e, k = xte_m, heading_error_rad, curvature_1pm
    if k == 0.0:
        return goal_on_line(d, e, L_m)
    s = math.sqrt(max(L_m * L_m - d * d, 0.0))
    for _ in range(4):
        y = 0.5 * k * s * s
        s = math.sqrt(max(L_m * L_m - (y - d) ** 2, 0.0))
    y = 0.5 * k * s * s
    c, sn = math.cos(e), math.sin(e)
    # line frame: vehicle at (0, d) heading e, goal at (s, y); rotate (s, y - d) by -e
    return s * c + (y - d) * sn, -s * sn + (y - d) * c


def goal_on_path(path_xy: np.ndarray, pose, L_m: float) -> tuple[tuple[float, float], float, int]:
    """Goal point on a polyline at distance L ahead of the vehicle.

    path_xy: (N, 2) ENU metres, N >= 2, in driving order. pose: (x, y, yaw_rad) ENU.
    Returns ((x_goal, y_goal) in the vehicle frame, distance left from the nearest point to the
    path's end (m), index of the nearest segment).
    """
    path_xy = np.asarray(path_xy, float)
    if path_xy.ndim != 2 or path_xy.shape[1] != 2 or len(path_xy) < 2:
        raise ShapeError(f"headland path: expected (N >= 2, 2) points, found {path_xy.shape}")
    p = np.array(pose[:2], float)
    a, b = path_xy[:-1], path_xy[1:]
    ab = b - a
    seg_len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / seg_len2, 0.0, 1.0)
    foot = a + t[:, None] * ab
    i = int(np.argmin(np.hypot(*(foot - p).T)))
    seg_len = np.sqrt(seg_len2)
    remaining = float((1.0 - t[i]) * seg_len[i] + seg_len[i + 1:].sum())
    goal = path_xy[-1]
    # first crossing of the circle |q - p| = L beyond the foot point
    for j in range(i, len(ab)):
        start = foot[i] if j == i else a[j]
        d = b[j] - start
        f = start - p
        A, B, C = d @ d, 2.0 * f @ d, f @ f - L_m * L_m
        if A < 1e-12:
            continue
        disc = B * B - 4.0 * A * C
        if disc < 0.0:
            continue
        u = (-B + math.sqrt(disc)) / (2.0 * A)
        if 0.0 <= u <= 1.0:
            goal = start + u * d
            break
    c, s = math.cos(pose[2]), math.sin(pose[2])
    g = goal - p
    return (float(c * g[0] + s * g[1]), float(-s * g[0] + c * g[1])), remaining, i


def pure_pursuit_curvature(goal_xy) -> float:
    """kappa (1/m, + = left) of the arc tangent to the vehicle's x axis through goal (x, y)."""
    x, y = goal_xy
    L2 = x * x + y * y
    if L2 < 1e-9:
        return 0.0
    return 2.0 * y / L2


def stanley_angle(xte_m: float, heading_error_rad: float, speed_mps: float, params) -> float:
    """Steer angle (rad, + = left), Hoffmann et al. 2007 eq. (1), e taken at the front axle."""
    base = params.wheelbase_m if params.vehicle == "ackermann" else params.front_m
    e_front = -(xte_m + base * math.sin(heading_error_rad))
    return params.stanley_heading_gain * -heading_error_rad + math.atan2(
        params.stanley_gain * e_front, params.stanley_softening_mps + abs(speed_mps))


def steer_for_curvature(kappa: float, params) -> float:
    """Steer (or articulation) angle, rad, for a path curvature kappa (1/m) at the vehicle origin."""
    if params.vehicle == "ackermann":
        return math.atan(kappa * params.wheelbase_m)
    if params.vehicle == "articulated":
        lf, lr = params.front_m, params.rear_m
        r = math.sqrt(1.0 + (kappa * lr) ** 2)
        return math.atan(kappa * lr) + math.asin(max(-1.0, min(1.0, kappa * lf / r)))
    raise ValueError(f"pilot vehicle: expected 'ackermann' or 'articulated', found {params.vehicle!r}")


def curvature_for_steer(angle_rad: float, params) -> float:
    """The inverse of steer_for_curvature (what the fuser's process model takes as input)."""
    if params.vehicle == "ackermann":
        return math.tan(angle_rad) / params.wheelbase_m
    if params.vehicle == "articulated":
        return math.sin(angle_rad) / (params.front_m + params.rear_m * math.cos(angle_rad))
    raise ValueError(f"pilot vehicle: expected 'ackermann' or 'articulated', found {params.vehicle!r}")
