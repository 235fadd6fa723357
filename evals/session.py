"""`rowpilot eval session FILE.mcap [FILE ...]`: score a recorded run against the simulator's truth.

Reads `sim/pose` (the true vehicle state, 50 Hz), `sim/truth` (the field's spec: kind, seed,
difficulty, crop, overrides), `steer/cmd` (the pilot's mode, reason and turns, when recorded) and the
recorder's metadata (drops), and rebuilds the field (rowpilot.sim.make_field). What it scores:

- passes: a pass is a stretch where the rover's reference point (the rear axle centre) is between
  the row ends (0 <= x <= row_length_m) driving one way. Pass k should lie on the centre line
  c_k = c_0 + k * side * pass_step (c_0: the lane the first pass starts in; lanes and pass_step
  from `pass_geometry`: midway between adjacent rows and two rows over, on ridges the furrows and
  one ridge over; side: --side, or the side the second pass lies on). Done: it reached the far row
  end (within `END_M`) without leaving its lane (|xte| < half a lane spacing).
- xte: the reference point's distance from c_k (+ the rows' curve), perpendicular to the rows; RMS
  and max over every pass sample inside the rows.
- turns: direction changes between passes; turn_landing_cm: |xte| where the rover re-enters the
  rows after each turn (the first sample of the next pass), the worst of them.
- wheels_on_crop: episodes (rising edges over time) in which any wheel (rear and front axle, ±track/2;
  the articulated rover's front axle follows the articulation angle) is within the tyre's half
  width (`TYRE_HALF_WIDTH_M`) of a row's centre line between the row ends.
- false_row_ends: a headland turn (where the rover leaves its line by `DEPART_M` after the pilot
  took the turn path) or a row-end stop ("done", "row-end") more than `FALSE_END_M` before the true
  row end of its pass.
- stopped_s: simulated seconds standing still (|speed| < 5 cm/s) between the first move and the
  pilot's "done"; steer_rate_rms_dps: RMS of the actual articulation angle's rate while moving;
  realtime_factor: simulated seconds per wall second (pose stamps against the recorder's receive
  times) over the same span; drops: the recorder's dropped samples plus sequence gaps.

Prints one line per pass, then `summary: passes_done=.. passes_planned=.. turns=..
turn_landing_cm_max=.. xte_rms_cm=.. xte_max_cm=.. wheels_on_crop=.. false_row_ends=.. stopped_s=..
steer_rate_rms_dps=.. realtime_factor=.. drops=..`.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field

import numpy as np

END_M = 1.0             # a pass is done when it reaches this close to the far row end
FALSE_END_M = 2.0       # a turn or row-end stop begun further than this before the row end is false
DEPART_M = 0.10         # a turn begins where the rover is this far across from where the pilot took its path
TYRE_HALF_WIDTH_M = 0.15  # seed 000's rover: the paper gives no tyre width; ours (a 30 cm tyre)
STOPPED_MPS = 0.05
MIN_PASS_M = 2.0        # shorter stretches in the rows (a turn's corner) are no pass
SUMMARY_FIELDS = ("passes_done", "passes_planned", "turns", "turn_landing_cm_max", "xte_rms_cm", "xte_max_cm",
                  "wheels_on_crop", "false_row_ends", "stopped_s", "steer_rate_rms_dps", "realtime_factor",
                  "drops")


@dataclass
class Recording:
    """What a session's files hold, as arrays. pose: (N, 7) t_sim_s, x, y, yaw, speed, steer, wall_s."""

    pose: np.ndarray
    truth: dict | None
    cmd: list[tuple[float, str, str, int]] = field(default_factory=list)  # (t_sim_s, mode, reason, turns)
    drops: int = 0
    track_m: float | None = None  # the vehicle's wheel track, from sim/pose (None: VehicleParams')


def load(paths: list[str], namespace: str = "rover/1") -> Recording:
    from rowpilot.recorder.reader import McapReader, recorder_metadata

    pose, cmd, truth, drops, track = [], [], None, 0, None
    want = {f"{namespace}/sim/pose", f"{namespace}/sim/truth", f"{namespace}/steer/cmd"}
    for path in paths:
        with McapReader(path) as rd:
            notes = recorder_metadata(rd.summary())
            drops += sum(int(k.get("dropped", 0)) + int(k.get("seq_gaps", 0)) for k in notes.get("keys", {}).values())
            for m in rd.messages(topics=want):
                t = m.channel.topic
                d = json.loads(bytes(m.data))
                if t.endswith("/sim/pose"):
                    pose.append((d["stamp_ns"] * 1e-9, d["x_m"], d["y_m"], d["yaw_rad"], d.get("speed_mps", 0.0),
                                 d.get("steer_rad", 0.0), m.log_time * 1e-9))
                    track = track or d.get("track_m")
                elif t.endswith("/sim/truth"):
                    truth = truth or d
                else:
                    cmd.append((d["stamp_ns"] * 1e-9, d.get("mode", ""), d.get("reason", ""), int(d.get("turns") or 0)))
    P = np.asarray(pose, float).reshape(-1, 7)
    P = P[np.argsort(P[:, 0], kind="stable")]
    return Recording(P, truth, sorted(cmd), drops, track)


def field_of(truth: dict):
    """The field a Truth message was computed on."""
    from rowpilot.sim.world import field_from

    return field_from(truth["field_kind"], int(truth["seed"]), truth.get("difficulty", "default"),
                      truth.get("crop", "") or "", truth.get("field_overrides") or {})


def pass_geometry(fld) -> tuple[np.ndarray, float, float]:
    """The lines a pass can follow (lateral positions, field y at x = 0 before the rows' curve),
    their spacing, and the step from one pass to the next. On ridges (soybean): the furrows
    between the ridges, one ridge over (the rover straddles a furrow, wheels on the ridges' flanks).
    Elsewhere: midway between adjacent rows, two rows over (the rover drives between two rows; the
    next pass's wheel tracks clear the last pass's rows)."""
    p, r = fld.params, np.sort(fld.row_y0_m)
    k = int(getattr(p, "rows_per_ridge", 1))
    if getattr(p, "ridge_spacing_m", 0.0) > 0 and k > 1 and r.size >= 2 * k:
        ridges = r[: r.size - r.size % k].reshape(-1, k).mean(axis=1)
        return (ridges[1:] + ridges[:-1]) / 2, float(p.ridge_spacing_m), float(p.ridge_spacing_m)
    spacing = float(np.median(np.diff(r))) if r.size > 1 else 1.0
    return (r[1:] + r[:-1]) / 2, spacing, 2 * spacing


def lanes(fld) -> np.ndarray:
    """pass_geometry's lines."""
    return pass_geometry(fld)[0]


def wheel_points(P: np.ndarray, model: str = "articulated", track_m: float | None = None) -> np.ndarray:
    """(N, 4, 2) wheel contact points (rear left, rear right, front left, front right), field frame."""
    from rowpilot.sim.vehicle import VehicleParams

    vp = VehicleParams(model=model)
    x, y, yaw, steer = P[:, 1], P[:, 2], P[:, 3], P[:, 5]
    h = (vp.track_m if track_m is None else track_m) / 2
    rear = np.stack([x, y], 1)
    if model == "articulated":
        joint = rear + vp.lr_m * np.stack([np.cos(yaw), np.sin(yaw)], 1)
        fyaw = yaw + steer
        front = joint + vp.lf_m * np.stack([np.cos(fyaw), np.sin(fyaw)], 1)
    else:
        fyaw = yaw
        front = rear + vp.wheelbase_m * np.stack([np.cos(yaw), np.sin(yaw)], 1)
    out = []
    for c, a in ((rear, yaw), (front, fyaw)):
        n = np.stack([-np.sin(a), np.cos(a)], 1)
        out += [c + h * n, c - h * n]
    return np.stack(out, 1)


def on_crop(fld, pts: np.ndarray, half_width_m: float = TYRE_HALF_WIDTH_M) -> np.ndarray:
    """(N,) True where any of the (N, W, 2) wheel points is over a row between its ends."""
    x, y = pts[..., 0], pts[..., 1]
    yl = y - fld.row_shift_m(x)
    d = np.min(np.abs(yl[..., None] - fld.row_y0_m[None, None, :]), axis=-1)
    inside = (x >= 0.0) & (x <= fld.params.row_length_m)
    return np.any((d < half_width_m) & inside, axis=1)


def episodes(flags: np.ndarray) -> int:
    """Rising edges of a boolean series (a run that starts at the first sample counts too)."""
    f = np.asarray(flags, bool)
    return int(f[0]) + int(np.sum(f[1:] & ~f[:-1])) if f.size else 0


def _segments(P: np.ndarray, length_m: float) -> list[np.ndarray]:
    """Index arrays of the passes: runs inside the rows (0 <= x <= length) driving one way."""
    inside = (P[:, 1] >= 0.0) & (P[:, 1] <= length_m)
    way = np.sign(np.cos(P[:, 3]))
    segs, start = [], None
    for i in range(len(P) + 1):
        cut = i == len(P) or not inside[i] or (start is not None and way[i] != way[start])
        if cut and start is not None:
            idx = np.arange(start, i)
            if np.ptp(P[idx, 1]) >= MIN_PASS_M:
                segs.append(idx)
            start = None
        if i < len(P) and inside[i] and start is None:
            start = i
    return segs


def score(rec: Recording, passes_planned: int | None = None, side: int | None = None,
          pass_step_m: float | None = None, model: str = "articulated", out=sys.stdout) -> dict:
    P = rec.pose
    if rec.truth is None or len(P) < 2:
        raise SystemExit("eval session: the recording needs sim/truth and sim/pose messages "
                         f"(found {'a' if rec.truth else 'no'} truth and {len(P)} poses)")
    fld = field_of(rec.truth)
    fp = fld.params
    length = float(fp.row_length_m)
    L, spacing, step = pass_geometry(fld)
    step = pass_step_m if pass_step_m is not None else step
    lat = P[:, 2] - fld.row_shift_m(P[:, 1])          # lateral position with the rows' curve taken out
    cosr = np.cos(np.arctan(fld.row_slope(P[:, 1])))  # to the distance perpendicular to the rows
    segs = _segments(P, length)
    # the span that is scored: from the first move to the pilot's "done" (or the end)
    moving = np.abs(P[:, 4]) >= STOPPED_MPS
    i0 = int(np.argmax(moving)) if moving.any() else 0
    t_done = next((c[0] for c in rec.cmd if c[2] == "done"), None)
    i1 = len(P) if t_done is None else max(i0 + 1, int(np.searchsorted(P[:, 0], t_done)))
    span = np.arange(i0, i1)

    res: dict = {}
    c0 = None
    if segs:
        first = segs[0][P[segs[0], 1] - P[segs[0][0], 1] <= 2.0] if len(segs[0]) else segs[0]
        c0 = float(L[np.argmin(np.abs(L - np.median(lat[first])))]) if L.size else float(np.median(lat[first]))
        if side is None:
            side = 1
            if len(segs) > 1:
                side = 1 if np.median(lat[segs[1]]) >= c0 else -1
    all_e, landings, done = [], [], 0
    turns = 0
    for k, idx in enumerate(segs):
        ck = c0 + k * side * step
        e = (lat[idx] - ck) * cosr[idx]
        way = 1 if math.cos(P[idx[0], 3]) >= 0 else -1
        far = length if way > 0 else 0.0
        reached = abs(P[idx[-1], 1] - far) <= END_M
        ok = reached and np.max(np.abs(e)) < spacing / 2
        done += int(ok)
        all_e.append(e)
        land = ""
        if k > 0 and way != (1 if math.cos(P[segs[k - 1][0], 3]) >= 0 else -1):
            turns += 1
            landings.append(abs(e[0]))
            land = f" landing_cm={abs(e[0]) * 100:.1f}"
        wheels = episodes(on_crop(fld, wheel_points(P[idx], model, rec.track_m)))
        print(f"pass {k + 1}: {'+x' if way > 0 else '-x'} centre {ck:+.3f} m, x {P[idx[0], 1]:.1f} -> "
              f"{P[idx[-1], 1]:.1f} m, done={int(ok)}, xte_rms_cm={np.sqrt(np.mean(e ** 2)) * 100:.2f} "
              f"xte_max_cm={np.max(np.abs(e)) * 100:.2f} wheels_on_crop={wheels}{land}", file=out)
    e = np.concatenate(all_e) if all_e else np.zeros(0)
    res["passes_done"] = done
    res["passes_planned"] = passes_planned if passes_planned is not None else len(segs)
    res["turns"] = turns
    res["turn_landing_cm_max"] = float(np.max(landings) * 100) if landings else float("nan")
    res["xte_rms_cm"] = float(np.sqrt(np.mean(e ** 2)) * 100) if e.size else float("nan")
    res["xte_max_cm"] = float(np.max(np.abs(e)) * 100) if e.size else float("nan")
    res["wheels_on_crop"] = episodes(on_crop(fld, wheel_points(P, model, rec.track_m)))
    res["false_row_ends"] = false_row_ends(rec, length, lat)
    dt = np.diff(P[span, 0]) if span.size > 1 else np.zeros(0)
    res["stopped_s"] = float(np.sum(dt[~moving[span][:-1]])) if dt.size else 0.0
    mv = moving[span][:-1] & (dt > 0) if dt.size else np.zeros(0, bool)
    rate = np.diff(P[span, 5])[mv] / dt[mv] if dt.size else np.zeros(0)
    res["steer_rate_rms_dps"] = float(np.degrees(np.sqrt(np.mean(rate ** 2)))) if rate.size else 0.0
    wall = P[span[-1], 6] - P[span[0], 6] if span.size > 1 else 0.0
    res["realtime_factor"] = float((P[span[-1], 0] - P[span[0], 0]) / wall) if wall > 0 else float("nan")
    res["drops"] = rec.drops
    print("summary: " + " ".join(f"{k}={_fmt(res[k])}" for k in SUMMARY_FIELDS), file=out)
    return res


def false_row_ends(rec: Recording, length_m: float, lat: np.ndarray) -> int:
    """Headland turns and row-end stops that begin inside the rows more than FALSE_END_M before
    the true row end of the pass. A turn begins where the rover leaves its line (DEPART_M across it
    from where it was when the pilot took the turn path: the pilot takes it up to a look-ahead
    before the turn proper); a stop ("done", "row-end") where the rover is when it is commanded."""
    P = rec.pose
    n, prev = 0, None
    for t, mode, reason, _ in rec.cmd:
        turn = mode == "headland" and prev is not None and prev[0] != "headland"
        stop = reason in ("done", "row-end") and (prev is None or prev[1] != reason)
        prev = (mode, reason)
        if not (turn or stop):
            continue
        i = min(int(np.searchsorted(P[:, 0], t)), len(P) - 1)
        if turn:
            off = np.nonzero(np.abs(lat[i:] - lat[i]) > DEPART_M)[0]
            if not off.size:
                continue
            i += int(off[0])
        x, way = P[i, 1], math.cos(P[i, 3])
        before = (length_m - x) if way >= 0 else x
        if 0.0 <= x <= length_m and before > FALSE_END_M:
            n += 1
    return n


def _fmt(v) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval session", description=__doc__.splitlines()[0])
    ap.add_argument("recordings", nargs="+", help="the session's MCAP files (a split session: all of them, in order)")
    ap.add_argument("--passes", type=int, default=None, help="passes planned (default: the passes found)")
    ap.add_argument("--side", choices=("left", "right"), default=None,
                    help="the side of the first pass the others lie on (default: where the second pass is)")
    ap.add_argument("--pass-step-m", type=float, default=None, help="lateral step between passes (default: two rows)")
    ap.add_argument("--model", choices=("articulated", "front_steer"), default="articulated",
                    help="the simulated vehicle (its wheels)")
    ap.add_argument("--namespace", default="rover/1")
    a = ap.parse_args(argv)
    side = None if a.side is None else (1 if a.side == "left" else -1)
    score(load(a.recordings, a.namespace), a.passes, side, a.pass_step_m, a.model)
    return 0
