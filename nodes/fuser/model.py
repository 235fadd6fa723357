"""Process and measurement models of the fuser's EKF, each with its analytic Jacobian.

State x (11,): [px_m, py_m, psi_rad, v_mps, omega_radps, b_rows_m, b_edge_m, g_east_m, g_north_m,
w_rows_m, a_rows_rad]:
* the pose, speed and yaw rate of the vehicle-frame origin in the local tangent plane (ENU, psi
  from east counter-clockwise);
* per vision source, the lateral offset (m, + = left) of the line that source sees from the
  guidance line (rows planted off the AB line, a first pass that was not centred, the crop edge's
  distance from the line); constant up to a slow random walk, learned while RTK holds the position,
  they carry the vehicle through an RTK outage on vision;
* the GNSS position error (m, east and north): a first-order Gauss-Markov process whose sigma and
  time constant depend on the fix quality (receiver errors are correlated over seconds in RTK and
  over minutes single-point; treating them as white makes the filter believe an average of biased
  fixes). Re-initialised whenever the fix quality changes, since a new solution has a new error;
* follow "rows" or "edge" only (FuserParams.follow; with "edge" the same two states are the crop
  edge's wander and angle, the followed source's line being the edge's): the crop rows' wander about their constant offset b_rows,
  w_rows (m, + = left), and their angle to the guidance line, a_rows (rad, counter-clockwise, both
  as driven): the row centre is the guidance line shifted by b_rows + w_rows and turned by a_rows.
  a_rows is a first-order Gauss-Markov process in distance driven (sigma `rows_angle_sigma_rad`,
  correlation length `rows_angle_length_m`), w_rows its leaky integral (it fades back to 0 over
  `rows_wander_length_m` driven without vision: the rows then blend into the guidance line with the
  constant offset b_rows, carried on). With follow "line" both stay 0 and nothing depends on them
  (their variance is an inert prior). Input u (2,): [v_cmd_mps, kappa_cmd_1pm],
the commanded speed and path curvature (from the pilot's steering command), or None.

Process (one step of dt seconds; midpoint rule for the pose, exact first-order lags for v and omega):
    psi_m  = psi + omega dt / 2
    px'    = px + v dt cos(psi_m)
    py'    = py + v dt sin(psi_m)
    psi'   = psi + omega dt
    v'     = v + (1 - a_v) (v_cmd - v),                a_v = exp(-dt / tau_v)
    omega' = omega + (1 - a_w) (v kappa_cmd - omega),  a_w = exp(-dt / tau_w)
    b'     = b
    g'     = a_g g,                                    a_g = exp(-dt / tau_g)
    w'     = a_wr w + v dt a,  a' = a_a a              a_wr = exp(-|v| dt / L_w), a_a = exp(-|v| dt / L_a)
                                                       (follow "rows"; otherwise w' = w, a' = a)
Without an input v' = v and omega' = a_f omega, a_f = exp(-dt / tau_f): constant speed, and a yaw
rate that relaxes to 0 (straight driving, the rows' case) over tau_f = tau_yaw_rate_free_s
(inf: constant yaw rate, the first sessions' model).

Every Jacobian here is checked against central finite differences in tests/nodes/fuser/test_model.py.
"""
from __future__ import annotations

import numpy as np

NX = 11
PX, PY, PSI, V, OMEGA, B_ROWS, B_EDGE, G_E, G_N, W_ROWS, A_ROWS = range(NX)
NX_LINE = 9  # the states follow "line" uses (W_ROWS, A_ROWS are inert there)
NV = 5  # the vehicle part: x[:NV]


def wrap(a):
    """Angle(s) to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2.0 * np.pi)


def f(x, u, dt, tau_v, tau_w, tau_g=np.inf, rows=None, tau_f=np.inf):
    """Process model: x (11,), u (2,) or None, dt s, rows: (L_w m, L_a m) with follow "rows", else
    None; tau_f: the yaw rate's relaxation without an input -> x' (11,)."""
    px, py, psi, v, w = x[:NV]
    psi_m = psi + 0.5 * w * dt
    a_g = np.exp(-dt / tau_g)
    out = np.array([px + v * dt * np.cos(psi_m), py + v * dt * np.sin(psi_m), psi + w * dt, v, w,
                    x[B_ROWS], x[B_EDGE], a_g * x[G_E], a_g * x[G_N], x[W_ROWS], x[A_ROWS]])
    if rows is not None:
        a_wr, a_a = np.exp(-abs(v) * dt / rows[0]), np.exp(-abs(v) * dt / rows[1])
        out[W_ROWS] = a_wr * x[W_ROWS] + v * dt * x[A_ROWS]
        out[A_ROWS] = a_a * x[A_ROWS]
    if u is not None:
        v_cmd, kappa = u
        gv = 1.0 - np.exp(-dt / tau_v)
        gw = 1.0 - np.exp(-dt / tau_w)
        out[V] = v + gv * (v_cmd - v)
        out[OMEGA] = w + gw * (v * kappa - w)
    else:
        out[OMEGA] = np.exp(-dt / tau_f) * w
    return out


def F_jacobian(x, u, dt, tau_v, tau_w, tau_g=np.inf, rows=None, tau_f=np.inf):
    """d f / d x, (11, 11)."""
    _, _, psi, v, w = x[:NV]
    psi_m = psi + 0.5 * w * dt
    c, s = np.cos(psi_m), np.sin(psi_m)
    J = np.eye(NX)
    J[G_E, G_E] = J[G_N, G_N] = np.exp(-dt / tau_g)
    J[PX, PSI] = -v * dt * s
    J[PX, V] = dt * c
    J[PX, OMEGA] = -v * dt * s * 0.5 * dt
    J[PY, PSI] = v * dt * c
    J[PY, V] = dt * s
    J[PY, OMEGA] = v * dt * c * 0.5 * dt
    J[PSI, OMEGA] = dt
    if rows is not None:
        sv = np.sign(v)
        a_wr, a_a = np.exp(-abs(v) * dt / rows[0]), np.exp(-abs(v) * dt / rows[1])
        J[W_ROWS, W_ROWS] = a_wr
        J[W_ROWS, A_ROWS] = v * dt
        J[W_ROWS, V] = -sv * dt / rows[0] * a_wr * x[W_ROWS] + dt * x[A_ROWS]
        J[A_ROWS, A_ROWS] = a_a
        J[A_ROWS, V] = -sv * dt / rows[1] * a_a * x[A_ROWS]
    if u is not None:
        _, kappa = u
        gv = 1.0 - np.exp(-dt / tau_v)
        gw = 1.0 - np.exp(-dt / tau_w)
        J[V, V] = 1.0 - gv
        J[OMEGA, V] = gw * kappa
        J[OMEGA, OMEGA] = 1.0 - gw
    else:
        J[OMEGA, OMEGA] = np.exp(-dt / tau_f)
    return J


def Q_matrix(dt, q_pos, q_yaw, q_acc, q_yaw_acc, q_bias, sigma_g=0.0, tau_g=np.inf, rows=None, speed_mps=0.0):
    """Process noise of one step, (11, 11): random walks (variances per second x dt) on the vehicle
    and the vision offsets; for the Gauss-Markov GNSS error, sigma_g^2 (1 - a_g^2); with follow
    "rows" (rows = (L_w m, L_a m, sigma_a rad)), the row angle's sigma_a^2 (1 - a_a^2) over the
    distance |speed_mps| dt."""
    g = sigma_g**2 * (1.0 - np.exp(-2.0 * dt / tau_g))
    qa = 0.0 if rows is None else rows[2] ** 2 * (1.0 - np.exp(-2.0 * abs(speed_mps) * dt / rows[1]))
    return np.diag([q_pos * dt, q_pos * dt, q_yaw * dt, q_acc * dt, q_yaw_acc * dt, q_bias * dt,
                    q_bias * dt, g, g, 0.0, qa])


# --- measurements -------------------------------------------------------------------------------


def h_gnss(x, lever_xy):
    """Reported antenna position (2,) in ENU: p + R(psi) a + g, with a = lever_xy (2,) in the
    vehicle frame and g the receiver's correlated error."""
    c, s = np.cos(x[PSI]), np.sin(x[PSI])
    ax, ay = lever_xy
    return np.array([x[PX] + c * ax - s * ay + x[G_E], x[PY] + s * ax + c * ay + x[G_N]])


def H_gnss(x, lever_xy):
    """d h_gnss / d x, (2, 11)."""
    c, s = np.cos(x[PSI]), np.sin(x[PSI])
    ax, ay = lever_xy
    J = np.zeros((2, NX))
    J[0, PX] = J[0, G_E] = 1.0
    J[1, PY] = J[1, G_N] = 1.0
    J[0, PSI] = -s * ax - c * ay
    J[1, PSI] = c * ax - s * ay
    return J


def h_yaw(x):
    """Heading (HDT, or course over ground when driving forward), (1,)."""
    return np.array([x[PSI]])


def H_yaw(x):
    J = np.zeros((1, NX))
    J[0, PSI] = 1.0
    return J


def h_speed(x):
    """Speed over ground, (1,) (forward driving: |v| = v)."""
    return np.array([x[V]])


def H_speed(x):
    J = np.zeros((1, NX))
    J[0, V] = 1.0
    return J


def cross_track(x, line_xy, line_yaw):
    """Signed distance (m) of the vehicle from the line through line_xy (2,) with direction line_yaw;
    positive when the vehicle is to the left of the line."""
    ct, st = np.cos(line_yaw), np.sin(line_yaw)
    return -(x[PX] - line_xy[0]) * st + (x[PY] - line_xy[1]) * ct


def _wanders(rows, bias_index) -> bool:
    """Whether the source at bias_index carries the wander and angle states: rows=True is the rows
    source (follow "rows"), an int the bias index of the followed source (B_ROWS or B_EDGE)."""
    if rows is True:
        return bias_index == B_ROWS
    return rows is not False and rows is not None and bias_index == rows


def _row_offset(x, bias_index, rows):
    """(offset m, angle rad) of the line a source sees from the guidance line: (b, 0), or for the
    followed source (follow "rows" / "edge", see _wanders) (b + w_rows, a_rows)."""
    if _wanders(rows, bias_index):
        return x[bias_index] + x[W_ROWS], x[A_ROWS]
    return x[bias_index], 0.0


def h_line(x, line_xy, line_yaw, bias_index, rows=False):
    """The line a camera sees in the vehicle frame, (2,): [y0_m, phi_rad] = the lateral position (y
    left) where the line crosses the vehicle's x axis, and its direction relative to the vehicle's x
    axis. The line is the guidance line shifted by x[bias_index] to the left (and, rows=True for the
    rows source, by w_rows more and turned by a_rows, where the vehicle is):
        d   = cross_track(x) - b        phi = line_yaw + a - psi        y0 = -d cos(a) / cos(phi)
    (a = 0: the line parallel to the guidance line)."""
    b, a = _row_offset(x, bias_index, rows)
    d = cross_track(x, line_xy, line_yaw) - b
    phi = wrap(line_yaw + a - x[PSI])
    return np.array([-d * np.cos(a) / np.cos(phi), phi])


def H_line(x, line_xy, line_yaw, bias_index, rows=False):
    """d h_line / d x, (2, 11)."""
    ct, st = np.cos(line_yaw), np.sin(line_yaw)
    b, a = _row_offset(x, bias_index, rows)
    d = cross_track(x, line_xy, line_yaw) - b
    phi = line_yaw + a - x[PSI]
    cp, sp = np.cos(phi), np.sin(phi)
    ca, sa = np.cos(a), np.sin(a)
    J = np.zeros((2, NX))
    # y0 = -d cos(a) / cos(phi);  dd/dpx = -st, dd/dpy = ct, dd/db = -1;  dphi/dpsi = -1, dphi/da = 1
    J[0, PX] = st * ca / cp
    J[0, PY] = -ct * ca / cp
    J[0, bias_index] = ca / cp
    J[0, PSI] = d * ca * sp / (cp * cp)  # d/dpsi of -d ca / cos(phi) = -d ca sin(phi)/cos^2(phi) * dphi/dpsi
    J[1, PSI] = -1.0
    if _wanders(rows, bias_index):
        J[0, W_ROWS] = ca / cp
        J[0, A_ROWS] = d * sa / cp - d * ca * sp / (cp * cp)
        J[1, A_ROWS] = 1.0
    return J
