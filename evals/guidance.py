"""`rowpilot eval guidance [--seed N] [--difficulty hard] [--vision model|detector] [--turn]`: the
closed loop in the simulator, scored against truth.

Issue #8: 200 m of rows at 3 km/h; cross-track error (XTE) RMS and maximum with RTK fixed
(target RMS <= 2.5 cm), with RTK dropped to single-point fixes for 30 s in the middle (target RMS
<= 5 cm through the outage and never leaving the row), and the same outage without vision.

The loop runs in-process, deterministic for a seed, 50 Hz physics:

    vehicle truth -> receiver model -> NMEA bytes -> drivers.gnss.nmea (the real parser) -> Fix
                  -> fuser -> pilot (10 Hz) -> drivers.steer.protocol bytes (PGN 254) -> parsed back
                  -> vehicle (steer and speed through first-order actuator lags)

* The field is `rowpilot.sim.field.make_field("cotton", seed, row_length_m=...)` (rows 76-102 cm
  apart, gently curving). The guidance is the field's map: the centre line between the two rows
  the rover straddles, with its parallels (fuser guidance "map"); truth XTE is the distance of the
  vehicle's reference point from that centre line.
* Vision: the rows detector is not run on rendered frames here (nodes/rows had no detector when
  this was written); the measurement is sim truth plus noise modelled on a real detector: the
  centre line's offset and angle in the vehicle frame with white noise (2 cm, 1 deg), a slowly
  varying error (1.5 cm, 1 s correlation), 100 ms latency, 5 % dropped frames and 3 % outliers
  (a neighbouring feature, 20-45 cm off).
* `--vision detector`: the real rows detector instead (rowpilot.nodes.rows `detect` with the
  default graph's rows params, `GRAPH_ROWS`, or `--rows-preset none` RowsParams' defaults; the
  method `--rows-method`, the field's row spacing as `expected_spacing_m`) on frames rendered by
  rowpilot.sim (`Renderer`, `rig_preset("seed000", 640, 480)`, seed 000's camera at the default
  graph's size, `--image-size`) at the vehicle's true pose, at `--vision-hz`, from `detector_lead_s` before the outage (so the fuser learns the
  detector's offset while RTK holds) to its end; its RowsMsg (rows node `to_message`) goes through
  the fuser node's own `line_obs` into the filter, 100 ms after the frame's stamp. Outside that
  window the run has no vision (rendering is the cost: ~0.3 s CPU a frame).
* `--difficulty hard`: the simulator's hard field (`make_field(..., difficulty="hard")`: 2.5x the
  row curvature, more gaps and weeds, harsher light, twice the depth noise), the receiver's noise
  doubled (`GnssParams.noise_scale` 2, as drivers/sim_gnss does for "hard") with 1 % garbled, 1 %
  truncated and 2 % dropped sentences, twice the Doppler velocity error (0.1 m/s), and the vision
  model's noise, misses and outliers doubled.
* `--turn`: a whole headland turn on the soybean field instead (evals/turn.py);
  `--turn --follow rows`: the default graph's case, on cotton with the rows' modelled vision fused
  (sigma 0.02 m / 0.02 rad, the defaults as graph.yaml), the turn into the pass two rows over, scored 20-40 m after re-entry.
* Vehicle and receiver are the simulator's: `rowpilot.sim.vehicle` (the articulated rover of seed
  000 with a steering actuator: 0.1 s dead time, 20 deg/s slew, 35 deg limit) and
  `rowpilot.sim.gnss` (ZED-F9P-like RMC, VTG, GGA, GST, HDT at 10 Hz; Gauss-Markov errors, RTK
  fixed 1.2 cm / 5 s, single 1.6 m / 60 s; HDT only with a carrier solution; float for 15 s after
  the outage before RTK fixes again). The outage is a scripted `Degradation(..., "single")`.
* The simulator's receiver now gives its velocity a Doppler error of its own (sim/gnss.py: 6 mm/s
  RTK fixed, 18 mm/s single-point, from real F9P logs at standstill, correlated over 1 s). The
  evaluation adds, as before, white noise of the ZED-F9P data sheet's 0.05 m/s per axis to the
  velocity handed to the receiver model (`velocity_noise_mps`; 3.4 deg of course at 3 km/h): a
  margin for the error in motion, or dead reckoning on a near-exact course would hold the row
  through any outage, vision or not.
* A 200 ms command watchdog on the vehicle side stops it when commands stop (as drivers/steer).
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np

from rowpilot.drivers.gnss import nmea
from rowpilot.drivers.gnss.source import to_message as fix_to_message
from rowpilot.drivers.steer import protocol
from rowpilot.evals.common import GNSS_HZ, NS, PHYSICS_HZ, PILOT_HZ, VisionModel, gnss_obs, gnss_params_for
from rowpilot.nodes.fuser import fuser
from rowpilot.geodesy import Datum
from rowpilot.nodes.fuser.guidance import GuidanceLine
from rowpilot.nodes.fuser.params import FuserParams
from rowpilot.nodes.pilot import pilot
from rowpilot.nodes.pilot.params import PilotParams

# ------------------------------------------------------------------------------------ the loop
@dataclass(frozen=True)
class Scenario:
    seed: int = 0
    length_m: float = 200.0
    speed_kmh: float = 3.0
    outage_s: float = 30.0  # 0 = RTK fixed throughout
    vision: bool = True
    velocity_noise_mps: float | None = None  # receiver velocity error per axis; None: 0.05 (hard 0.1), see above
    difficulty: str = "default"  # "default" | "hard" (module docstring)
    vision_source: str = "model"  # "model" (truth + modelled noise) | "detector" (rows detector on rendered frames)
    rows_method: str = "pattern"  # --vision detector: RowsParams.method (the default graph's)
    rows_feature: str = "depth"  # --vision detector, method pattern: RowsParams.feature
    rows_preset: str = "graph"  # --vision detector: "graph": the default graph's rows params (GRAPH_ROWS); "auto": nodes/rows' cotton preset; "none": RowsParams' defaults (before)
    vision_hz: float = 10.0
    detector_lead_s: float = 10.0  # --vision detector: frames from this long before the outage
    image_size: tuple = (640, 480)  # the default graph's camera (sim_camera 640 x 480, the cotton rig); (640, 360) before
    guidance: str = "map"  # "map": the fuser gets the rows' own centre line; "ab": a straight AB line the rows wander off (--rows-off-line)
    ab_offset_m: float = 0.0  # guidance "ab": the AB line this far left of the rows' mean centre line
    vision_fault: tuple = ()  # (t_s, lateral_offset_m, count): from t_s, `count` rows lines at that offset
    # in place of the modelled ones (issue 20: one RowsMsg at 1e308 m locked rows out for the rest of the run)


@dataclass(frozen=True)
class Result:
    xte_rms_cm: float
    xte_max_cm: float
    xte_rms_outage_cm: float | None
    xte_max_outage_cm: float | None
    row_half_width_cm: float
    duration_s: float
    gated: dict
    detector: dict | None = None  # --vision detector: frames and RowsMsg qualities
    xte_step_max_cm: float = 0.0  # largest change of the fuser's published xte between two pilot steps (10 Hz)
    fuser_xte_rms_cm: float = 0.0  # RMS of the xte the fuser published (what the pilot steered by)
    xte_max_after_fault_cm: float | None = None  # Scenario.vision_fault: largest true xte from the fault on


# The default graph's rows node (graph.yaml): the cotton preset of `rowpilot eval rows` (nodes/rows
# evals/common.py ROWS_AUTO["cotton"]: seed 004's Pattern Hough on canopy heights) with depth_stride 4; its
# expected_spacing_m there is cotton seed 0's 0.914 m, here the field's own spacing.
GRAPH_ROWS = dict(method="pattern", feature="depth", keep_depth=0.5, min_height_m=0.15, min_pattern_cells=100,
                  theta_range_deg=20.0, depth_stride=4, pattern_refine="lsq")


def rows_params_for(fld, sc: "Scenario"):
    """The rows detector's RowsParams for a run: the default graph's (GRAPH_ROWS) with the run's
    method and feature, or with rows_preset "none" RowsParams' defaults; the field's row spacing."""
    from rowpilot.nodes.rows.params import RowsParams

    if sc.rows_preset == "graph":
        base = dict(GRAPH_ROWS, method=sc.rows_method, feature=sc.rows_feature)
    elif sc.rows_preset == "auto":  # the rows evaluation's cotton preset as it is now, graph.yaml's depth_stride
        from rowpilot.evals.common import ROWS_AUTO

        base = dict(ROWS_AUTO["cotton"][0], depth_stride=GRAPH_ROWS["depth_stride"])
    elif sc.rows_preset == "none":
        base = dict(method=sc.rows_method, feature=sc.rows_feature)
    else:
        raise ValueError(f"rows_preset: expected 'graph', 'auto' or 'none', found {sc.rows_preset!r}")
    p = RowsParams(**base, expected_spacing_m=float(fld.row_spacing_m))
    p.validate()
    return p


class RowsDetectorVision:
    """The rows detector on frames rendered at the vehicle's true pose (module docstring)."""

    def __init__(self, fld, sc: Scenario):
        from rowpilot.geometry import Camera
        from rowpilot.sim import Renderer, rig_preset

        self.rig = rig_preset("seed000", *sc.image_size)
        self.renderer = Renderer(fld, self.rig)
        self.camera = Camera.from_info(self.rig.info(0))
        self.params = rows_params_for(fld, sc)
        self.frames = 0
        self.counts: dict = {}
        self.errors: list = []

    def measure(self, pose, stamp_ns: int, seed: int, truth_line=None):
        from rowpilot.nodes.fuser.node import line_obs
        from rowpilot.nodes.rows.detect import detect
        from rowpilot.nodes.rows.node import to_message

        bgr, depth = self.renderer.render(pose, seed=seed)
        self.frames += 1
        uses_depth = self.params.method == "depth-window" or (
            self.params.method == "pattern" and self.params.feature == "depth")
        result, elapsed = detect(self.camera, self.params, bgr=None if uses_depth else bgr,
                                 depth_mm=depth if uses_depth else None)
        msg = to_message(result, self.params, stamp_ns, elapsed, self.rig.width, self.rig.height, self.camera)
        self.counts[msg.quality] = self.counts.get(msg.quality, 0) + 1
        obs = line_obs(msg, "rows")
        if obs is not None and truth_line is not None:
            self.errors.append((obs.lateral_offset_m - truth_line[0], obs.heading_rad - truth_line[1]))
        return obs

    def error_summary(self) -> dict:
        """The detector's line against the truth centre line: median / RMS lateral error (cm) and
        RMS angle error (deg) over the frames with a line."""
        if not self.errors:
            return {}
        e = np.asarray(self.errors)
        return dict(lateral_median_cm=round(float(100 * np.median(e[:, 0])), 1),
                    lateral_rms_cm=round(float(100 * np.sqrt(np.mean(e[:, 0] ** 2))), 1),
                    lateral_within_5cm=round(float(np.mean(np.abs(e[:, 0]) < 0.05)), 2),
                    angle_rms_deg=round(float(np.degrees(np.sqrt(np.mean(e[:, 1] ** 2)))), 1))


def run(sc: Scenario, fuser_params: FuserParams | None = None, pilot_params: PilotParams | None = None,
        field=None) -> Result:
    from rowpilot.sim import gnss as simgnss
    from rowpilot.sim import vehicle as simveh
    from rowpilot.sim.field import make_field
    from rowpilot.geodesy import enu_to_geodetic

    fld = field or make_field("cotton", sc.seed, difficulty=sc.difficulty, row_length_m=sc.length_m + 20.0)
    spacing = float(fld.row_spacing_m)
    datum_t = (fld.params.lat0_deg, fld.params.lon0_deg, fld.params.alt0_m)
    datum = Datum(*datum_t)
    x0, y0, yaw0 = fld.start_pose()
    # the map: the centre line between the two rows the rover straddles at the start, stored (as a
    # real map would be) in WGS84 through the simulator's own geodesy, read back through ours
    xs = np.arange(-20.0, fld.params.row_length_m + 20.0, 0.5)
    y_mid0 = y0 - float(fld.row_shift_m(x0))
    lat, lon, _ = enu_to_geodetic(xs, y_mid0 + fld.row_shift_m(xs), 0.0, *datum_t)
    e, n, _ = datum.to_enu(lat, lon)
    centre = np.stack([e, n], axis=1)

    fp = replace(fuser_params or FuserParams(), guidance="map", row_spacing_m=spacing,
                 datum_lat_deg=datum.lat_deg, datum_lon_deg=datum.lon_deg, datum_alt_m=datum.alt_m,
                 use_rows=sc.vision, use_edge=False)
    pp = replace(pilot_params or PilotParams(), speed_mps=sc.speed_kmh / 3.6)
    vp = simveh.VehicleParams()
    fp = replace(fp, antenna_x_m=vp.antenna_xyz_m[0], antenna_y_m=vp.antenna_xyz_m[1])
    if sc.guidance == "ab":
        # a straight AB line along the rows' mean direction (the rows curve off it by the field's
        # curve_amplitude_m), as a person would set A and B at the two ends of a row
        a_xy, b_xy = centre[0].copy(), centre[-1].copy()
        a_xy[1] = b_xy[1] = y_mid0 + sc.ab_offset_m
        lat, lon, _ = enu_to_geodetic(np.array([a_xy[0], b_xy[0]]), np.array([a_xy[1], b_xy[1]]), 0.0, *datum_t)
        e, n, _ = datum.to_enu(lat, lon)
        guide = GuidanceLine.from_points((e[0], n[0]), (e[1], n[1]), spacing, "ab")
    elif sc.guidance == "map":
        guide = GuidanceLine.from_path(centre, spacing)
    else:
        raise ValueError(f"guidance: expected 'map' or 'ab', found {sc.guidance!r}")
    st = fuser.with_line(fuser.empty(fp), guide)

    duration = sc.length_m / (sc.speed_kmh / 3.6) + 3.0
    t_mid = 0.5 * duration
    outage = (t_mid - 0.5 * sc.outage_s, t_mid + 0.5 * sc.outage_s) if sc.outage_s > 0 else None
    gp = gnss_params_for(sc.difficulty, outage)
    gstate = simgnss.GnssState(seed=sc.seed)
    veh = simveh.VehicleState(x_m=x0, y_m=y0, yaw_rad=yaw0)
    hard = sc.difficulty == "hard"
    vis = VisionModel(np.random.default_rng([sc.seed, 10]))
    if hard:
        vis = replace(vis, sigma_white_m=2 * vis.sigma_white_m, sigma_white_rad=2 * vis.sigma_white_rad,
                      sigma_slow_m=2 * vis.sigma_slow_m, p_drop=2 * vis.p_drop, p_outlier=2 * vis.p_outlier)
    vel_noise = sc.velocity_noise_mps if sc.velocity_noise_mps is not None else (0.1 if hard else 0.05)
    detector = None
    if sc.vision and sc.vision_source == "detector":
        detector = RowsDetectorVision(fld, sc)
        det_window = (outage[0] - sc.detector_lead_s, outage[1]) if outage else (0.0, duration)
    elif sc.vision_source not in ("model", "detector"):
        raise ValueError(f"vision: expected 'model' or 'detector', found {sc.vision_source!r}")
    vision_every = max(1, int(round(PHYSICS_HZ / sc.vision_hz)))
    vel_rng = np.random.default_rng([sc.seed, 11])
    decoder = nmea.Decoder()
    nparams = nmea.NmeaParams()
    parser = protocol.ParserState()
    wheel_cmd = (0.0, 0.0, -1.0)  # (steer rad, speed m/s, time s of the last frame)
    pending_vision: list = []  # (deliver_at_s, LineObs)

    dt = 1.0 / PHYSICS_HZ
    t0_ns = 1_780_315_200 * NS  # 2026-06-01T12:00:00Z, the receiver's clock
    n_steps = int(duration * PHYSICS_HZ)
    xte_all, xte_out, pub, xte_fault = [], [], [], []
    faults_left = int(sc.vision_fault[2]) if sc.vision_fault else 0
    for i in range(1, n_steps + 1):
        t = i * dt
        now_ns = t0_ns + int(round(t * NS))
        fresh = t - wheel_cmd[2] <= 0.2  # 200 ms watchdog (#8)
        veh = simveh.step(veh, wheel_cmd[0] if fresh else veh.target_rad, wheel_cmd[1] if fresh else 0.0, dt, vp)
        d_true = _distance_to_centre(fld, veh.x_m, veh.y_m, y_mid0)
        if t > 5.0 and veh.x_m <= x0 + sc.length_m:  # scored after a 5 s start, over the 200 m
            xte_all.append(d_true)
            if outage and outage[0] <= t <= outage[1]:
                xte_out.append(d_true)
        if i % (PHYSICS_HZ // GNSS_HZ) == 0:
            vel = np.asarray(simveh.antenna_velocity(veh, vp)) + vel_rng.normal(0.0, vel_noise, 2)
            gstate, data, _ = simgnss.epoch(gstate, now_ns, simveh.antenna_position(veh, vp), vel,
                                            veh.yaw_rad, datum_t, gp)
            decoder, fixes = nmea.feed(decoder, data, nparams, idle=True)
            for fx in fixes:
                st, _ = fuser.on_gnss(st, gnss_obs(fix_to_message(fx, now_ns), now_ns), fp)
        skip_vision = bool(sc.vision_fault) and t >= sc.vision_fault[0] and faults_left > 0
        if sc.vision and detector is None and i % vision_every == 0 and not skip_vision:
            phi = math.atan(float(fld.row_slope(veh.x_m))) - veh.yaw_rad
            m = vis.measure(d_true, phi, vision_every / PHYSICS_HZ)
            if m is not None:
                pending_vision.append((t + 0.1, fuser.LineObs(now_ns, "rows", m[0], m[1], m[2])))
        if detector is not None and i % vision_every == 0 and det_window[0] <= t <= det_window[1]:
            phi = math.atan(float(fld.row_slope(veh.x_m))) - veh.yaw_rad
            obs = detector.measure((veh.x_m, veh.y_m, veh.yaw_rad), now_ns, seed=1000 * sc.seed + i,
                                   truth_line=(-d_true / math.cos(phi), phi))
            if obs is not None:
                pending_vision.append((t + 0.1, obs))
        if sc.vision_fault and t >= sc.vision_fault[0]:
            xte_fault.append(d_true)
            if faults_left and i % vision_every == 0:
                faults_left -= 1
                pending_vision.insert(0, (t, fuser.LineObs(now_ns, "rows", float(sc.vision_fault[1]), 0.0, 1.0)))
        while pending_vision and pending_vision[0][0] <= t + 1e-9:
            st, _ = fuser.on_line(st, pending_vision.pop(0)[1], fp)
        if i % (PHYSICS_HZ // PILOT_HZ) == 0:
            out = fuser.output(st, now_ns, fp)
            if out is not None and out.xte_m is not None and t > 5.0 and veh.x_m <= x0 + sc.length_m:
                pub.append(out.xte_m)
            view = None if out is None else pilot.StateView(
                now_ns, float(out.x[0]), float(out.x[1]), float(out.x[2]), float(out.x[3]), out.valid,
                out.xte_m, out.heading_error_rad, out.xte_sigma_m, out.line_curvature_1pm)
            cmd = pilot.command(view, now_ns, None, pp)
            st = fuser.on_command(st, fuser.CommandObs(now_ns, cmd.speed_mps, cmd.curvature_1pm), fp)
            wire = protocol.encode_cmd(cmd.steer_angle_rad, cmd.speed_mps, cmd.steer_on, cmd.xte_m)
            parser, frames, _ = protocol.parse(parser, wire)
            for fr in frames:
                if isinstance(fr, protocol.SteerData):
                    wheel_cmd = (fr.steer_angle_rad if fr.steer_on else veh.target_rad, fr.speed_mps, t)
    xa = np.asarray(xte_all)
    xo = np.asarray(xte_out) if xte_out else None
    pa = np.asarray(pub) if pub else np.zeros(1)
    return Result(
        xte_rms_cm=float(100 * np.sqrt(np.mean(xa**2))), xte_max_cm=float(100 * np.max(np.abs(xa))),
        xte_rms_outage_cm=None if xo is None else float(100 * np.sqrt(np.mean(xo**2))),
        xte_max_outage_cm=None if xo is None else float(100 * np.max(np.abs(xo))),
        row_half_width_cm=50.0 * spacing, duration_s=duration, gated=dict(st.counters),
        detector=None if detector is None else dict(detector.counts, frames=detector.frames, **detector.error_summary()),
        xte_step_max_cm=float(100 * np.max(np.abs(np.diff(pa)))) if len(pa) > 1 else 0.0,
        fuser_xte_rms_cm=float(100 * np.sqrt(np.mean(pa**2))),
        xte_max_after_fault_cm=float(100 * np.max(np.abs(xte_fault))) if xte_fault else None)


def _distance_to_centre(fld, x, y, y_mid0) -> float:
    """Signed distance (left +) of (x, y) from the centre line y = y_mid0 + shift(x)."""
    slope = float(fld.row_slope(x))
    return (y - y_mid0 - float(fld.row_shift_m(x))) / math.sqrt(1.0 + slope * slope)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval guidance", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0, help="field, receiver and vision noise seed (default 0)")
    ap.add_argument("--length-m", type=float, default=200.0, help="length of row driven and scored (default 200)")
    ap.add_argument("--method", choices=("pure-pursuit", "stanley"), default="pure-pursuit",
                    help="the pilot's path-following law")
    ap.add_argument("--difficulty", choices=("default", "hard"), default="default",
                    help="hard: the simulator's hard field, twice the receiver and vision noise, receiver faults")
    ap.add_argument("--vision", choices=("model", "detector"), default="model",
                    help="model: truth + modelled detector noise; detector: the rows detector on rendered frames")
    ap.add_argument("--rows-method", choices=("depth-window", "pattern", "centreline"), default="pattern",
                    help="--vision detector: the rows node's method (default pattern: the best on simulated "
                         "cotton at the time, `rowpilot eval rows --field cotton --method pattern --feature depth`)")
    ap.add_argument("--rows-feature", choices=("colour", "depth"), default="depth",
                    help="--vision detector with --rows-method pattern: its feature map (default depth)")
    ap.add_argument("--rows-preset", choices=("graph", "auto", "none"), default="graph",
                    help="--vision detector: the default graph's rows params (graph: keep_depth 0.5, min_height_m "
                         "0.15, min_pattern_cells 100, theta_range_deg 20, depth_stride 4), the rows evaluation's "
                         "current cotton preset (auto, depth_stride 4) or RowsParams' defaults (none)")
    ap.add_argument("--image-size", default="640x480",
                    help="--vision detector: rendered frame size (default 640x480, the default graph's camera)")
    ap.add_argument("--vision-hz", type=float, default=None,
                    help="vision rate (default 10; --vision detector 5, rendering is the cost)")
    ap.add_argument("--vision-sigma-m", type=float, default=None,
                    help="the fuser's sigma_vision_lateral_m for the vision run (default: the fuser's 0.02, "
                         "as the default graph; the adaptive noise scales it to what the lines show)")
    ap.add_argument("--vision-sigma-rad", type=float, default=None,
                    help="the fuser's sigma_vision_heading_rad likewise (default 0.02)")
    ap.add_argument("--turn", action="store_true",
                    help="a whole headland turn on the soybean field instead (evals/turn.py); with "
                         "--follow rows the default graph's case: cotton, AB line, modelled rows vision, the turn "
                         "into the pass two rows over, scored 20-40 m after re-entry")
    ap.add_argument("--rows-off-line", action="store_true",
                    help="the fuser gets a straight AB line the field's rows curve off (instead of the rows' "
                         "own centre line): true xte to the row centre with fuser follow 'line' vs 'rows'")
    ap.add_argument("--ab-offset-m", type=float, default=0.0,
                    help="--rows-off-line: the AB line this far left of the rows' mean centre line (default 0)")
    ap.add_argument("--vision-fault", default="", metavar="T_S,OFFSET_M,COUNT",
                    help="--rows-off-line: from T_S, COUNT rows lines at OFFSET_M in place of the modelled ones "
                         "(issue 20: 10,1e308,1); the largest true xte from then on is printed")
    ap.add_argument("--outage-s", type=float, default=0.0,
                    help="--rows-off-line: RTK dropped to single-point this long in the middle (default 0)")
    ap.add_argument("--follow", choices=("line", "rows"), default=None,
                    help="the fuser's follow param for every run (default: the fuser's default)")
    ap.add_argument("--fuser-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a FuserParams field for every run, e.g. vision_noise=fixed gnss_aid_noise=fixed "
                         "follow_carry=none (the second session's fuser); repeatable")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    pp = PilotParams(method=args.method)
    if args.turn:
        from rowpilot.evals.turn import main_turn

        return main_turn(args.seed, args.difficulty, pp, args.quiet, follow=args.follow,
                         fuser_params=_fuser_set(FuserParams(), args.fuser_set))
    if args.rows_off_line:
        return _main_rows_off_line(args, pp)
    hz = args.vision_hz or (5.0 if args.vision == "detector" else 10.0)
    common = dict(difficulty=args.difficulty)
    det = dict(vision_source=args.vision, rows_method=args.rows_method, rows_feature=args.rows_feature, vision_hz=hz,
               rows_preset=args.rows_preset, image_size=_size(args.image_size))
    # the RTK run keeps the modelled vision at 10 Hz (--vision detector renders only around the outage)
    runs = {
        "rtk": Scenario(args.seed, args.length_m, outage_s=0.0, **common),
        "outage": Scenario(args.seed, args.length_m, outage_s=30.0, **common, **det),
        "outage_novision": Scenario(args.seed, args.length_m, outage_s=30.0, vision=False, **common),
    }
    if args.vision == "detector":  # the same outage with the modelled vision (10 Hz), for comparison
        runs["outage_model"] = Scenario(args.seed, args.length_m, outage_s=30.0, **common)
    preset = {"graph": "the default graph's rows params", "auto": "the rows evaluation's cotton preset",
              "none": "RowsParams defaults"}[args.rows_preset]
    what = "modelled vision" if args.vision == "model" else \
        (f"rows detector {args.rows_method}{'/' + args.rows_feature if args.rows_method == 'pattern' else ''} "
         f"({preset}, {args.image_size}) at {hz:g} Hz")
    print(f"guidance eval: cotton seed {args.seed} ({args.difficulty}), {args.length_m:g} m, {args.method}, {what}, "
          f"fuser follow {args.follow or FuserParams().follow}")
    sig_m, sig_r = args.vision_sigma_m, args.vision_sigma_rad
    fp_base = _fuser_set(FuserParams() if args.follow is None else FuserParams(follow=args.follow), args.fuser_set)
    fp_vision = fp_base
    if sig_m is not None:
        fp_vision = replace(fp_vision, sigma_vision_lateral_m=sig_m)
    if sig_r is not None:
        fp_vision = replace(fp_vision, sigma_vision_heading_rad=sig_r)
    if sig_m is not None or sig_r is not None:
        print(f"fuser for the outage run: sigma_vision_lateral_m={fp_vision.sigma_vision_lateral_m:g} "
              f"sigma_vision_heading_rad={fp_vision.sigma_vision_heading_rad:g}")
    res = {}
    for name, sc in runs.items():
        r = run(sc, fuser_params=fp_vision if name == "outage" else fp_base, pilot_params=pp)
        res[name] = r
        extra = "" if r.xte_rms_outage_cm is None else \
            f" outage: rms {r.xte_rms_outage_cm:.2f} cm max {r.xte_max_outage_cm:.2f} cm"
        dets = "" if r.detector is None else f"; detector {r.detector}"
        print(f"{name:16s} xte rms {r.xte_rms_cm:.2f} cm max {r.xte_max_cm:.2f} cm{extra} "
              f"(half row {r.row_half_width_cm:.1f} cm; counters {r.gated}{dets})")
    o = res["outage"]
    left_row = o.xte_max_outage_cm >= o.row_half_width_cm
    print(f"left the row during the outage: {'yes' if left_row else 'no'}")
    if args.vision == "detector":
        m = res["outage_model"]
        print(f"outage with the modelled vision instead: xte rms {m.xte_rms_outage_cm:.2f} cm max "
              f"{m.xte_max_outage_cm:.2f} cm")
    print(f"summary: xte_rms_cm_rtk={res['rtk'].xte_rms_cm:.2f} xte_rms_cm_outage={o.xte_rms_outage_cm:.2f} "
          f"xte_max_cm_outage={o.xte_max_outage_cm:.2f} "
          f"xte_rms_cm_outage_novision={res['outage_novision'].xte_rms_outage_cm:.2f}")
    return 0


def _fuser_set(fp: FuserParams, items: list[str]) -> FuserParams:
    """FuserParams with --fuser-set KEY=VALUE items applied (values read as YAML scalars)."""
    import yaml

    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in FuserParams.__dataclass_fields__:
            raise SystemExit(f"--fuser-set: expected KEY=VALUE with a FuserParams field, found {item!r}")
        fp = replace(fp, **{key: yaml.safe_load(value)})
    if items:
        print("fuser params set: " + " ".join(items))
    return fp


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SystemExit(f"--image-size: expected WIDTHxHEIGHT, found {text!r}") from None
    return w, h


def _main_rows_off_line(args, pp: PilotParams) -> int:
    """--rows-off-line: the same run with fuser follow "line" and "rows" (and no vision), scored
    by the true distance to the row centre. Last line `summary: rows_off_line ...`."""
    hz = args.vision_hz or (5.0 if args.vision == "detector" else 10.0)
    sc = Scenario(args.seed, args.length_m, outage_s=args.outage_s, difficulty=args.difficulty,
                  vision_source=args.vision, rows_method=args.rows_method, rows_feature=args.rows_feature,
                  rows_preset=args.rows_preset, image_size=_size(args.image_size),
                  vision_hz=hz, guidance="ab", ab_offset_m=args.ab_offset_m,
                  vision_fault=tuple(float(v) for v in args.vision_fault.split(",")) if args.vision_fault else ())
    sig_m, sig_r = args.vision_sigma_m, args.vision_sigma_rad
    fp = _fuser_set(FuserParams(), args.fuser_set)
    if sig_m is not None:
        fp = replace(fp, sigma_vision_lateral_m=sig_m)  # noqa: E501
    if sig_r is not None:
        fp = replace(fp, sigma_vision_heading_rad=sig_r)
    from rowpilot.sim.field import make_field

    fld = make_field("cotton", args.seed, difficulty=args.difficulty, row_length_m=args.length_m + 20.0)
    what = "modelled vision" if args.vision == "model" else f"rows detector {args.rows_method} at {hz:g} Hz"
    print(f"guidance eval, rows off the AB line: cotton seed {args.seed} ({args.difficulty}), rows curve "
          f"{100 * fld.params.curve_amplitude_m:g} cm / {fld.params.curve_wavelength_m:g} m off a straight AB line"
          f"{f' offset {100 * args.ab_offset_m:+g} cm' if args.ab_offset_m else ''}, {args.length_m:g} m, "
          f"{'RTK fixed' if not args.outage_s else f'{args.outage_s:g} s RTK outage'}, {args.method}, {what}")
    print(f"fuser vision sigma {fp.sigma_vision_lateral_m:g} m / {fp.sigma_vision_heading_rad:g} rad")
    res = {}
    runs = {"line": (sc, replace(fp, follow="line")), "rows": (sc, replace(fp, follow="rows")),
            "novision": (replace(sc, vision=False), replace(fp, follow="rows"))}
    for name, (s_, f_) in runs.items():
        r = run(s_, fuser_params=f_, pilot_params=pp, field=fld)
        res[name] = r
        extra = "" if r.xte_rms_outage_cm is None else \
            f" outage: rms {r.xte_rms_outage_cm:.2f} cm max {r.xte_max_outage_cm:.2f} cm"
        dets = "" if r.detector is None else f"; detector {r.detector}"
        if r.xte_max_after_fault_cm is not None:
            extra += f" after the vision fault: max {r.xte_max_after_fault_cm:.2f} cm"
        print(f"follow {name:9s} true xte to the row centre rms {r.xte_rms_cm:.2f} cm max {r.xte_max_cm:.2f} cm{extra}; "
              f"published xte rms {r.fuser_xte_rms_cm:.2f} cm, largest step {r.xte_step_max_cm:.2f} cm "
              f"(half row {r.row_half_width_cm:.1f} cm; counters {r.gated}{dets})")
    print(f"summary: rows_off_line xte_rms_cm_line={res['line'].xte_rms_cm:.2f} xte_rms_cm_rows={res['rows'].xte_rms_cm:.2f} "
          f"xte_max_cm_line={res['line'].xte_max_cm:.2f} xte_max_cm_rows={res['rows'].xte_max_cm:.2f} "
          f"xte_rms_cm_novision={res['novision'].xte_rms_cm:.2f} xte_step_max_cm_rows={res['rows'].xte_step_max_cm:.2f}")
    return 0
