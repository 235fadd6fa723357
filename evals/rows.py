"""`rowpilot eval rows [--field KIND] [--seed N] [--difficulty hard] [--method M]`: the rows node on
simulated fields, scored as seed 004 §V-C and seed 000 §3.1 score it.

Per field kind, frames are rendered at seeded poses inside the field (rows visible: a random lateral
offset within ±¼ spacing of a row centre and a yaw within ±8°, 5 m to 35 m along the rows) and
outside it (no rows: bare soil before the field start, and past the field end beyond the headland).

* seed 004 §V-C: a frame with rows succeeds when its angle error < 10° and the lateral error of the
  nearest detected row against the nearest true row one metre ahead (x = 1 m) < 0.10 m; a frame where
  nothing was detected fails. Success rate over frames with rows; angle / lateral RMSE over the
  frames with a detection.
* seed 000 §3.1, Table 2: positive = rows detected (quality good or moderate); TP/FP/TN/FN over frames
  with and without rows; precision, recall, F1, accuracy.

`--method auto` (default) runs each kind's preset (ROWS_AUTO in evals/common.py, ours), `--method seed` each kind's seed
method with the papers' values, a method name that method with the papers' values; `--set` on top.

Last line: `summary: success_rate=<x> angle_rmse_deg=<x> lateral_rmse_m=<x> f1=<x> accuracy=<x>`
(all kinds pooled).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from rowpilot.evals.common import ROWS_AUTO, ROWS_RIGS
from rowpilot.nodes.rows.detect import detect
from rowpilot.geometry import Camera
from rowpilot.nodes.rows.params import METHODS, PATTERN_ALGORITHMS, RowsParams

KINDS = ("cotton", "soybean", "beet")
METHOD_DEFAULT = {"cotton": "depth-window", "soybean": "centreline", "beet": "pattern"}  # each kind's seed


def _wrap_half_pi(a: float) -> float:
    """Angle difference between two undirected lines, in [−π/2, π/2)."""
    return (a + np.pi / 2) % np.pi - np.pi / 2


def score_frame(result, t) -> tuple[float, float] | None:
    """(angle error rad, lateral error m at x = 1 m) of a detection against the truth, or None."""
    if result.quality == "none" or result.nearest_row_offset_m is None or not t.rows:
        return None
    near = min(result.rows, key=lambda r: abs(r.offset_m))
    y_est = near.offset_m + np.tan(near.heading_rad)
    y_true = np.array([r.offset_m + np.tan(r.heading_rad) for r in t.rows])
    k = int(np.argmin(np.abs(y_true - y_est)))
    return abs(_wrap_half_pi(near.heading_rad - t.rows[k].heading_rad)), float(abs(y_true[k] - y_est))


def eval_frames(kind: str, seed: int, difficulty: str, n_rows: int, n_empty: int, width: int, height: int):
    """The evaluation's frames of one field kind: yields (has_rows, camera, bgr, depth_mm, truth, field).
    The first `n_rows` are inside the field, the next `n_empty` on bare soil (module docstring)."""
    from rowpilot.sim import make_field, render, rig_preset, truth

    field = make_field(kind, seed=seed, difficulty=difficulty)
    rig = rig_preset(ROWS_RIGS[kind], width, height)
    camera = Camera.from_info(rig.info(0))
    rng = np.random.default_rng(seed)
    y0 = np.asarray(field.row_y0_m)
    length = float(field.params.row_length_m)
    for i in range(n_rows + n_empty):
        has_rows = i < n_rows
        if has_rows:
            x = rng.uniform(5.0, min(35.0, length - 8.0))
            k = rng.integers(1, len(y0) - 1)
            y = y0[k] + field.row_shift_m(x) + rng.uniform(-0.25, 0.25) * field.row_spacing_m
            yaw = np.deg2rad(rng.uniform(-8, 8)) + np.arctan(field.row_slope(x))
        else:
            # bare soil before the field start, or the field end past the headland
            x = -12.0 if i % 2 else length + 12.0
            y, yaw = rng.uniform(-1, 1), np.deg2rad(rng.uniform(-8, 8))
        pose = (float(x), float(y), float(yaw))
        rgb, depth = render(field, pose, rig, seed=int(rng.integers(1 << 30)))
        yield has_rows, camera, rgb, depth, truth(field, pose, rig, 0), field


def new_tally() -> dict:
    return dict(ok=0, n=0, ang=[], lat=[], tp=0, fp=0, tn=0, fn=0, ms=[])


def score_into(out: dict, has_rows: bool, result, t, elapsed_s: float) -> None:
    """Add one frame's detection to the tally `out` (new_tally())."""
    out["ms"].append(1000 * elapsed_s)
    detected = result.quality != "none"
    if has_rows:
        out["n"] += 1
        out["tp" if detected else "fn"] += 1
        s = score_frame(result, t)
        if s is not None:
            out["ang"].append(s[0])
            out["lat"].append(s[1])
            out["ok"] += int(np.rad2deg(s[0]) < 10 and s[1] < 0.10)
    else:
        out["fp" if detected else "tn"] += 1


def evaluate_kind(kind: str, seed: int, difficulty: str, params: RowsParams, n_rows: int, n_empty: int,
                  width: int, height: int, spacing_from: str | None = "row_spacing_m"):
    """Tally of `params` over the kind's frames; expected_spacing_m = the field's `spacing_from`
    (FieldParams name; None keeps params.expected_spacing_m)."""
    out = new_tally()
    for has_rows, camera, rgb, depth, t, field in eval_frames(kind, seed, difficulty, n_rows, n_empty, width, height):
        p = params if spacing_from is None else dataclasses.replace(
            params, expected_spacing_m=float(getattr(field.params, spacing_from)))
        result, elapsed = detect(camera, p, bgr=rgb, depth_mm=depth)
        score_into(out, has_rows, result, t, elapsed)
    return out


def _metrics(o) -> dict:
    tp, fp, tn, fn = o["tp"], o["fp"], o["tn"], o["fn"]
    prec = tp / (tp + fp) if tp + fp else 0.0
    rec = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * prec * rec / (prec + rec) if prec + rec else 0.0
    acc = (tp + tn) / max(tp + fp + tn + fn, 1)
    rmse = (lambda v: float(np.sqrt(np.mean(np.square(v)))) if v else float("nan"))
    return dict(success_rate=o["ok"] / max(o["n"], 1), angle_rmse_deg=np.rad2deg(rmse(o["ang"])),
                lateral_rmse_m=rmse(o["lat"]), precision=prec, recall=rec, f1=f1, accuracy=acc,
                tp=tp, fp=fp, tn=tn, fn=fn, ms=float(np.median(o["ms"])) if o["ms"] else float("nan"))


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval rows", description=__doc__.split("\n\n")[0])
    ap.add_argument("--field", choices=KINDS, action="append", help="field kind (repeatable; default all)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--difficulty", choices=("default", "hard"), default="default")
    ap.add_argument("--method", choices=METHODS + ("auto", "seed"), default="auto",
                    help="auto: each kind's best method and parameters (ROWS_AUTO in evals/common.py); seed: each kind's own "
                         "seed method with the papers' values (cotton depth-window, soybean centreline, beet pattern)")
    ap.add_argument("--pattern-algorithm", choices=PATTERN_ALGORITHMS, default=None)
    ap.add_argument("--feature", choices=("colour", "depth"), default=None)
    ap.add_argument("--frames", type=int, default=30, help="frames with rows per kind")
    ap.add_argument("--empty-frames", type=int, default=10, help="frames without rows per kind")
    ap.add_argument("--size", default="640x360", help="render size WxH")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="override a RowsParams field, value in YAML (e.g. --set 'dw_src=[[0.65,0.4],[1,1],[0,1],[0.4,0.4]]')")
    args = ap.parse_args(argv)
    overrides = {}
    for item in args.set:
        import yaml

        name, _, value = item.partition("=")
        if name not in RowsParams.__dataclass_fields__:
            print(f"rowpilot eval rows: --set {item}: no parameter {name!r}", file=sys.stderr)
            return 2
        v = yaml.safe_load(value)
        overrides[name] = tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"rowpilot eval rows: --size {args.size!r}: expected WxH, e.g. 640x360", file=sys.stderr)
        return 2
    pooled = new_tally()
    for kind in args.field or KINDS:
        chosen, spacing_from = ({}, "row_spacing_m")
        if args.method == "auto":
            chosen, spacing_from = ROWS_AUTO[kind]
        chosen = dict(chosen, method=METHOD_DEFAULT[kind] if args.method == "seed" else chosen.get("method", args.method))
        for name in ("pattern_algorithm", "feature"):
            if getattr(args, name) is not None:
                chosen[name] = getattr(args, name)
        chosen.update(overrides)
        if "expected_spacing_m" in overrides:
            spacing_from = None
        params = RowsParams(**chosen)
        o = evaluate_kind(kind, args.seed, args.difficulty, params, args.frames, args.empty_frames, w, h, spacing_from)
        m = _metrics(o)
        shown = " ".join(f"{k}={v}" for k, v in chosen.items() if k != "method")
        print(f"{kind} method={chosen['method']}{' ' + shown if shown else ''}: success_rate={m['success_rate']:.3f} angle_rmse_deg={m['angle_rmse_deg']:.2f} "
              f"lateral_rmse_m={m['lateral_rmse_m']:.3f} | TP={m['tp']} FP={m['fp']} TN={m['tn']} FN={m['fn']} "
              f"precision={m['precision']:.3f} recall={m['recall']:.3f} f1={m['f1']:.3f} accuracy={m['accuracy']:.3f} "
              f"| {m['ms']:.0f} ms/frame")
        for k in pooled:
            pooled[k] += o[k]
    m = _metrics(pooled)
    print(f"summary: success_rate={m['success_rate']:.3f} angle_rmse_deg={m['angle_rmse_deg']:.2f} "
          f"lateral_rmse_m={m['lateral_rmse_m']:.3f} f1={m['f1']:.3f} accuracy={m['accuracy']:.3f}")
    return 0
