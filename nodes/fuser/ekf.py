"""The fuser's extended Kalman filter: predict, and one update per kind of measurement.

Functional, on a frozen `Estimate` (x, P, time): every call hands back a new one, so a test or a
replay can start from any state. The covariance arithmetic is filterpy's (`filterpy.kalman.predict`
for F P F' + Q, `filterpy.kalman.update` for the gain and the Joseph-form covariance update). filterpy's
functional update is linear (y = z - H x); an EKF update is the same call on the linearised
measurement z_lin = H x + r, with r = z - h(x) the (angle-wrapped) innovation, which gives exactly
y = r.

Gating (#8: vision "gated by their confidence and by Mahalanobis distance"): an update is refused
when the squared Mahalanobis distance r' S^-1 r of its innovation exceeds the chi-square quantile
`gate_prob` for its dimension; the refusal is returned, never silent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from scipy.stats import chi2

from rowpilot.errors import ShapeError
from rowpilot.nodes.fuser import model
from rowpilot.nodes.fuser.model import NX


@dataclass(frozen=True)
class Estimate:
    """x: (11,) state (see model.py), P: (11, 11) covariance, stamp_ns: the time they refer to."""

    x: np.ndarray
    P: np.ndarray
    stamp_ns: int

    @staticmethod
    def initial(px, py, psi, stamp_ns, sigma_pos_m, sigma_psi_rad=np.pi, v=0.0, sigma_v=1.0,
                sigma_w=0.2, b_rows=0.0, b_edge=0.0, sigma_b=1.0, sigma_g=0.0, sigma_wr=0.1,
                sigma_ar=0.01) -> "Estimate":
        """From a first fix z = p + g + white: p = z with variance sigma_pos_m^2 (the white part)
        + sigma_g^2, the GNSS error g = 0 with variance sigma_g^2, and cov(p, g) = -sigma_g^2; the
        rows' wander and angle 0 with their priors sigma_wr, sigma_ar."""
        x = np.array([px, py, model.wrap(psi), v, 0.0, b_rows, b_edge, 0.0, 0.0, 0.0, 0.0], float)
        sp2 = sigma_pos_m**2 + sigma_g**2
        P = np.diag([sp2, sp2, sigma_psi_rad**2, sigma_v**2, sigma_w**2, sigma_b**2, sigma_b**2,
                     sigma_g**2, sigma_g**2, sigma_wr**2, sigma_ar**2])
        P[model.PX, model.G_E] = P[model.G_E, model.PX] = -sigma_g**2
        P[model.PY, model.G_N] = P[model.G_N, model.PY] = -sigma_g**2
        return Estimate(x, P, int(stamp_ns))


@dataclass(frozen=True)
class UpdateResult:
    """What one update did: accepted or refused, with the innovation and its Mahalanobis distance."""

    accepted: bool
    innovation: np.ndarray
    mahalanobis2: float
    gate: float
    reason: str = ""
    S: np.ndarray | None = None  # (m, m) innovation covariance H P H' + R the gate used


_gate_cache: dict[tuple[float, int], float] = {}


def chi2_gate(prob: float, dof: int) -> float:
    key = (prob, dof)
    if key not in _gate_cache:
        _gate_cache[key] = float(chi2.ppf(prob, dof)) if prob < 1.0 else float("inf")
    return _gate_cache[key]


def rows_model(params):
    """(L_w m, L_a m, sigma_a rad) of the followed line's wander and angle with follow "rows" or
    "edge", else None."""
    if getattr(params, "follow", "line") not in ("rows", "edge"):
        return None
    return (params.rows_wander_length_m, params.rows_angle_length_m, params.rows_angle_sigma_rad)


def wander_sigma_m(params) -> float:
    """Stationary 1-sigma of the rows' wander w_rows: an OU angle (sigma_a, L_a) integrated with
    the leak L_w, sigma_a L_w sqrt(L_a / (L_a + L_w))."""
    la, lw = params.rows_angle_length_m, params.rows_wander_length_m
    return float(params.rows_angle_sigma_rad * lw * np.sqrt(la / (la + lw)))


def predict(est: Estimate, stamp_ns: int, u, params, sigma_g: float = 0.0, tau_g: float = np.inf) -> Estimate:
    """Propagate to stamp_ns (never backwards: an older stamp returns est unchanged).

    u: (2,) [v_cmd_mps, kappa_cmd_1pm] or None. params: FuserParams (tau_*, q_*, max_step_s).
    sigma_g, tau_g: the GNSS error process of the current fix quality (model.py).
    """
    dt_total = (int(stamp_ns) - est.stamp_ns) * 1e-9
    if dt_total <= 0.0:
        return est
    n = max(1, int(np.ceil(dt_total / params.max_step_s)))
    dt = dt_total / n
    x, P = est.x, est.P
    rows = rows_model(params)
    Q = model.Q_matrix(dt, params.q_position_m2ps, params.q_yaw_rad2ps, params.q_accel_m2ps3,
                       params.q_yaw_accel_rad2ps3, params.q_vision_offset_m2ps, sigma_g, tau_g,
                       rows, float(x[model.V]))
    rows_f = None if rows is None else rows[:2]
    for _ in range(n):
        tau_f = getattr(params, "tau_yaw_rate_free_s", np.inf)
        Fm = model.F_jacobian(x, u, dt, params.tau_speed_s, params.tau_yaw_rate_s, tau_g, rows_f, tau_f)
        x_new = model.f(x, u, dt, params.tau_speed_s, params.tau_yaw_rate_s, tau_g, rows_f, tau_f)
        _, P = kf_predict(x, P, Fm, Q)
        x = x_new
    x = x.copy()
    x[model.PSI] = model.wrap(x[model.PSI])
    return Estimate(x, 0.5 * (P + P.T), int(stamp_ns))


def update(est: Estimate, z, h, H, R, angle_rows=(), gate_prob: float = 1.0) -> tuple[Estimate, UpdateResult]:
    """Generic EKF update. z: (m,), h: (m,) = h(x), H: (m, 11), R: (m, m); angle_rows: indices of z
    that are angles (their innovation is wrapped). Returns (new estimate, UpdateResult)."""
    z = np.atleast_1d(np.asarray(z, float))
    h = np.atleast_1d(np.asarray(h, float))
    m = z.shape[0]
    if h.shape != (m,) or H.shape != (m, NX) or R.shape != (m, m):
        raise ShapeError(f"EKF update: z {z.shape}, h(x) {h.shape}, H {H.shape}, R {R.shape}; "
                         f"expected ({m},), ({m},), ({m}, {NX}), ({m}, {m})")
    r = z - h
    for i in angle_rows:
        r[i] = model.wrap(r[i])
    S = H @ est.P @ H.T + R
    d2 = float(r @ np.linalg.solve(S, r))
    gate = chi2_gate(gate_prob, m)
    if not np.isfinite(d2) or d2 > gate:
        return est, UpdateResult(False, r, d2, gate, "mahalanobis", S)
    z_lin = H @ est.x + r
    x, P = kf_update(est.x, est.P, z_lin, R, H)
    x = np.asarray(x, float).reshape(NX).copy()
    x[model.PSI] = model.wrap(x[model.PSI])
    return replace(est, x=x, P=0.5 * (P + P.T)), UpdateResult(True, r, d2, gate, S=S)


def update_gnss(est: Estimate, p_antenna_xy, sigma_xy, lever_xy, gate_prob=1.0):
    """Antenna position (2,) in ENU with 1-sigma (2,) east/north (or a (2, 2) covariance)."""
    sigma = np.asarray(sigma_xy, float)
    R = sigma if sigma.shape == (2, 2) else np.diag(sigma**2)
    return update(est, p_antenna_xy, model.h_gnss(est.x, lever_xy), model.H_gnss(est.x, lever_xy), R,
                  gate_prob=gate_prob)


def update_yaw(est: Estimate, yaw_rad, sigma_rad, gate_prob=1.0):
    """Heading (HDT) or course over ground, ENU yaw in rad."""
    return update(est, [yaw_rad], model.h_yaw(est.x), model.H_yaw(est.x), np.array([[sigma_rad**2]]),
                  angle_rows=(0,), gate_prob=gate_prob)


def update_speed(est: Estimate, speed_mps, sigma_mps, gate_prob=1.0):
    return update(est, [speed_mps], model.h_speed(est.x), model.H_speed(est.x),
                  np.array([[sigma_mps**2]]), gate_prob=gate_prob)


def update_line(est: Estimate, y0_m, phi_rad, sigma_y_m, sigma_phi_rad, line_xy, line_yaw, bias_index,
                gate_prob, rows=False, seen_x_m=0.0):
    """A line seen by the camera, [y0_m, phi_rad] in the vehicle frame (see model.h_line), against
    the guidance line (line_xy (2,), line_yaw) in ENU shifted by the offset state x[bias_index]
    (rows=True: and by the rows' wander and angle, follow "rows").

    seen_x_m: where ahead the camera saw the line. The lateral offset is compared there,
    y0 + tan(phi) seen_x_m, with sigma_y_m, and independently the angle with sigma_phi_rad: a line
    seen 1.2 m ahead is known to a few cm there, while its offset at the axle also carries
    1.2 m x its angle's error. (At seen_x_m = 0: the axle.)"""
    R = np.diag([sigma_y_m**2, sigma_phi_rad**2])
    h = model.h_line(est.x, line_xy, line_yaw, bias_index, rows)
    H = model.H_line(est.x, line_xy, line_yaw, bias_index, rows)
    z = [y0_m, phi_rad]
    if seen_x_m:
        z = [y0_m + math.tan(phi_rad) * seen_x_m, phi_rad]
        H = np.vstack([H[0] + seen_x_m / math.cos(h[1]) ** 2 * H[1], H[1]])
        h = np.array([h[0] + math.tan(h[1]) * seen_x_m, h[1]])
    return update(est, z, h, H, R, angle_rows=(1,), gate_prob=gate_prob)
