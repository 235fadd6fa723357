"""`rowpilot eval guidance --turn [--seed N] [--difficulty hard]`: a whole headland turn in closed loop.

Issue 9 (pilot side): the rover follows its row on RTK towards the headland of rowpilot.sim's
soybean field, the headland node's algorithm (nodes/headland: `detect`, `track_step`, `plan`,
`to_message`, on frames rendered at the rover's true pose; or, `headland="truth"`, the same §2.5
`turn_path` planned from the simulator's row end, for the fast test) publishes its HeadlandMsg, the pilot
holds the path through the turn (pilot.offer / pilot.step), counts the turn when it is done, the
fuser moves its guidance line to the row the rover came into and turns it round, and the pilot
follows that row. Scored against truth, `after_m` after the rover re-entered the rows:

* `turn_end_xte_cm`: the rover's distance from the next row's centre line at the end (the row the
  path was planned into: the middle row of the adjacent ridge, +-row_spacing_m of the headland
  node, the side the path ends on), and its RMS over the last 5 m (`turn_end_rms_cm`);
* `turn_end_heading_deg`: the rover's heading against that row's, driven the other way;
* `turn_landing_cm`: where the rover re-entered the rows (crossed the headland line), as
  `rowpilot eval headland` scores it;
* `line_index`, `direction`: the fuser's followed row after the turn (+-1 on a 1.1 m spacing) and
  its direction (-1: the way back).

The loop is evals/guidance.py `run`'s (vehicle, receiver, NMEA parser, fuser, pilot, PGN 254 bytes, 200 ms
watchdog, 50 Hz physics); vision off (RTK only: issue 9's subject is the turn).

`--turn --follow rows` (`follow_rows_scenario`, issue 8's recorded failure): the default graph's
case instead: cotton (0.914 m rows; the followed line is the centre of the two rows the rover
straddles, the headland's row_spacing_m 1.828: the turn goes into the pass two rows over, right,
as the recorded run), a straight AB line the rows wander off, the fuser with follow "rows" and
sigma 0.02 m / 0.02 rad (the defaults, as graph.yaml) on evals/common.py VisionModel's lines of the pass the rover is in (10 Hz, 0.1 s
late, seen 1.2 m ahead, only in the rows and within 20 deg of them), the truth headland (no
rendering), 40 m of pass before the row end, and `window_rms_cm` / `window_max_cm`: the true
offset from the new pass's centre 20-40 m after re-entry. The camera is the
headland evaluation's (seed002 lens, 640x480, pitched 37 deg); a frame every `frame_period_s`
while the headland line is 0.5-12 m ahead and no turn is under way (the node runs on every frame;
frames outside that window would find nothing, so they are skipped to save the render time).
"""
from __future__ import annotations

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
from rowpilot.nodes.fuser.node import to_message as state_message
from rowpilot.nodes.fuser.params import FuserParams
from rowpilot.nodes.pilot import pilot
from rowpilot.nodes.pilot.node import headland_path
from rowpilot.nodes.pilot.params import PilotParams


@dataclass(frozen=True)
class TurnScenario:
    seed: int = 0
    difficulty: str = "default"
    start_before_m: float = 16.0  # the rover starts this far before the headland line, in the row
    after_m: float = 10.0  # scored this far after re-entering the rows
    frame_period_s: float = 0.5
    speed_kmh: float = 3.0
    max_s: float = 200.0
    velocity_noise_mps: float = 0.05
    headland: str = "detector"  # "detector": rendered frames through nodes/headland; "truth": the sim's row end, planned by nodes/headland/path.py
    count_turns: bool = True  # False: the fuser is not told the turn is done (commands without SteerCmd.turns), as before
    field: str = "soybean"  # "cotton": the default graph's field (0.914 m rows, the rover straddles one; the turn goes into the pass two rows over)
    vision: bool = False  # the rows' centre line fused (common.VisionModel on the pass the rover straddles), in the rows only
    seen_x_m: float = 1.2  # --vision: where ahead the modelled camera sees the line (RowsMsg.seen_x_m)
    guidance: str = "map"  # "map": the followed row mapped; "ab": a straight AB line along its two ends (the rows wander off it; the default graph's)
    turn_side: str = ""  # HeadlandParams.turn ("left" / "right"); "": its default
    score_from_m: float = 0.0  # the window [score_from_m, after_m] after re-entry scored by window_rms_cm / window_max_cm


@dataclass(frozen=True)
class TurnResult:
    end_xte_cm: float  # signed, + = left of the next row's centre line as driven
    end_rms_cm: float  # over the last 5 m
    end_heading_deg: float
    landing_cm: float
    line_index: int
    direction: int
    turns: int
    frames: int
    plans: int
    duration_s: float
    pattern: str
    log: tuple
    window_rms_cm: float = math.nan  # true offset from the next pass's centre, RMS over [score_from_m, after_m] after re-entry
    window_max_cm: float = math.nan  # ... its largest magnitude there


def run_turn(sc: TurnScenario, fuser_params: FuserParams | None = None,
             pilot_params: PilotParams | None = None) -> TurnResult:
    from rowpilot.nodes.headland.detect import Calib, HeadlandTrack, detect, track_step
    from rowpilot.evals.common import headland_rig
    from rowpilot.nodes.headland.params import HeadlandParams
    from rowpilot.nodes.headland.report import plan, to_message as headland_message
    from rowpilot.sim import gnss as simgnss
    from rowpilot.sim import render
    from rowpilot.sim import vehicle as simveh
    from rowpilot.sim.field import make_field
    from rowpilot.geodesy import enu_to_geodetic

    if sc.field not in ("soybean", "cotton"):
        raise ValueError(f"field: expected 'soybean' or 'cotton', found {sc.field!r}")
    cotton = sc.field == "cotton"
    fld = make_field(sc.field, sc.seed, difficulty=sc.difficulty)
    hp = HeadlandParams()
    if cotton:  # the default graph's headland: into the pass two rows over
        hp = replace(hp, row_spacing_m=2.0 * float(fld.row_spacing_m))
    if sc.turn_side:
        hp = replace(hp, turn=sc.turn_side)
    rig = headland_rig()
    calib = Calib.from_info(rig.info(0))
    L_end = float(fld.headland_x_m)
    datum_t = (fld.params.lat0_deg, fld.params.lon0_deg, fld.params.alt0_m)
    datum = Datum(*datum_t)
    # the followed row: soybean, the centre ridge's middle row (start_pose's), its parallels every
    # headland row_spacing_m (the ridge spacing): the rows a turn goes into; cotton, the centre line
    # between the two rows the rover straddles, its parallels every 0.914 m row spacing (the fuser's)
    y_rows0 = np.asarray(fld.row_y0_m)
    if cotton:
        y_rows0 = 0.5 * (y_rows0[:-1] + y_rows0[1:])
    k0 = int(np.argmin(np.abs(y_rows0)))
    xs = np.arange(-20.0, L_end + 20.0, 0.5)
    lat, lon, _ = enu_to_geodetic(xs, y_rows0[k0] + fld.row_shift_m(xs), 0.0, *datum_t)
    e, n, _ = datum.to_enu(lat, lon)
    spacing = float(hp.row_spacing_m)
    fuser_spacing = float(fld.row_spacing_m) if cotton else spacing
    fp = replace(fuser_params or FuserParams(), guidance="map", row_spacing_m=fuser_spacing,
                 datum_lat_deg=datum.lat_deg, datum_lon_deg=datum.lon_deg, datum_alt_m=datum.alt_m,
                 use_rows=sc.vision, use_edge=False)
    vp = simveh.VehicleParams()
    fp = replace(fp, antenna_x_m=vp.antenna_xyz_m[0], antenna_y_m=vp.antenna_xyz_m[1])
    pp = replace(pilot_params or PilotParams(), speed_mps=sc.speed_kmh / 3.6)
    if sc.guidance == "map":
        guide = GuidanceLine.from_path(np.stack([e, n], axis=1), fuser_spacing)
    elif sc.guidance == "ab":  # as guidance.run's: A and B at the two ends of the row, at its start's y
        a_xy = enu_to_geodetic(np.array([xs[0], xs[-1]]), np.full(2, y_rows0[k0]), 0.0, *datum_t)
        ea, na, _ = datum.to_enu(a_xy[0], a_xy[1])
        guide = GuidanceLine.from_points((ea[0], na[0]), (ea[1], na[1]), fuser_spacing, "ab")
    else:
        raise ValueError(f"guidance: expected 'map' or 'ab', found {sc.guidance!r}")
    st = fuser.with_line(fuser.empty(fp), guide)
    vis = VisionModel(np.random.default_rng([sc.seed, 10]))
    if sc.difficulty == "hard":
        vis = replace(vis, sigma_white_m=2 * vis.sigma_white_m, sigma_white_rad=2 * vis.sigma_white_rad,
                      sigma_slow_m=2 * vis.sigma_slow_m, p_drop=2 * vis.p_drop, p_outlier=2 * vis.p_outlier)
    vision_every = PHYSICS_HZ // 10
    pending_vision: list = []

    x0 = L_end - sc.start_before_m
    veh = simveh.VehicleState(x_m=x0, y_m=float(y_rows0[k0] + fld.row_shift_m(x0)),
                              yaw_rad=float(np.arctan(fld.row_slope(x0))))
    gp = gnss_params_for(sc.difficulty, None)
    gstate = simgnss.GnssState(seed=sc.seed)
    vel_rng = np.random.default_rng([sc.seed, 21])
    decoder, nparams, parser = nmea.Decoder(), nmea.NmeaParams(), protocol.ParserState()
    track, turn = HeadlandTrack.empty(), pilot.Turn()
    wheel_cmd = (0.0, 0.0, -1.0)
    dt = 1.0 / PHYSICS_HZ
    t0_ns = 1_780_315_200 * NS
    frames = plans = seq = 0
    next_frame = 0.0
    went_out, landing, pattern, side = False, math.nan, "", 0
    reentry_x, tail = None, []
    log = []
    last_turns = 0
    for i in range(1, int(sc.max_s * PHYSICS_HZ) + 1):
        t = i * dt
        now_ns = t0_ns + int(round(t * NS))
        fresh = t - wheel_cmd[2] <= 0.2
        prev = (veh.x_m, veh.y_m)
        veh = simveh.step(veh, wheel_cmd[0] if fresh else veh.target_rad, wheel_cmd[1] if fresh else 0.0, dt, vp)
        if veh.x_m > L_end + 1.0:
            went_out = True
        if went_out and reentry_x is None and prev[0] >= L_end > veh.x_m:
            f = (prev[0] - L_end) / (prev[0] - veh.x_m)
            y_next = float(y_rows0[_next_row(y_rows0, k0, side, spacing)] + fld.row_shift_m(L_end))
            landing = (prev[1] + f * (veh.y_m - prev[1]) - y_next) * 100.0
            reentry_x = veh.x_m
        if i % (PHYSICS_HZ // GNSS_HZ) == 0:
            vel = np.asarray(simveh.antenna_velocity(veh, vp)) + vel_rng.normal(0.0, sc.velocity_noise_mps, 2)
            gstate, data, _ = simgnss.epoch(gstate, now_ns, simveh.antenna_position(veh, vp), vel,
                                            veh.yaw_rad, datum_t, gp)
            decoder, fixes = nmea.feed(decoder, data, nparams, idle=True)
            for fx in fixes:
                st, _ = fuser.on_gnss(st, gnss_obs(fix_to_message(fx, now_ns), now_ns), fp)
        ahead = L_end - veh.x_m
        if t >= next_frame and turn.phase in ("none", "pending") and 0.5 <= ahead <= 12.0 \
                and math.cos(veh.yaw_rad) > 0.5:
            next_frame = t + sc.frame_period_s
            frames += 1
            if sc.headland == "truth":
                msg = _truth_headland(fld, veh, rig, hp, now_ns, centre=cotton)
            else:
                bgr, depth = render(fld, (veh.x_m, veh.y_m, veh.yaw_rad), rig, seed=1000 * sc.seed + frames)
                det = detect(bgr, depth, calib, hp)
                track, confirmed = track_step(track, det, hp)
                tp = plan(det, hp) if confirmed else None
                msg = headland_message(now_ns, det, confirmed, track.machine.state, calib, hp, tp)
            out = fuser.output(st, now_ns, fp)
            if out is not None and msg is not None and msg.path_x_m:
                plans += 1
                pattern, side = msg.pattern, (1 if msg.turn == "left" else -1)
                before = turn.phase
                turn = pilot.offer(turn, headland_path(msg, state_message(out)), _view(out), pp)
                if turn.phase != before:
                    log.append(f"t={t:6.2f} s: headland {msg.distance_m:.2f} m ahead, path offered ({msg.pattern}, "
                               f"{msg.turn}): {before} -> {turn.phase}")
        if sc.vision and i % vision_every == 0 and veh.x_m <= L_end - 0.5:
            m = _vision(vis, fld, veh, y_rows0[k0], float(fld.row_spacing_m), vision_every / PHYSICS_HZ)
            if m is not None:
                pending_vision.append((t + 0.1, fuser.LineObs(now_ns, "rows", m[0], m[1], m[2], sc.seen_x_m)))
        while pending_vision and pending_vision[0][0] <= t + 1e-9:
            st, _ = fuser.on_line(st, pending_vision.pop(0)[1], fp)
        if i % (PHYSICS_HZ // PILOT_HZ) == 0:
            out = fuser.output(st, now_ns, fp)
            before = turn.phase
            turn, cmd = pilot.step(turn, None if out is None else _view(out), now_ns, pp)
            if turn.phase != before:
                log.append(f"t={t:6.2f} s: x={veh.x_m:6.2f} m: turn {before} -> {turn.phase} (turns {cmd.turns})")
            st = fuser.on_command(st, fuser.CommandObs(now_ns, cmd.speed_mps, cmd.curvature_1pm,
                                                       cmd.turns if sc.count_turns else None), fp)
            if cmd.turns != last_turns:
                last_turns = cmd.turns
                o = fuser.output(st, now_ns, fp)
                log.append(f"t={t:6.2f} s: fuser follows row {o.line_index} direction {o.line_direction:+d}")
            wire = protocol.encode_cmd(cmd.steer_angle_rad, cmd.speed_mps, cmd.steer_on, cmd.xte_m)
            parser, frs, _ = protocol.parse(parser, wire)
            for fr in frs:
                if isinstance(fr, protocol.SteerData):
                    wheel_cmd = (fr.steer_angle_rad if fr.steer_on else veh.target_rad, fr.speed_mps, t)
            if cmd.speed_mps <= 0.0 and t > 2.0 and wheel_cmd[1] <= 0.0 and abs(veh.speed_mps) < 1e-3:
                log.append(f"t={t:6.2f} s: stopped ({cmd.reason})")
                break
        if reentry_x is not None:
            k1 = _next_row(y_rows0, k0, side, spacing)
            y_row = float(y_rows0[k1] + fld.row_shift_m(veh.x_m))
            slope = float(fld.row_slope(veh.x_m))
            # signed, left of the row as driven back (-x): the row frame's right
            d = -(veh.y_m - y_row) / math.sqrt(1.0 + slope * slope)
            head = float(np.rad2deg(math.remainder(veh.yaw_rad - (math.atan(slope) + math.pi), 2 * math.pi)))
            tail.append((reentry_x - veh.x_m, d, head))
            if reentry_x - veh.x_m >= sc.after_m:
                break
    out = fuser.output(st, t0_ns + int(round(t * NS)), fp)
    if not tail:
        return TurnResult(math.nan, math.nan, math.nan, landing, out.line_index, out.line_direction, last_turns,
                          frames, plans, t, pattern, tuple(log + ["the rover did not come back into the rows"]))
    arr = np.asarray(tail)
    last5 = arr[arr[:, 0] >= arr[-1, 0] - 5.0]
    win = arr[arr[:, 0] >= sc.score_from_m]
    w_rms = float(100 * np.sqrt(np.mean(win[:, 1] ** 2))) if len(win) else math.nan
    w_max = float(100 * np.max(np.abs(win[:, 1]))) if len(win) else math.nan
    return TurnResult(float(100 * arr[-1, 1]), float(100 * np.sqrt(np.mean(last5[:, 1] ** 2))), float(arr[-1, 2]),
                      float(landing), out.line_index, out.line_direction, last_turns, frames, plans, t, pattern,
                      tuple(log), w_rms, w_max)


def _vision(vis, fld, veh, y_mid0: float, spacing: float, dt: float):
    """The modelled rows line (common.VisionModel) of the pass the rover straddles: the centre
    line nearest to it of those every `spacing` from y_mid0 (+ the rows' shift), as driven (either
    way along the rows); None when the rover is not within 20 deg of the rows or nothing is seen."""
    slope = float(fld.row_slope(veh.x_m))
    row_dir = math.atan(slope)
    phi = math.remainder(row_dir - veh.yaw_rad, 2 * math.pi)
    back = abs(phi) > 0.5 * math.pi
    if back:
        phi = math.remainder(phi + math.pi, 2 * math.pi)
    if abs(phi) > math.radians(20.0):
        return None
    u = (veh.y_m - y_mid0 - float(fld.row_shift_m(veh.x_m))) / spacing
    d = (u - round(u)) * spacing / math.sqrt(1.0 + slope * slope)  # left of the line as the rows run (+x)
    return vis.measure(-d if back else d, phi, dt)


def _truth_headland(fld, veh, rig, hp, now_ns, centre: bool = False):
    """HeadlandMsg of a perfect detector: the row end (the headland line on the vehicle's x axis)
    and the rows' heading and offset from the simulator's truth, in the camera's 1.5-10 m, turned
    into the §2.5 path by nodes/headland/path.py. centre: the followed line is the centre between
    the two rows nearest the rover on either side (cotton: it straddles one pass), not the nearest row."""
    from rowpilot.messages.headland import HeadlandMsg
    from rowpilot.nodes.headland.path import turn_path
    from rowpilot.sim import truth

    t = truth(fld, (veh.x_m, veh.y_m, veh.yaw_rad), rig)
    d = t.headland_distance_m
    cam_x = rig.T()[0, 3]
    if d is None or not (1.5 <= d - cam_x <= 10.0):
        return None
    heading = t.rows[0].heading_rad if t.rows else 0.0
    near = min(t.rows, key=lambda r: abs(r.offset_m)) if t.rows else None
    off = float(near.offset_m if near else 0.0)
    if centre and t.rows:
        left = [r.offset_m for r in t.rows if r.offset_m >= 0.0]
        right = [r.offset_m for r in t.rows if r.offset_m < 0.0]
        if left and right:
            off = 0.5 * (min(left) + max(right))
    tp = turn_path((float(d), 0.0), float(heading), off, hp)
    return HeadlandMsg(stamp_ns=int(now_ns), detected=True, state="guidance", distance_m=float(d), x_m=float(d),
                       y_m=0.0, turn="left" if tp.side > 0 else "right", pattern=tp.pattern, radius_m=tp.R,
                       path_x_m=[float(v) for v in tp.points[:, 0]], path_y_m=[float(v) for v in tp.points[:, 1]])


def _next_row(y_rows0, k0, side, spacing) -> int:
    """The row the turn goes into: the one nearest to the followed row +- spacing (side +1 left)."""
    return int(np.argmin(np.abs(y_rows0 - (y_rows0[k0] + side * spacing))))


def _view(out) -> pilot.StateView:
    return pilot.StateView(out.stamp_ns, float(out.x[0]), float(out.x[1]), float(out.x[2]), float(out.x[3]),
                           out.valid, out.xte_m, out.heading_error_rad, out.xte_sigma_m, out.line_curvature_1pm)


GRAPH_VISION_SIGMA = (0.02, 0.02)  # graph.yaml's fuser: sigma_vision_lateral_m, sigma_vision_heading_rad (the defaults)


def follow_rows_scenario(seed: int = 0, difficulty: str = "default") -> TurnScenario:
    """`--turn --follow rows`: the default graph's case: cotton, a straight AB line (the rows wander
    off it), the rows' modelled vision fused,
    40 m of the pass before the row end, a right turn (the recorded run's: line_index -2), scored
    20-40 m after re-entry (truth headland, no render)."""
    return TurnScenario(seed=seed, difficulty=difficulty, field="cotton", vision=True, headland="truth",
                        start_before_m=40.0, after_m=40.0, score_from_m=20.0, turn_side="right",
                        guidance="ab")


def main_turn(seed: int, difficulty: str, pilot_params: PilotParams, quiet: bool = False,
              follow: str | None = None, fuser_params: FuserParams | None = None) -> int:
    fp = fuser_params or FuserParams()
    if follow == "rows":
        sc = follow_rows_scenario(seed, difficulty)
        fp = replace(fp, follow="rows", sigma_vision_lateral_m=GRAPH_VISION_SIGMA[0],
                     sigma_vision_heading_rad=GRAPH_VISION_SIGMA[1])
    else:
        sc = TurnScenario(seed=seed, difficulty=difficulty)
        if follow is not None:
            fp = replace(fp, follow=follow)
    r = run_turn(sc, fuser_params=fp, pilot_params=pilot_params)
    if not quiet:
        for line in r.log:
            print(line)
    what = "modelled rows vision, " if sc.vision else ""
    print(f"turn: {sc.field} seed {seed} ({difficulty}), {what}fuser follow {fp.follow}, {r.pattern} turn, "
          f"{r.frames} frames, {r.plans} paths offered, "
          f"{r.duration_s:.1f} s; fuser row {r.line_index} direction {r.direction:+d} after {r.turns} turn(s)")
    print(f"turn: re-entered the rows {r.landing_cm:+.1f} cm from the next row's centre; {sc.after_m:g} m later "
          f"{r.end_xte_cm:+.1f} cm (RMS over the last 5 m {r.end_rms_cm:.1f} cm), heading {r.end_heading_deg:+.2f} deg")
    extra = ""
    if sc.score_from_m > 0.0:
        print(f"turn: true offset from the next pass's centre {sc.score_from_m:g}-{sc.after_m:g} m after re-entry: "
              f"RMS {r.window_rms_cm:.1f} cm, max {r.window_max_cm:.1f} cm")
        extra = f" turn_window_rms_cm={r.window_rms_cm:.1f} turn_window_max_cm={r.window_max_cm:.1f}"
    print(f"summary: turn_end_xte_cm={abs(r.end_xte_cm):.1f} turn_end_rms_cm={r.end_rms_cm:.1f} "
          f"turn_end_heading_deg={abs(r.end_heading_deg):.2f} turn_landing_cm={abs(r.landing_cm):.1f} "
          f"line_index={r.line_index} direction={r.direction}{extra}")
    return 0
