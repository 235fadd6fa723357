"""`rowpilot eval headland [--seed N] [--difficulty hard]`: simulated soybean headlands.

Scores (issue 9):
- distance error by range, |d̂ − d| / d in % (mean over frames; max printed too), d the distance
  from the camera to the headland line along the vehicle's x axis (seed 002 Table 4 measures Z from
  the camera), in 0-3, 3-7 and 7-10 m; seed 002 §3.1.5: <= 2 / 4 / 6 %, the issue's target half;
- detection precision and recall over frames with the headland in view (camera distance 1-10 m)
  and frames without it (rows running out of view, 16-30 m);
- the closed-loop turn: from ~6 m before the row end the detector and the §2.5 path plan the turn
  once, the pilot's pure pursuit (nodes/pilot, in-process) drives rowpilot.sim's rover along it,
  and the lateral distance from the next row's centre line where the rover's origin re-enters the
  rows (crosses the headland line) is turn_landing_cm.

The truth: rowpilot.sim's `Field.headland_x_m`, the boundary of crop and headland as seed 002
measures it (the "crop row ridge head", §2.1 Fig. 1, positioned from the depth of what is seen,
§2.3.3): each row's far canopy edge of its last plants, median over the rows.

The camera: rowpilot.sim's "seed002-headland" rig (seed 002 eqs. 16-18: the OAK-D-S2 colour lens
2 m up, 30° below the horizontal, 0.5 m ahead of the rear axle) at 640×480 (the 4:3 sensor; the
paper's YOLO input is 640 px). It sees the ground 1.29-45 m ahead of the camera: a headland nearer
than the view's lower edge is out of view and is left out of recall (printed). `--pitch-deg 37`
runs the seed002 lens pitched 37° instead (0.96-11.6 m, the previous eval camera).
Frames without the headland: the same kind of field with 100 m rows, the headland 50-90 m ahead,
beyond the view.
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from rowpilot.evals.common import headland_rig

BINS = ((0.0, 3.0), (3.0, 7.0), (7.0, 10.0))


def view_near_m(rig) -> float:
    """Where the view's lower edge meets the ground ahead of the camera, the image's middle column."""
    from rowpilot.nodes.headland.detect import Calib, geometry

    g = geometry(Calib.from_info(rig.info(0)))
    col = g.gx[:, rig.width // 2]
    return float(np.nanmin(col)) - rig.T()[0, 3]


def _pose_before(field, d_cam_m: float, cam_x_m: float, rng) -> tuple[float, float, float]:
    """A pose with the camera d_cam_m before the headland line, near the centre row, small errors."""
    X = field.headland_x_m - cam_x_m - d_cam_m
    y = float(field.row_shift_m(X)) + float(rng.uniform(-0.08, 0.08))
    yaw = float(np.arctan(field.row_slope(X))) + math.radians(float(rng.uniform(-2.0, 2.0)))
    # keep the camera distance along the vehicle's x axis exact under the yaw
    return X, y, yaw


def make_detector(p):
    from rowpilot.nodes.headland import detect as geo

    if p.detector == "onnx":
        from rowpilot.nodes.headland.onnx_detect import OnnxDetector

        det = OnnxDetector(p)
        return lambda bgr, depth, calib: det.detect(bgr, depth, calib)
    return lambda bgr, depth, calib: geo.detect(bgr, depth, calib, p)


def score_detection(field, rig, p, n_pos: int, n_neg: int, seed: int, verbose: bool = True):
    from rowpilot.nodes.headland.detect import Calib
    from rowpilot.sim import render, truth

    rng = np.random.default_rng([seed, 9])
    calib = Calib.from_info(rig.info(0))
    cam_x = rig.T()[0, 3]
    run = make_detector(p)
    from rowpilot.sim import make_field

    d_pos = np.linspace(1.0, 10.0, n_pos) + rng.uniform(-0.1, 0.1, n_pos)
    d_pos = np.clip(d_pos, 1.0, 10.0)
    d_neg = rng.uniform(50.0, 90.0, n_neg)
    near_m = view_near_m(rig)
    long_field = make_field(field.kind, field.seed, difficulty=field.params.difficulty, row_length_m=100.0) \
        if n_neg else None
    errs: list[tuple[float, float]] = []
    err_m: list[float] = []
    tp = fp = fn = tn = out_of_view = 0
    for i, (d, positive) in enumerate([(d, True) for d in d_pos] + [(d, False) for d in d_neg]):
        fld = field if positive else long_field
        pose = _pose_before(fld, float(d), cam_x, rng)
        bgr, depth = render(fld, pose, rig, seed=1000 * seed + i)
        t = truth(fld, pose, rig)
        d_true = t.headland_distance_m - cam_x
        if positive and d_true < near_m:
            out_of_view += 1
            if verbose:
                print(f"frame {i:2d} with headland: camera distance {d_true:6.3f} m, below the view's lower edge "
                      f"({near_m:.2f} m): not scored")
            continue
        det = run(bgr, depth, calib)
        if positive:
            if det.detected:
                tp += 1
                e = (det.distance_m - cam_x - d_true) / d_true * 100.0
                errs.append((d_true, e))
                err_m.append(det.distance_m - cam_x - d_true)
            else:
                fn += 1
        else:
            fp += int(det.detected)
            tn += int(not det.detected)
        if verbose:
            got = f"{det.distance_m - cam_x:.3f}" if det.detected else f"none ({det.reason})"
            print(f"frame {i:2d} {'with' if positive else 'without'} headland: camera distance {d_true:6.3f} m, "
                  f"detected {got}")
    precision = tp / (tp + fp) if tp + fp else float("nan")
    recall = tp / (tp + fn) if tp + fn else float("nan")
    by_bin = []
    for lo, hi in BINS:
        e = [abs(x) for dd, x in errs if lo <= dd < hi or (hi == 10.0 and dd == 10.0)]
        s = [x for dd, x in errs if lo <= dd < hi or (hi == 10.0 and dd == 10.0)]
        by_bin.append((float(np.mean(e)) if e else float("nan"), float(np.max(e)) if e else float("nan"),
                       float(np.mean(s)) if s else float("nan"), len(e)))
    if err_m and verbose:
        print(f"detected - true (headland_x_m: the rows' far canopy edge, median over rows): mean "
              f"{np.mean(err_m) * 100:+.1f} cm, median |.| {np.median(np.abs(err_m)) * 100:.1f} cm; "
              f"{out_of_view} frames below the view's lower edge not scored")
    return by_bin, precision, recall


def closed_loop_turn(field, rig, p, seed: int, verbose: bool = True, replan_s: float = 0.5) -> float:
    """From ~6 m before the row end the rover drives on the pilot's pure pursuit (nodes/pilot,
    in-process) along the §2.5 path, re-planned from a new frame every replan_s while the row end is
    detected (as the node does) and held after it has left the view; lateral distance (cm) from the
    next row's centre line where the rover's origin re-enters the rows."""
    from rowpilot.nodes.headland.detect import Calib
    from rowpilot.nodes.headland.path import turn_path
    from rowpilot.nodes.pilot import pilot
    from rowpilot.nodes.pilot.params import PilotParams
    from rowpilot.sim import render
    from rowpilot.sim.vehicle import VehicleParams, VehicleState, step

    rng = np.random.default_rng([seed, 17])
    calib = Calib.from_info(rig.info(0))
    cam_x = rig.T()[0, 3]
    run = make_detector(p)
    X, y, yaw = _pose_before(field, 6.0, cam_x, rng)
    y_rows = field.row_y0_m + field.row_shift_m(X)
    k0 = int(np.argmin(np.abs(y_rows - y)))
    y_lane0 = y - field.row_shift_m(X)
    pp, vp = PilotParams(), VehicleParams()
    st = VehicleState(t_s=0.0, x_m=X, y_m=y, yaw_rad=yaw, speed_mps=pp.speed_mps)
    L = field.headland_x_m
    path_xy, tp, plans, next_plan_s = None, None, 0, 0.0
    went_out, prev, dt = False, (st.x_m, st.y_m), 0.1
    for k in range(3000):
        if not went_out and st.t_s >= next_plan_s and st.x_m < L:
            next_plan_s = st.t_s + replan_s
            bgr, depth = render(field, (st.x_m, st.y_m, st.yaw_rad), rig, seed=7 + seed + k)
            det = run(bgr, depth, calib)
            if det.detected and (path_xy is None or det.distance_m >= p.commit_m):
                rows = det.rows
                tp = turn_path((float(det.p_vehicle[0]), float(det.p_vehicle[1])),
                               rows.heading_rad if rows else 0.0, rows.offset_m if rows else 0.0, p)
                c, s = math.cos(st.yaw_rad), math.sin(st.yaw_rad)
                P = tp.points
                path_xy = np.stack([st.x_m + c * P[:, 0] - s * P[:, 1], st.y_m + s * P[:, 0] + c * P[:, 1]], 1)
                plans += 1
        if path_xy is None:
            if verbose:
                print("turn: no headland detected at the start")
            return float("nan")
        now = int(round(st.t_s * 1e9))
        view = pilot.StateView(now, st.x_m, st.y_m, st.yaw_rad, st.speed_mps, True)
        cmd = pilot.command(view, now, pilot.Path(path_xy, now), pp)
        if cmd.speed_mps <= 0:
            break
        st = step(st, cmd.steer_angle_rad, cmd.speed_mps, dt, vp)
        if st.x_m > L + 1.0:
            went_out = True
        if went_out and prev[0] >= L > st.x_m:
            f = (prev[0] - L) / (prev[0] - st.x_m)
            yc = prev[1] + f * (st.y_m - prev[1])
            if field.kind == "cotton":
                # the rover drives between two rows: the next pass is row_spacing_m over from its own
                lanes = (field.row_y0_m[1:] + field.row_y0_m[:-1]) / 2
                k1 = int(np.argmin(np.abs(lanes - (lanes[np.argmin(np.abs(lanes - y_lane0))] + tp.side * p.row_spacing_m))))
                y_next = float(lanes[k1] + field.row_shift_m(L))
            else:
                k1 = int(np.argmin(np.abs(field.row_y0_m - (field.row_y0_m[k0] + tp.side * p.row_spacing_m))))
                y_next = float(field.row_y0_m[k1] + field.row_shift_m(L))
            err_cm = abs(yc - y_next) * 100.0
            # the planned path's own crossing of the headland line on its way back
            i = int(np.argmax(path_xy[:, 0])) + int(np.argmax(path_xy[int(np.argmax(path_xy[:, 0])):, 0] < L))
            g = (path_xy[i - 1, 0] - L) / max(path_xy[i - 1, 0] - path_xy[i, 0], 1e-9)
            path_cm = (path_xy[i - 1, 1] + g * (path_xy[i, 1] - path_xy[i - 1, 1]) - y_next) * 100.0
            if verbose:
                print(f"turn: the planned path re-enters {path_cm:+.1f} cm from the next "
                      f"{'pass' if field.kind == 'cotton' else 'row'}'s centre, the rover "
                      f"{(yc - y_next) * 100:+.1f} cm")
                what = f"pass {k1} (between rows {k1} and {k1 + 1})" if field.kind == "cotton" else f"row {k1}"
                print(f"turn: {tp.pattern} to the {'left' if tp.side > 0 else 'right'}, R = {tp.R:.2f} m, "
                      f"{plans} plans; re-entered the rows {err_cm:.1f} cm from {what}'s centre after {st.t_s:.1f} s")
            return err_cm
        prev = (st.x_m, st.y_m)
    if verbose:
        print("turn: the rover did not come back into the rows")
    return float("nan")


def false_ends_along_row(field, rig, p, seed: int, step_m: float = 1.5, x0_m: float = 3.0,
                         x1_m: float = 50.0, verbose: bool = True) -> tuple[int, int]:
    """Frames every step_m from x0_m to x1_m into the row, the rover on its pass (cotton: between
    the two middle rows), the true row end 10 m or more ahead (beyond what the detector may
    report): every row end reported there is false (plant gaps, noise). Returns (false, frames)."""
    from rowpilot.nodes.headland.detect import Calib
    from rowpilot.sim import render

    calib = Calib.from_info(rig.info(0))
    run = make_detector(p)
    false = n = 0
    for i, X in enumerate(np.arange(x0_m, min(x1_m, field.headland_x_m - 10.0) + 1e-9, step_m)):
        pose = (float(X), float(field.row_shift_m(X)), float(np.arctan(field.row_slope(X))))
        bgr, depth = render(field, pose, rig, seed=1000 * seed + 500 + i)
        det = run(bgr, depth, calib)
        n += 1
        if det.detected:
            false += 1
            if verbose:
                print(f"row x {X:5.1f} m: false row end {det.distance_m:.2f} m ahead "
                      f"({field.headland_x_m - X:.1f} m before the true end)")
    if verbose:
        print(f"false row ends along the row: {false} of {n} frames ({x0_m:.0f}-{x1_m:.0f} m, every {step_m} m)")
    return false, n


# --field cotton: the default graph's field and front camera, and its headland node's parameters
COTTON_SIZE = (320, 240)
COTTON_PARAMS = {"row_spacing_m": 1.828, "crop_feature": "height"}


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval headland", description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", default="default", choices=("default", "hard"))
    ap.add_argument("--frames", type=int, default=24, help="frames with the headland in view")
    ap.add_argument("--negatives", type=int, default=8, help="frames without it")
    ap.add_argument("--detector", default="geometric", choices=("geometric", "onnx"))
    ap.add_argument("--model", default="", help="the .onnx file for --detector onnx")
    ap.add_argument("--pitch-deg", type=float, default=None,
                    help="the seed002 lens pitched this far down instead of the seed002-headland preset (30°)")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="a HeadlandParams value, e.g. --set end_method=bands (repeatable)")
    ap.add_argument("--field", default="soybean", choices=("soybean", "cotton"),
                    help="cotton: the default graph's field, front camera (seed002-headland at 320x240) and "
                         "headland parameters (crop_feature height, row_spacing_m 1.828), plus false row ends "
                         "along the row")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    from rowpilot.nodes.headland.params import HeadlandParams
    from rowpilot.sim import make_field

    import yaml

    over = {}
    for s in a.set:
        k, _, v = s.partition("=")
        over[k.strip()] = yaml.safe_load(v)
    base = COTTON_PARAMS if a.field == "cotton" else {}
    p = HeadlandParams(**{"detector": a.detector, "model_path": a.model, **base, **over})
    field = make_field(a.field, a.seed, difficulty=a.difficulty)
    rig = headland_rig(a.pitch_deg)
    if a.field == "cotton":
        rig = rig.resized(*COTTON_SIZE)
    pitch = a.pitch_deg if a.pitch_deg is not None else 30.0
    print(f"headland eval: {a.field} seed {a.seed} ({a.difficulty}), camera {rig.name} {rig.width}x{rig.height} "
          f"pitched {pitch:.0f} deg down (ground from {view_near_m(rig):.2f} m), detector {a.detector}"
          + (f", {over}" if over else ""))
    by_bin, precision, recall = score_detection(field, rig, p, a.frames, a.negatives, a.seed, not a.quiet)
    for (lo, hi), (mean, mx, bias, n) in zip(BINS, by_bin):
        print(f"distance {lo:.0f}-{hi:.0f} m: mean |error| {mean:.2f} %, max {mx:.2f} %, mean signed "
              f"{bias:+.2f} % over {n} frames")
    landing = closed_loop_turn(field, rig, p, a.seed, not a.quiet)
    extra = ""
    if a.field == "cotton":
        false, n = false_ends_along_row(field, rig, p, a.seed, verbose=not a.quiet)
        extra = f" false_ends={false}/{n}"
    print(f"summary: err_pct_0_3={by_bin[0][0]:.2f} err_pct_3_7={by_bin[1][0]:.2f} err_pct_7_10={by_bin[2][0]:.2f} "
          f"precision={precision:.3f} recall={recall:.3f} turn_landing_cm={landing:.1f}" + extra)
    return 0
