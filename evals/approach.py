"""`rowpilot eval approach`: the headland node's row end as the default graph meets it, on every lane.

    rowpilot eval approach [--seed N] [--difficulty hard] [--set PARAM=VALUE ...] [--variant NAME:P=V,P=V ...]

`rowpilot eval headland` scores single frames at random distances; what a mission needs is that,
driving up to the row end on whichever pass it is on, the node confirms an end in time and plans
from the right one. Here the front camera (the default graph's: the `seed002-headland` rig at
320x240, 2 Hz at 0.83 m/s, a frame every 0.415 m) drives up every lane of the cotton field (the
outer ones see three rows only) from 14 m to 0.5 m before the true row end, and the node's
confirmation is applied (its track_step: two frames in a row whose ends lie within `confirm_m` in the
field frame).
Per lane: whether an end was confirmed at all (`missed` when not: the pilot stops at the row end),
how far ahead the first one was, and the error of the end the turn is planned from (the last
confirmed one at least `commit_m` ahead: the node re-plans up to there, then holds the plan).
Then along every other lane of a 60 m field from 3 m to 15 m before its end, a frame every
0.83 m: confirmed ends there are false (`false_confirmed`).

Parameters are the graph's headland node's (--graph, default graph.yaml) unless `--set`; each `--variant`
is scored on the same frames besides. Prints one `summary:` line per parameter set:
`lanes missed first_seen_m_median first_seen_m_min plan_err_cm_median plan_err_cm_max false_confirmed`.
"""
from __future__ import annotations

import argparse
import dataclasses

import numpy as np

SPEED_MPS = 0.83
FRAME_HZ = 2.0


def _lanes(field) -> np.ndarray:
    rows = np.sort(field.row_y0_m)
    return (rows[1:] + rows[:-1]) / 2


def _frames(field, rig, lane_y: float, xs: np.ndarray, seed: int):
    from rowpilot.sim import render

    for i, x in enumerate(xs):
        pose = (float(x), float(lane_y + field.row_shift_m(x)), float(np.arctan(field.row_slope(x))))
        bgr, depth = render(field, pose, rig, seed=seed * 100_000 + i)
        yield float(x), bgr, depth


def _confirmed_ends(frames, detect, p):
    """[(vehicle x, end x, distance)] of the frames the node's track_step confirms (the same
    headland in confirm_frames frames running, each end within confirm_m of the last)."""
    from rowpilot.nodes.headland.detect import HeadlandTrack, track_step

    out, track = [], HeadlandTrack.empty()
    for x, bgr, depth in frames:
        d = detect(bgr, depth)
        end = np.array([x + d.distance_m, 0.0]) if d.detected else None
        track, confirmed = track_step(track, d, p, end)
        if confirmed:
            out.append((x, float(end[0]), d.distance_m))
    return out


def score(params, approaches, far, calib) -> dict:
    from rowpilot.nodes.headland.detect import detect

    run = lambda bgr, depth: detect(bgr, depth, calib, params)  # noqa: E731
    first, plan_err, missed = [], [], 0
    for end_x, frames in approaches:
        hits = _confirmed_ends(frames, run, params)
        if not hits:
            missed += 1
            continue
        first.append(end_x - hits[0][0])
        planned = [h for h in hits if h[2] >= params.commit_m] or hits[:1]
        plan_err.append(planned[-1][1] - end_x)
    false = 0
    for frames in far:
        # frames 0.83 m apart here: an end confirms within twice confirm_m
        false += len(_confirmed_ends(frames, run, dataclasses.replace(params, confirm_m=2 * params.confirm_m)))
    e = np.abs(plan_err) * 100 if plan_err else np.array([np.nan])
    return dict(lanes=len(approaches), missed=missed,
                first_seen_m_median=float(np.median(first)) if first else float("nan"),
                first_seen_m_min=float(np.min(first)) if first else float("nan"),
                plan_err_cm_median=float(np.median(e)), plan_err_cm_max=float(np.max(e)),
                false_confirmed=false, signed_cm=[round(v * 100) for v in plan_err])


def main(argv: list[str] | None = None) -> int:
    from rowpilot.nodes.headland.detect import Calib
    from rowpilot.nodes.headland.params import HeadlandParams
    from rowpilot.sim import make_field
    from rowpilot.sim.camera import rig_preset

    ap = argparse.ArgumentParser(prog="rowpilot eval approach", description=__doc__.split("\n")[0])
    ap.add_argument("--graph", default="graph.yaml", help="the headland node's parameters come from here")
    ap.add_argument("--seed", type=int, default=10)
    ap.add_argument("--difficulty", choices=["default", "hard"], default="default")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="a HeadlandParams value over the default graph's (repeatable)")
    ap.add_argument("--variant", action="append", default=[], metavar="NAME:P=V,P=V",
                    help="another parameter set scored on the same frames (repeatable)")
    a = ap.parse_args(argv)

    from rowpilot.graph import load_graph
    from rowpilot.params import ParamTypeError, build_params, parse_set_value

    def parse(items, what):
        out = {}
        for item in items:
            k, eq, v = item.partition("=")
            if not eq or not k:
                ap.error(f"{what} {item!r}: expected PARAM=VALUE")
            out[k.strip()] = parse_set_value(v)
        return out

    def params(name, values):
        try:
            return name, build_params(HeadlandParams, values)
        except ParamTypeError as e:
            ap.error(f"{name}: {e}")

    g = load_graph(a.graph, check_modules=False)
    node = next((n for n in g.nodes if n.name == "headland"), None)
    if node is None:
        ap.error(f"{a.graph}: no node named headland")
    sets = [params("graph", {**node.params, **parse(a.set, "--set")})]
    for v in a.variant:
        name, colon, kv = v.partition(":")
        if not colon or not name:
            ap.error(f"--variant {v!r}: expected NAME:PARAM=VALUE,PARAM=VALUE")
        sets.append(params(name, {**node.params, **parse(a.set, "--set"), **parse(kv.split(","), "--variant")}))
    rig = rig_preset("seed002-headland").resized(320, 240)
    calib = Calib.from_info(rig.info(0))
    short = make_field("cotton", a.seed, difficulty=a.difficulty, row_length_m=20.0)
    long_ = make_field("cotton", a.seed, difficulty=a.difficulty, row_length_m=60.0)
    step = SPEED_MPS / FRAME_HZ
    end = short.headland_x_m
    # frames rendered once, scored by every parameter set
    approaches = [(end, list(_frames(short, rig, y, np.arange(end - 14.0, end - 0.5, step), a.seed)))
                  for y in _lanes(short)]
    far = [list(_frames(long_, rig, y, np.arange(3.0, long_.headland_x_m - 15.0, 2 * step), a.seed))
           for y in _lanes(long_)[1:-1:2]]
    print(f"approach: cotton seed {a.seed} ({a.difficulty}), {len(approaches)} lanes up to the row end at "
          f"x = {end:.2f} m, {sum(len(f) for f in far)} frames along 60 m rows")
    for name, p in sets:
        s = score(p, approaches, far, calib)
        print(f"{name}: plan error per lane, cm (+: beyond the true end): {s.pop('signed_cm')}")
        print(f"summary: set={name} " + " ".join(
            f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in s.items()))
    return 0
