"""A recorded run of the default graph against the simulator: the headland turn, end to end.

    python -m rowpilot.evals.headland_session out/session_000.mcap [--kind cotton --seed 0]

Reads `sim/pose` (the true vehicle pose), `headland` and `steer/cmd` from the recording (the
recorder's keys must include them) and prints: every confirmed row end reported, where it puts the
end in the field frame against the truth (rowpilot.sim `Field.headland_x_m`) and how many lie more
than 1 m off (false ends); the pilot's mode changes and turn count; where the rover leaves its pass
(10 cm off) against the true row end; where it re-enters the rows (crosses the headland line
driving back) and how far that is from the nearest pass's centre line (cotton: midway between two
rows) — the turn's landing; and the cross-track error to that pass afterwards.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


def load(path: str, namespace: str = "rover/1"):
    from rowpilot.recorder.reader import McapReader

    pose, head, cmd = [], [], []
    with McapReader(path) as rd:
        for m in rd.messages():
            t = m.channel.topic
            if t == f"{namespace}/sim/pose":
                d = json.loads(bytes(m.data))
                pose.append((d["stamp_ns"] * 1e-9, d["x_m"], d["y_m"], d["yaw_rad"]))
            elif t == f"{namespace}/headland":
                head.append(json.loads(bytes(m.data)))
            elif t == f"{namespace}/steer/cmd":
                d = json.loads(bytes(m.data))
                cmd.append((d["stamp_ns"] * 1e-9, d["mode"], d.get("turns"), d["reason"]))
    return np.asarray(pose, float), head, cmd


def report(path: str, kind: str = "cotton", seed: int = 0, difficulty: str = "default") -> dict:
    from rowpilot.sim import make_field

    field = make_field(kind, seed, difficulty=difficulty)
    L = field.headland_x_m
    T, head, cmd = load(path)
    if T.size == 0:
        raise SystemExit(f"{path}: no sim/pose messages")
    t0 = T[0, 0]
    out: dict = {}

    def at(ts):
        return T[min(max(int(np.searchsorted(T[:, 0], ts)), 0), len(T) - 1)]

    det = [h for h in head if h["detected"]]
    print(f"{path}: {len(T)} poses over {T[-1, 0] - t0:.1f} s, x {T[:, 1].min():.2f}..{T[:, 1].max():.2f} m; "
          f"true row end x = {L:.2f} m; {len(head)} headland messages, {len(det)} with a confirmed row end, "
          f"{sum(1 for h in head if h.get('held'))} held")
    errs = []
    for h in det:
        P = at(h["stamp_ns"] * 1e-9)
        xe = P[1] + math.cos(P[3]) * h["distance_m"]
        errs.append(xe - L)
        print(f"  t={h['stamp_ns'] * 1e-9 - t0:6.1f} s rover x={P[1]:6.2f}: row end {h['distance_m']:5.2f} m ahead, at "
              f"x={xe:6.2f} ({xe - L:+.2f} m){'  held path' if h.get('held') else ''}")
    errs = np.asarray(errs)
    out["false_ends"] = int(np.sum(np.abs(errs) > 1.0))
    out["first_detection_m"] = float(det[0]["distance_m"]) if det else float("nan")
    print(f"confirmed row ends more than 1 m from the true end: {out['false_ends']}"
          + (f"; error {errs.min():+.2f}..{errs.max():+.2f} m" if errs.size else ""))
    prev = None
    for c in cmd:
        if (c[1], c[2]) != prev:
            P = at(c[0])
            print(f"pilot t={c[0] - t0:6.1f} s: mode {c[1]}, turns {c[2]}, reason {c[3]} (rover x={P[1]:.2f}, "
                  f"y={P[2]:+.3f}, heading {math.degrees(P[3]):+.1f} deg)")
            prev = (c[1], c[2])
    out["turns"] = max((c[2] or 0) for c in cmd) if cmd else 0
    off = T[:, 2] - field.row_shift_m(T[:, 1])
    rows = field.row_y0_m
    lanes = (rows[1:] + rows[:-1]) / 2 if kind == "cotton" else rows
    # the pass driven up to the row end: the one nearest the rover over the last 15-5 m before it
    last = (T[:, 1] > L - 15) & (T[:, 1] < L - 5) & (np.cos(T[:, 3]) > 0)
    y0 = float(lanes[np.argmin(np.abs(lanes - np.median(off[last])))]) if last.any() else 0.0
    i = np.nonzero((np.abs(off - y0) > 0.10) & (np.cos(T[:, 3]) > 0) & (T[:, 1] > L - 5))[0]
    if i.size:
        k = int(i[0])
        out["turn_start_past_end_m"] = float(T[k, 1] - L)
        print(f"the rover leaves its pass (10 cm) at t={T[k, 0] - t0:.1f} s, x={T[k, 1]:.2f} m: "
              f"{T[k, 1] - L:+.2f} m from the true row end")
    for k in range(1, len(T)):
        if T[k - 1, 1] >= L > T[k, 1] and math.cos(T[k, 3]) < 0:
            g = (T[k - 1, 1] - L) / (T[k - 1, 1] - T[k, 1])
            yc = T[k - 1, 2] + g * (T[k, 2] - T[k - 1, 2]) - float(field.row_shift_m(L))
            j = int(np.argmin(np.abs(lanes - yc)))
            out["landing_cm"] = float((yc - lanes[j]) * 100)
            print(f"re-enters the rows at t={T[k, 0] - t0:.1f} s, {yc:+.3f} m (rows frame): "
                  f"{out['landing_cm']:+.1f} cm from the centre of pass {lanes[j]:+.3f} m "
                  f"({(lanes[j] - y0):+.3f} m from the pass it left, {y0:+.3f} m)")
            back = np.nonzero((np.arange(len(T)) > k) & (T[:, 1] < L - 3.0) & (np.cos(T[:, 3]) < -0.9))[0]
            if back.size:
                e = (off[back] - lanes[j]) * 100
                print(f"then in that pass: x {T[back, 1].max():.1f} -> {T[back, 1].min():.1f} m, cross-track to its "
                      f"centre RMS {np.sqrt(np.mean(e ** 2)):.1f} cm, max {np.max(np.abs(e)):.1f} cm")
            break
    else:
        print("the rover did not come back into the rows")
    print("summary: " + " ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in out.items()))
    return out


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m rowpilot.evals.headland_session", description=__doc__.splitlines()[0])
    ap.add_argument("recording")
    ap.add_argument("--kind", default="cotton")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", default="default")
    a = ap.parse_args(argv)
    report(a.recording, a.kind, a.seed, a.difficulty)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
