"""The fuser's step functions: GNSS fixes, vision lines and steering commands into one Estimate.

State is a frozen `FuserState` passed in and handed back (`st, results = on_gnss(st, obs, params)`).
Inputs are small plain dataclasses (`GnssObs`, `LineObs`, `CommandObs`); node.py and the guidance
evaluation fill them from the bus messages (`gnss/fix`, `rows`, `edge`, `steer/cmd`).

Readings of issue #8 and departures:
* Measurements are never re-ordered. A vision line older than the filter's time (camera latency)
  is moved into the current vehicle frame along the estimated speed and yaw rate (`_shift_to`)
  before the update: uncompensated, 0.1 s of latency inside the loop set the rover weaving by
  +-9 cm through an RTK outage in `rowpilot eval guidance`. GNSS fixes are applied at their stamp.
* Heading: HDT when the fix has it; course over ground only above `cog_min_speed_mps`, with
  sigma = max(floor, sigma_sog / speed). Until either arrives, the yaw is initialised from the
  guidance line (a rover parked at the start of a row faces along it; `initial_yaw_from_line`,
  `sigma_initial_yaw_rad`) or, with no line, from the displacement between two fixes 0.5 m apart.
* Vision: a rows (or edge) measurement is the line the camera sees; it is associated with the
  row of the guidance line whose predicted image is nearest to it (the rows, and the passes along
  a crop edge, repeat every `row_spacing_m`), and compared through the offset state of its source
  (model.py), so rows planted off the AB line do not fight GNSS.
* GNSS errors are correlated in time (model.py's Gauss-Markov error state, per fix quality); the
  fix's sigma (GST, else the quality table) is split into a white and a correlated part.
* A GNSS fix the gate refuses `gnss_reset_after` times in a row re-initialises the position (the
  filter had diverged, or the receiver jumped to a new fix): a long RTK outage must not lock out
  the return of RTK.
* Which row is followed, and the line published to the pilot: follow.py.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rowpilot.errors import ConfigError
from rowpilot.geodesy import Datum
from rowpilot.messages.gnss import QUALITIES
from rowpilot.nodes.fuser import adaptive, ekf, follow, model
from rowpilot.nodes.fuser.guidance import GuidanceLine, fit_first_pass
from rowpilot.nodes.fuser.params import FuserParams
from rowpilot.nodes.fuser.state import CommandObs, FuserState, GnssObs, LineObs, counted, used_at  # noqa: F401 (fuser.GnssObs ...: the API)
AIDS = ("hdt", "cog", "sog")  # the receiver's 1-D measurements with adapted noise (gnss_aid_noise)


def empty(params: FuserParams) -> FuserState:
    """A fuser with no estimate; the datum and the AB line from params where they are given."""
    datum = None
    if not math.isnan(params.datum_lat_deg):
        alt = 0.0 if math.isnan(params.datum_alt_m) else params.datum_alt_m
        datum = Datum(params.datum_lat_deg, params.datum_lon_deg, alt)
    st = FuserState(datum=datum)
    if params.guidance == "ab":
        missing = [k for k in ("ab_a_lat_deg", "ab_a_lon_deg", "ab_b_lat_deg", "ab_b_lon_deg")
                   if math.isnan(getattr(params, k))]
        if missing:
            raise ConfigError("graph", None, f"fuser.params.{missing[0]}",
                              f"guidance 'ab' needs {', '.join(missing)}; found none (nan)")
        if datum is None:
            datum = Datum(params.ab_a_lat_deg, params.ab_a_lon_deg, 0.0)
        a = datum.to_enu(params.ab_a_lat_deg, params.ab_a_lon_deg)[:2]
        b = datum.to_enu(params.ab_b_lat_deg, params.ab_b_lon_deg)[:2]
        st = replace(st, datum=datum, line=GuidanceLine.from_points(a, b, params.row_spacing_m, "ab"))
    elif params.guidance not in ("first-pass", "map"):
        raise ConfigError("graph", None, "fuser.params.guidance",
                          f"expected 'ab', 'first-pass' or 'map', found {params.guidance!r}")
    return st


def with_line(st: FuserState, line: GuidanceLine) -> FuserState:
    return replace(st, line=line)


def gnss_error_model(obs: GnssObs, params: FuserParams):
    """(white 1-sigma (2,) east/north, correlated-error sigma (m), its time constant (s)), or None
    for a fix with no position. The total sigma (GST, else the quality table) is split:
    white = w sigma, correlated = sqrt(1 - w^2) sigma, w = gnss_white_fraction."""
    sigma = sigma_for_fix(obs, params)
    if sigma is None:
        return None
    tau = {"single": params.tau_single_s, "dgps": params.tau_dgps_s, "rtk-float": params.tau_rtk_float_s,
           "rtk-fixed": params.tau_rtk_fixed_s, "dead-reckoning": params.tau_dead_reckoning_s}[obs.quality]
    w = params.gnss_white_fraction
    white = np.maximum(w * sigma, params.sigma_floor_m)
    return white, float(math.sqrt(max(1.0 - w * w, 0.0)) * sigma.max()), float(tau)


def sigma_for_fix(obs: GnssObs, params: FuserParams) -> np.ndarray | None:
    """East/north total 1-sigma (2,) of a fix: GST where present, else from the quality table."""
    if obs.sigma_east_m is not None and obs.sigma_north_m is not None \
            and math.isfinite(obs.sigma_east_m) and math.isfinite(obs.sigma_north_m):
        s = np.array([obs.sigma_east_m, obs.sigma_north_m], float)
    else:
        table = {"single": params.sigma_single_m, "dgps": params.sigma_dgps_m,
                 "rtk-float": params.sigma_rtk_float_m, "rtk-fixed": params.sigma_rtk_fixed_m,
                 "dead-reckoning": params.sigma_dead_reckoning_m}
        if obs.quality not in table:
            return None
        s = np.full(2, table[obs.quality])
    return np.maximum(s, params.sigma_floor_m)


def _u(st: FuserState, stamp_ns: int, params: FuserParams):
    c = st.command
    if c is None or (stamp_ns - c.stamp_ns) * 1e-9 > params.command_timeout_s:
        return None
    return np.array([c.speed_mps, c.curvature_1pm])


def at(st: FuserState, stamp_ns: int, params: FuserParams) -> FuserState:
    """The state predicted forward to stamp_ns (unchanged if it is older than the estimate)."""
    if st.est is None or stamp_ns <= st.est.stamp_ns:
        return st
    return replace(st, est=ekf.predict(st.est, stamp_ns, _u(st, stamp_ns, params), _predict_params(st, params),
                                       *st.gnss_error))


_ROWS_HELD: dict = {}


def _predict_params(st: FuserState, params: FuserParams) -> FuserParams:
    """The params the prediction runs with: during a headland turn (the pilot's latest command in
    mode "headland") the rows' wander and angle are held (predicted as with follow "line": inert).
    There are no rows in the headland, and the rover comes back to the row end it left: driven
    round the 45 m bulb turn, the wander faded to nothing (as it should in the rows without
    vision); in a recorded short mission the offset was then 10 cm off the true rows when the rover
    came back into them (-22.8 cm against -11.3), held it stays at the row end's (-12.7)."""
    if st.command is None or st.command.mode != "headland" or params.follow == "line":
        return params
    held = _ROWS_HELD.get(id(params))
    if held is None or held[0] is not params:
        held = _ROWS_HELD[id(params)] = (params, replace(params, follow="line"))
    return held[1]


def on_command(st: FuserState, cmd: CommandObs, params: FuserParams) -> FuserState:
    """A steering command: predict up to it with the old one, then use it as the model's input.
    A command whose turn count has gone up since the last one ends a headland turn (`follow.end_turn`)."""
    st = at(st, cmd.stamp_ns, params)
    if cmd.turns is not None:
        if st.turns_seen is not None and cmd.turns > st.turns_seen:
            st = follow.end_turn(st, params)
        st = replace(st, turns_seen=cmd.turns)
    return follow.advance_follow(replace(st, command=cmd), params)


def on_gnss(st: FuserState, obs: GnssObs, params: FuserParams) -> tuple[FuserState, list]:
    """Apply one GNSS epoch. Returns (state, [(name, UpdateResult), ...])."""
    results: list = []
    if obs.quality not in QUALITIES:  # bad input is counted, never fatal
        return replace(st, counters=counted(st, "gnss_bad_quality")), results
    em = gnss_error_model(obs, params)
    if em is None or not (math.isfinite(obs.lat_deg) and math.isfinite(obs.lon_deg)):
        return replace(st, counters=counted(st, "gnss_no_fix")), results
    if not (abs(obs.lat_deg) <= 90.0 and abs(obs.lon_deg) <= 180.0):  # never a datum nor a start (issue 20)
        return replace(st, counters=counted(st, "gnss_implausible")), results
    sigma, sigma_g, tau_g = em
    datum = st.datum or Datum(obs.lat_deg, obs.lon_deg, obs.alt_m if obs.alt_m is not None else 0.0)
    if st.est is not None:
        st = at(st, obs.stamp_ns, params)  # with the error process of the quality in force until now
        if obs.quality != st.gnss_quality:
            # a new solution has a new error: forget the old one
            P = st.est.P.copy()
            x = st.est.x.copy()
            g = [model.G_E, model.G_N]
            x[g] = 0.0
            P[g, :] = 0.0
            P[:, g] = 0.0
            P[g, g] = sigma_g**2
            windows = {k: v for k, v in st.noise_windows.items() if k not in AIDS}  # a new solution, new noise
            st = replace(st, est=replace(st.est, x=x, P=P), noise_windows=windows,
                         counters=counted(st, "gnss_quality_changes"))
    st = replace(st, datum=datum, gnss_quality=obs.quality, gnss_error=(sigma_g, tau_g))
    marks = follow.follow_marks(st, params)  # follow "rows": the shift this epoch's corrections share is carried
    e, n, _ = datum.to_enu(obs.lat_deg, obs.lon_deg)
    z = np.array([float(e), float(n)])
    lever = (params.antenna_x_m, params.antenna_y_m)
    yaw_obs = _yaw_observation(obs, params)
    if st.est is None:
        psi0, spsi, known = 0.0, math.pi, False
        if yaw_obs is not None:
            (psi0, spsi), known = yaw_obs, True
        elif st.line is not None and params.initial_yaw_from_line:
            # parked at a row start, aligned with the rows: the line's direction, loosely
            _, psi0 = st.line.tangent(z)
            spsi, known = params.sigma_initial_yaw_rad, True
        est = ekf.Estimate.initial(z[0], z[1], psi0, obs.stamp_ns, float(sigma.max()), spsi,
                                   v=obs.speed_mps or 0.0, sigma_b=params.sigma_vision_offset_m,
                                   b_edge=params.edge_offset_m, sigma_g=sigma_g,
                                   sigma_wr=ekf.wander_sigma_m(params), sigma_ar=params.rows_angle_sigma_rad)
        est = replace(est, x=_lever_corrected(est.x, z, lever))
        st = replace(st, est=est, last_fix_xy=(z[0], z[1]), yaw_known=known,
                     used=used_at(st, f"gnss:{obs.quality}", obs.stamp_ns))
        return st, results
    est, res = ekf.update_gnss(st.est, z, sigma, lever, params.gnss_gate_prob)
    results.append(("gnss", res))
    if res.accepted:
        st = replace(st, est=est, gnss_rejects=0, used=used_at(st, f"gnss:{obs.quality}", obs.stamp_ns))
    else:
        rejects = st.gnss_rejects + 1
        refused_from = st.gnss_refused_from if rejects > 1 and st.gnss_refused_from else (z[0], z[1], obs.stamp_ns)
        st = replace(st, gnss_rejects=rejects, gnss_refused_from=refused_from, counters=counted(st, "gnss_gated"))
        if rejects >= params.gnss_reset_after:
            x = _lever_corrected(st.est.x.copy(), z, lever)
            x[[model.G_E, model.G_N]] = 0.0
            P = st.est.P.copy()
            # the motion is wrong too (a rover that set off from a stop with no speed or course in
            # its fixes: every fix refused, the position reset and refused again, 63 times on the
            # UGA track): speed and yaw from the refused run's displacement, yaw rate from its prior
            x, P = _motion_from_refused(x, P, refused_from, z, obs.stamp_ns, float(sigma.max()))
            if yaw_obs is not None:  # the receiver's own heading beats the displacement's
                x, P = _yaw_set(x, P, *yaw_obs)
            idx = [0, 1, model.G_E, model.G_N]
            P[idx, :] = 0.0
            P[:, idx] = 0.0
            P[0, 0], P[1, 1] = sigma**2 + sigma_g**2
            P[model.G_E, model.G_E] = P[model.G_N, model.G_N] = sigma_g**2
            P[0, model.G_E] = P[model.G_E, 0] = P[1, model.G_N] = P[model.G_N, 1] = -sigma_g**2
            st = replace(st, est=replace(st.est, x=x, P=P), gnss_rejects=0,
                         counters=counted(st, "gnss_resets"))
    # yaw: HDT / COG, or from displacement until one of them has been seen
    if yaw_obs is not None:
        name = "hdt" if obs.heading_rad is not None else "cog"
        if not st.yaw_known:
            x, P = _yaw_set(st.est.x.copy(), st.est.P.copy(), *yaw_obs)
            st = replace(st, est=replace(st.est, x=x, P=P), yaw_known=True, used=used_at(st, name, obs.stamp_ns))
        else:
            st, est, res = _aid_update(st, name, ekf.update_yaw, yaw_obs[0], yaw_obs[1], params)
            results.append((name, res))
            if res.accepted:
                st = replace(st, est=est, yaw_rejects=0, used=used_at(st, name, obs.stamp_ns))
            elif st.yaw_rejects + 1 >= params.gnss_reset_after:
                # the receiver has said another heading gnss_reset_after times running: the yaw is
                # what is wrong (a prediction held too sure through a gap with no command, the
                # vehicle turned meanwhile), as the position reset above does for the fix
                x, P = _yaw_set(st.est.x.copy(), st.est.P.copy(), *yaw_obs)
                st = replace(st, est=replace(st.est, x=x, P=P), yaw_rejects=0,
                             counters=counted(st, "yaw_resets"), used=used_at(st, name, obs.stamp_ns))
            else:
                st = replace(st, yaw_rejects=st.yaw_rejects + 1)
    elif not st.yaw_known and st.last_fix_xy is not None:
        d = z - np.asarray(st.last_fix_xy)
        if np.hypot(*d) >= max(0.5, 4.0 * float(sigma.max())):
            x = st.est.x.copy()
            x[model.PSI] = math.atan2(d[1], d[0])
            P = st.est.P.copy()
            P[model.PSI, :] = 0.0
            P[:, model.PSI] = 0.0
            P[model.PSI, model.PSI] = (2.0 * float(sigma.max()) / np.hypot(*d)) ** 2 + 0.01
            st = replace(st, est=replace(st.est, x=x, P=P), yaw_known=True)
    if not st.yaw_known and st.last_fix_xy is None:
        st = replace(st, last_fix_xy=(z[0], z[1]))
    if obs.speed_mps is not None and math.isfinite(obs.speed_mps):
        st, est, res = _aid_update(st, "sog", ekf.update_speed, obs.speed_mps, params.sigma_sog_mps, params)
        results.append(("sog", res))
        if res.accepted:
            st = replace(st, est=est)
    st = follow.follow_row(st, params)
    # first-pass guidance line
    if st.line is None and params.guidance == "first-pass" and obs.quality == "rtk-fixed":
        track = st.first_pass + ((float(st.est.x[0]), float(st.est.x[1])),)
        arr = np.asarray(track)
        if np.sum(np.hypot(*np.diff(arr, axis=0).T)) >= params.first_pass_length_m:
            line = fit_first_pass(arr, params.row_spacing_m, params.first_pass_max_rms_m)
            if line is None:
                track = track[len(track) // 2:]  # not straight: keep the newer half and drive on
                st = replace(st, counters=counted(st, "first_pass_not_straight"))
            else:
                st = replace(st, line=line)
                track = ()
        st = replace(st, first_pass=track)
    return follow.advance_follow(follow.carry_follow(st, marks, params), params), results


def _yaw_set(x: np.ndarray, P: np.ndarray, yaw: float, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """x, P (changed in place) with the yaw set to a measured one: its correlations dropped."""
    x[model.PSI] = yaw
    P[model.PSI, :] = 0.0
    P[:, model.PSI] = 0.0
    P[model.PSI, model.PSI] = sigma**2
    return x, P


def _motion_from_refused(x: np.ndarray, P: np.ndarray, first, z: np.ndarray, stamp_ns: int, sigma_m: float):
    """Speed, yaw and yaw rate re-initialised at a GNSS reset from the run of refused fixes (first
    (x, y, stamp_ns) to z now): the mean speed over it, loosely (the rover may have sped up); the
    displacement's direction where it is long enough to tell (as the first yaw from displacement);
    yaw rate 0 with its prior. Their correlations with the rest are dropped."""
    dt = (stamp_ns - first[2]) * 1e-9
    if dt <= 0.0:
        return x, P
    d = z - np.asarray(first[:2], float)
    dist = float(np.hypot(*d))
    x, P = x.copy(), P.copy()
    idx = [model.V, model.OMEGA]
    x[model.V], x[model.OMEGA] = dist / dt, 0.0
    if dist >= max(0.5, 4.0 * sigma_m):
        idx.append(model.PSI)
        x[model.PSI] = math.atan2(d[1], d[0])
    P[idx, :] = 0.0
    P[:, idx] = 0.0
    P[model.V, model.V] = (2.0 * sigma_m / dt) ** 2 + (0.5 * dist / dt) ** 2 + 0.01
    P[model.OMEGA, model.OMEGA] = 0.2**2  # ekf.Estimate.initial's sigma_w
    if model.PSI in idx:
        P[model.PSI, model.PSI] = (2.0 * sigma_m / dist) ** 2 + 0.01
    return x, P


def _aid_update(st: FuserState, name: str, update, value: float, sigma: float, params: FuserParams):
    """HDT, COG or SOG (`name` in AIDS) through `update` (ekf.update_yaw / update_speed) with its
    nominal sigma, scaled by covariance matching (adaptive.py) with gnss_aid_noise "adaptive";
    the innovation goes into the kind's window, accepted or not. Returns (state, estimate, result)."""
    if params.gnss_aid_noise == "fixed":
        est, res = update(st.est, value, sigma, params.gnss_gate_prob)
        return st, est, res
    if params.gnss_aid_noise != "adaptive":
        raise ConfigError("graph", None, "fuser.params.gnss_aid_noise",
                          f"expected 'adaptive' or 'fixed', found {params.gnss_aid_noise!r}")
    (lam,) = adaptive.noise_factors(st.noise_windows.get(name), params.gnss_aid_max_scale, params.noise_min_samples) \
        if name in st.noise_windows else (1.0,)
    s2 = sigma * sigma * lam
    est, res = update(st.est, value, math.sqrt(s2), params.gnss_gate_prob)
    windows = dict(st.noise_windows)
    windows[name] = adaptive.push(windows.get(name), [res.innovation[0], res.S[0, 0] - s2, sigma * sigma],
                                  params.noise_window)
    return replace(st, noise_windows=windows), est, res


def _yaw_observation(obs: GnssObs, params: FuserParams):
    """(ENU yaw rad, sigma rad) from HDT, else from COG when moving fast enough, else None."""
    if obs.heading_rad is not None and math.isfinite(obs.heading_rad):
        return float(model.wrap(0.5 * math.pi - obs.heading_rad)), params.sigma_hdt_rad
    if obs.course_rad is not None and obs.speed_mps is not None and math.isfinite(obs.course_rad) \
            and obs.speed_mps >= params.cog_min_speed_mps:
        s = max(params.sigma_cog_floor_rad, params.sigma_sog_mps / obs.speed_mps)
        return float(model.wrap(0.5 * math.pi - obs.course_rad)), s
    return None


def _lever_corrected(x: np.ndarray, antenna_xy: np.ndarray, lever) -> np.ndarray:
    """Vehicle origin from an antenna position and the current yaw."""
    x = x.copy()
    c, s = math.cos(x[model.PSI]), math.sin(x[model.PSI])
    x[0] = antenna_xy[0] - (c * lever[0] - s * lever[1])
    x[1] = antenna_xy[1] - (s * lever[0] + c * lever[1])
    return x


def on_line(st: FuserState, obs: LineObs, params: FuserParams):
    """Apply one vision line (rows or edge). Returns (state, UpdateResult or None with a reason)."""
    if obs.source not in ("rows", "edge"):
        raise ValueError(f"vision source: expected 'rows' or 'edge', found {obs.source!r}")
    if (obs.source == "rows" and not params.use_rows) or (obs.source == "edge" and not params.use_edge):
        return st, None
    if st.est is None or st.line is None:
        return replace(st, counters=counted(st, f"{obs.source}_no_line")), None
    if not (abs(obs.lateral_offset_m) <= params.vision_max_offset_m and math.isfinite(obs.heading_rad)
            and math.isfinite(obs.seen_x_m)):
        # not a line a camera saw: never fused, nor in the noise windows or a refused run
        return replace(st, counters=counted(st, f"{obs.source}_implausible")), None
    if not (obs.confidence >= params.vision_min_confidence):
        return replace(st, counters=counted(st, f"{obs.source}_low_confidence")), None
    st = at(st, obs.stamp_ns, params)
    obs = _shift_to(obs, st.est)
    _, yaw_k = follow.row_line(st, 0, st.est.x[:2])
    if abs(float(model.wrap(st.est.x[model.PSI] - yaw_k))) > params.vision_max_angle_rad:
        # across or against the followed line (in a headland turn, or back in the rows before the
        # pilot has counted the turn): a line's angle is known only modulo pi, and fused here it
        # would turn the rows' angle a_rows by up to pi (it did: 2.85 rad, and the pass after the
        # turn was followed 39 cm off). Not fused, not in the noise windows nor a refused run.
        return replace(st, counters=counted(st, f"{obs.source}_off_heading")), None
    marks = follow.follow_marks(st, params) if obs.source == params.follow else None
    line = st.line
    bias_index = model.B_ROWS if obs.source == "rows" else model.B_EDGE
    follow_rows = follow.followed_index(params)
    x = st.est.x
    k = 0
    if line.spacing_m > 0.0:
        # the row (rows) or pass (edge) whose predicted line is nearest to the one observed; offsets
        # as driven (direction -1: the line's left is the vehicle's right), rows counted as mapped
        _, yaw0 = follow.row_line(st, 0, x[:2])
        phi = model.wrap(yaw0 - x[model.PSI])
        d0 = st.direction * line.offset_of(x[:2]) - model._row_offset(x, bias_index, follow_rows)[0]
        k = st.direction * int(np.round((d0 + obs.lateral_offset_m * math.cos(phi)) / line.spacing_m))
    origin, yaw = follow.row_line(st, k, x[:2])
    scale = 1.0 / math.sqrt(max(obs.confidence, 1e-6))
    sy, sphi = params.sigma_vision_lateral_m * scale, params.sigma_vision_heading_rad * scale
    seen_x = _seen_x(obs, params)
    if params.vision_noise == "adaptive":
        st, est, res = _adaptive_line_update(st, obs, sy, sphi, origin, yaw, bias_index, params)
    elif params.vision_noise == "fixed":
        est, res = ekf.update_line(st.est, obs.lateral_offset_m, obs.heading_rad, sy, sphi,
                                   origin, yaw, bias_index, params.vision_gate_prob, follow_rows, seen_x)
    else:
        raise ConfigError("graph", None, "fuser.params.vision_noise",
                          f"expected 'adaptive' or 'fixed', found {params.vision_noise!r}")
    if res.accepted:
        if obs.source == "rows":
            est = follow.wrap_rows_offset(est, line.spacing_m, follow_rows)
        first = not st.rows_seen and obs.source == params.follow
        st = replace(st, est=est, used=used_at(st, obs.source, obs.stamp_ns),
                     rows_seen=st.rows_seen or first,
                     follow_locked_ns=obs.stamp_ns if first else st.follow_locked_ns)
        return follow.advance_follow(follow.carry_follow(st, marks, params), params), res
    return replace(st, counters=counted(st, f"{obs.source}_gated")), res


def _adaptive_line_update(st: FuserState, obs: LineObs, sy: float, sphi: float, origin, yaw, bias_index,
                          params: FuserParams):
    """vision_noise "adaptive" (adaptive.py): the line's update with the nominal sigmas (sy, sphi)
    scaled by the source's covariance-matched factors; its innovation goes into the source's window
    whether it is accepted or not; a run of `vision_reacquire_after` refused lines that agree with
    each other inflates the covariance of the states the line sees, and the line is tried again.
    Returns (state with the windows, estimate, UpdateResult)."""
    src = obs.source
    follow_rows = follow.followed_index(params)
    ly, lphi = adaptive.noise_factors(st.noise_windows.get(src), params.vision_noise_max_scale,
                                      params.noise_min_samples)
    sy2, sphi2 = sy * sy * ly, sphi * sphi * lphi
    args = (obs.lateral_offset_m, obs.heading_rad, math.sqrt(sy2), math.sqrt(sphi2), origin, yaw, bias_index,
            params.vision_gate_prob, follow_rows, _seen_x(obs, params))
    est, res = ekf.update_line(st.est, *args)
    R = np.diag([sy2, sphi2])
    noise = dict(st.noise_windows)
    noise[src] = adaptive.push(noise.get(src), [res.innovation[0], res.innovation[1], res.S[0, 0] - sy2,
                                                res.S[1, 1] - sphi2, sy * sy, sphi * sphi], params.noise_window)
    refused = dict(st.vision_refused)
    n_re = params.vision_reacquire_after
    if res.accepted or n_re <= 0:
        refused.pop(src, None)
        return replace(st, noise_windows=noise, vision_refused=refused), est, res
    run = adaptive.push(refused.get(src), adaptive.refused_row(res.innovation, res.S, R), n_re)
    refused[src] = run
    st = replace(st, noise_windows=noise, vision_refused=refused)
    if len(run) < n_re:
        return st, est, res
    alpha = adaptive.reacquire_factor(run)
    if alpha is None:
        return st, est, res
    idx = [model.PX, model.PY, model.PSI, bias_index]
    if model._wanders(follow_rows, bias_index):
        idx += [model.W_ROWS, model.A_ROWS]
    opened = replace(st.est, P=adaptive.inflate(st.est.P, idx, alpha))
    refused.pop(src, None)
    st = replace(st, est=opened, vision_refused=refused, counters=counted(st, f"{src}_reacquired"))
    est, res = ekf.update_line(opened, *args)
    return st, est, res


def _seen_x(obs: LineObs, params: FuserParams) -> float:
    """Where the line's lateral offset is compared (ekf.update_line): where the camera saw it
    (vision_offset_at "seen"), or at the axle ("axle", the first sessions')."""
    if params.vision_offset_at == "seen":
        return obs.seen_x_m
    if params.vision_offset_at == "axle":
        return 0.0
    raise ConfigError("graph", None, "fuser.params.vision_offset_at",
                      f"expected 'seen' or 'axle', found {params.vision_offset_at!r}")


def _shift_to(obs: LineObs, est: ekf.Estimate) -> LineObs:
    """A line seen from the pose at obs.stamp_ns, re-expressed in the vehicle frame at est.stamp_ns
    (the camera's latency): the vehicle has since driven v dt along an arc turning by omega dt."""
    dt = (est.stamp_ns - obs.stamp_ns) * 1e-9
    if dt <= 0.0:
        return obs
    v, w = float(est.x[model.V]), float(est.x[model.OMEGA])
    dpsi = w * dt
    tx, ty = v * dt * math.cos(0.5 * dpsi), v * dt * math.sin(0.5 * dpsi)  # new origin in the old frame
    c, s = math.cos(dpsi), math.sin(dpsi)
    # the line through (0, y0) with direction phi, in the new frame: point q = R(-dpsi) ((0, y0) - t)
    qx, qy = c * (0.0 - tx) + s * (obs.lateral_offset_m - ty), -s * (0.0 - tx) + c * (obs.lateral_offset_m - ty)
    phi = obs.heading_rad - dpsi
    # where it crosses the new x = 0: q + l (cos phi, sin phi) with qx + l cos phi = 0
    y0 = qy - qx * math.tan(phi)
    seen_x = c * (obs.seen_x_m - tx) + s * (obs.lateral_offset_m + math.tan(obs.heading_rad) * obs.seen_x_m - ty)
    return replace(obs, stamp_ns=est.stamp_ns, lateral_offset_m=y0, heading_rad=phi,
                   seen_x_m=seen_x if obs.seen_x_m else 0.0)


@dataclass(frozen=True)
class Output:
    """Everything the `state` message carries (node.py turns it into rowpilot.messages.state.State)."""

    stamp_ns: int
    datum: Datum
    x: np.ndarray  # (5,) vehicle part of the state
    P: np.ndarray  # (5, 5)
    lat_deg: float
    lon_deg: float
    guidance: str
    line_xy: tuple | None
    line_yaw_rad: float | None
    line_index: int
    line_direction: int
    line_curvature_1pm: float | None
    xte_m: float | None
    xte_sigma_m: float | None
    heading_error_rad: float | None
    sources: list
    gnss_quality: str
    valid: bool
    vision_offsets_m: tuple  # (b_rows, b_edge)
    follow: str = "line"  # what xte_m and heading_error_rad are measured from: "line" | "rows" | "edge"
    line_xte_m: float | None = None  # cross-track error to the guidance line itself (= xte_m with follow "line")
    row_offset_m: float | None = None  # follow "rows": the followed row centre's offset from the guidance line (+ = left, as driven)
    row_offset_sigma_m: float | None = None  # its 1-sigma by the filter (b_rows + w_rows)
    row_angle_rad: float | None = None  # the row centre's angle to the guidance line (counter-clockwise, as driven)


def output(st: FuserState, stamp_ns: int, params: FuserParams) -> Output | None:
    """The state predicted to stamp_ns, with its error to the nearest guidance row; None before the
    first fix."""
    st = at(st, stamp_ns, params)
    if st.est is None:
        return None
    x, P = st.est.x, st.est.P
    lat, lon, _ = st.datum.to_geodetic(x[0], x[1])
    xte = sxte = herr = kappa = line_xte = None
    row_off = row_sig = row_ang = None
    line_xy = line_yaw = None
    k = 0
    if st.line is not None:
        k = st.row if st.row is not None else st.line.nearest_row(x[:2])
        origin, yaw = follow.row_line(st, k, x[:2])
        line_xy, line_yaw = (float(origin[0]), float(origin[1])), float(yaw)
        xte = line_xte = float(model.cross_track(x, origin, line_yaw))
        n = np.array([-math.sin(line_yaw), math.cos(line_yaw)])
        sxte = float(math.sqrt(max(n @ P[:2, :2] @ n, 0.0)))
        herr = float(model.wrap(x[model.PSI] - line_yaw))
        kappa = st.direction * st.line.curvature(x[:2])  # as driven: + = the line bends left
        if params.follow != "line":
            # the crop row centre (or the line edge_offset_m beside the crop edge): the guidance
            # row shifted by the (rate-limited) offset and turned by the angle, where the vehicle is
            off = follow.follow_offset(st, stamp_ns, params) if st.rows_seen else 0.0
            ang = follow.follow_target(st, params)[1]
            ca = math.cos(ang)
            xte = (line_xte - off) * ca
            if st.rows_seen:
                g = np.zeros(model.NX)
                g[:2] = n * ca
                g[follow.followed_index(params)] = g[model.W_ROWS] = -ca
                g[model.A_ROWS] = -(line_xte - off) * math.sin(ang)
                sxte = float(math.sqrt(max(g @ P @ g, 0.0)))
                iw = [follow.followed_index(params), model.W_ROWS]
                row_sig = float(math.sqrt(max(P[np.ix_(iw, iw)].sum(), 0.0)))
            p_foot = x[:2] - line_xte * n  # the vehicle's foot on the guidance row
            foot = p_foot + off * n
            line_xy = (float(foot[0]), float(foot[1]))
            line_yaw = float(model.wrap(yaw + ang))
            herr = float(model.wrap(x[model.PSI] - line_yaw))
            row_off, row_ang = float(off), float(ang)
    window_ns = int(params.sources_window_s * 1e9)
    sources = [name for name, t in st.used if stamp_ns - t <= window_ns]
    if st.command is not None and (stamp_ns - st.command.stamp_ns) * 1e-9 <= params.command_timeout_s:
        sources.append("cmd")
    sigma_pos = math.sqrt(max(P[0, 0], P[1, 1]))
    return Output(
        stamp_ns=int(stamp_ns), datum=st.datum, x=x[:model.NV].copy(), P=P[:model.NV, :model.NV].copy(),
        lat_deg=float(lat), lon_deg=float(lon), guidance=st.line.kind if st.line else "none",
        line_xy=line_xy, line_yaw_rad=line_yaw, line_index=k, line_direction=st.direction,
        line_curvature_1pm=kappa, xte_m=xte,
        xte_sigma_m=sxte,
        heading_error_rad=herr, sources=sources, gnss_quality=st.gnss_quality,
        valid=bool(st.yaw_known and sigma_pos <= params.max_position_sigma_m),
        vision_offsets_m=(float(x[model.B_ROWS]), float(x[model.B_EDGE])), follow=params.follow,
        line_xte_m=line_xte, row_offset_m=row_off, row_offset_sigma_m=row_sig, row_angle_rad=row_ang)
