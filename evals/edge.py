"""`rowpilot eval edge`: the crop-edge estimator on simulated harvest runs, scored against truth.

A run is a drive along the crop edge of a rowpilot.sim harvest field (make_field("harvest")) seen
by the simulator's seed-003 rig (sim/camera.py): it starts in front of the crop, follows the edge
through the field and goes on into the headland after the crop ends. The path keeps the edge about
half a header (4 m, §8) to the left and wanders ±0.3 m and ±1° about it, as a driver does. The
field's own features are all there: a curving edge, flattened patches, tramlines, stereo depth error
and holes; the "tramline" run adds a tramline right beside the edge (§8's second field) on a
straight edge.

Truth per frame: the true edge of the field, in the vehicle frame, over the grid's x range
[ox, x_max] where the crop stands, fitted with a line (the paper's edge model is a line, §7), gives
the true lateral offset at the vehicle and heading; the crop end's distance ahead is where the
field's crop_end_x_m line crosses the true edge line.

Scores (frames in the guidance state with a truth line): heading and lateral-offset RMSE (the paper:
0.94° and 0.09 m against RTK, §8), the share of those frames with a line, and the mean |error| of the
crop end's distance over the frames that report one while the true end is inside the grid.
Last line: `summary: heading_rmse_deg=<x> lateral_rmse_m=<x> end_error_m=<x>`.

    rowpilot eval edge [--field wheat|rapeseed] [--seed N] [--difficulty hard] [--runs field,tramline]
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import dataclass

import numpy as np

from rowpilot.errors import ConfigError
from rowpilot.geometry import cloud_from_depth
from rowpilot.nodes.edge.params import EdgeParams
from rowpilot.nodes.edge.states import GUIDANCE
from rowpilot.nodes.edge.track import EdgeTrack, step

HEADER_HALF_M = 4.0  # §8: an 8 m header, the edge at its left divider
RUNS = {
    "field": {},  # the field as the simulator makes it
    "tramline": {"edge_curve_amplitude_m": 0.0, "tramline_offset_m": 2.5},  # a straight edge, a
    # tramline 1.35-1.85 m and 3.15-3.65 m inside the crop
}


@dataclass(frozen=True)
class Truth:
    x_m: float  # vehicle pose in the field frame
    y_m: float
    yaw_rad: float
    lateral_offset_m: float | None  # true edge line y = b + m·x over the grid, vehicle frame
    heading_rad: float | None
    crop_end_x_m: float | None  # distance ahead (vehicle x) of the crop's end at the edge
    crop_start_x_m: float | None
    sim_offset_m: float | None = None  # rowpilot.sim.truth: the edge where it crosses the vehicle's
    sim_heading_rad: float | None = None  # y axis, and its direction there (the local tangent)


def _sim():
    from rowpilot.sim.camera import rig_preset
    from rowpilot.sim.field import make_field
    from rowpilot.sim.render import Pose, render

    return make_field, rig_preset, Pose, render


def make_run(crop: str = "wheat", seed: int = 0, difficulty: str = "default", run: str = "field",
             length_m: float | None = None):
    """The field of one run (with its overrides)."""
    make_field, _, _, _ = _sim()
    overrides = dict(RUNS[run])
    if length_m is not None:
        overrides["crop_end_x_m"] = float(length_m)
    return make_field("harvest", seed=seed, difficulty=difficulty, crop=crop, **overrides)


def path(field, speed_mps: float, rate_hz: float, seed: int, start_before_m: float = 14.0,
         after_m: float = 12.0):
    """Vehicle poses (x, y, yaw) along the edge: (N, 3) float64."""
    p = field.params
    rng = np.random.default_rng([seed, 3003])
    ph1, ph2 = rng.uniform(0, 2 * np.pi, 2)
    x = np.arange(p.crop_start_x_m - start_before_m, p.crop_end_x_m + after_m, speed_mps / rate_hz)
    # the driver steers at the edge 8 m ahead and wanders about the line
    y = field.edge_y_m(x + 8.0) - HEADER_HALF_M + 0.3 * np.sin(2 * np.pi * x / 37.0 + ph1)
    yaw = np.arctan(np.gradient(y, x)) + np.radians(1.0) * np.sin(2 * np.pi * x / 11.0 + ph2)
    return np.stack([x, y, yaw], axis=1)


def truth_at(field, pose, p: EdgeParams) -> Truth:
    """The true edge line and crop extent in the vehicle frame at `pose` (see the module)."""
    fp = field.params
    x0, y0, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    # sample the true edge densely in the field frame, take it into the vehicle frame
    xf = np.arange(x0 - 5.0, x0 + p.x_max + 10.0, 0.05)
    xf = xf[(xf >= fp.crop_start_x_m) & (xf <= fp.crop_end_x_m)]
    yf = field.edge_y_m(xf)
    xv = c * (xf - x0) + s * (yf - y0)
    yv = -s * (xf - x0) + c * (yf - y0)
    inside = (xv >= p.ox) & (xv <= p.x_max)
    b = m = None
    if inside.sum() >= 2 and np.ptp(xv[inside]) >= 2.0:
        m, b = np.polyfit(xv[inside], yv[inside], 1)
    end = start = None
    y_edge = b if b is not None else HEADER_HALF_M
    # the lines x_field = const, at the edge's lateral position in the vehicle frame
    end_v = (fp.crop_end_x_m - x0 + s * y_edge) / c
    start_v = (fp.crop_start_x_m - x0 + s * y_edge) / c
    if p.ox <= end_v <= p.x_max:
        end = float(end_v)
    if p.ox <= start_v <= p.x_max:
        start = float(start_v)
    sim_off = sim_head = None
    if fp.crop_start_x_m <= x0 <= fp.crop_end_x_m:
        from rowpilot.sim import truth as sim_truth

        t = sim_truth(field, (x0, y0, yaw))
        sim_off, sim_head = t.edge_offset_m, t.edge_heading_rad
    return Truth(x0, y0, yaw, None if b is None else float(b),
                 None if m is None else float(math.atan(m)), end, start, sim_off, sim_head)


def iter_run(field_crop: str = "wheat", seed: int = 0, difficulty: str = "default", run: str = "field",
             speed_kmh: float = 7.0, rate_hz: float = 10.0, length_m: float | None = None,
             params: EdgeParams | None = None, start_x_m: float | None = None):
    """(CameraInfo, iterator of (depth_mm (512, 640) uint16, Truth)) for one run, rendered lazily."""
    _, rig_preset, Pose, render = _sim()
    p = params or EdgeParams()
    field = make_run(field_crop, seed, difficulty, run, length_m)
    # no point of the grid is farther than 17.1 m from the camera (its far left corner), so depth
    # beyond 20 m is never used: the run cuts the rig's 30 m there, which keeps the simulator's
    # rasterised patch (and its start-up time) smaller
    rig0 = rig_preset("seed003")
    rig = dataclasses.replace(rig0, max_range_m=min(rig0.max_range_m, 20.0))
    poses = path(field, speed_kmh / 3.6, rate_hz, seed)
    if start_x_m is not None:
        poses = poses[poses[:, 0] >= start_x_m]

    def frames():
        for k, pose in enumerate(poses):
            _, depth = render(field, Pose(*pose), rig, seed=seed * 100_000 + k)
            yield depth, truth_at(field, pose, p)

    return rig.info(), frames()


def render_run(field_crop: str = "wheat", seed: int = 0, n_frames: int | None = None, **kw):
    """[(depth_mm, Truth)] of the first n_frames of a run, and its CameraInfo (bench/edge.py)."""
    info, frames = iter_run(field_crop, seed, **kw)
    out = []
    for depth, truth in frames:
        if n_frames is not None and len(out) >= n_frames:
            break
        out.append((depth.copy(), truth))
    return out, info


@dataclass(frozen=True)
class RunScore:
    run: str
    frames: int
    scored: int  # guidance frames with a truth line
    with_line: int  # ... of which the estimator gave a usable line (quality "ok" or "held")
    heading_rmse_deg: float
    lateral_rmse_m: float
    end_error_m: float  # mean |error| of the crop end's distance ahead
    end_frames: int
    start_error_m: float  # mean |error| of the crop start's distance ahead
    end_state_lag_m: float  # distance driven between the true end passing ox and the "end" state
    sim_heading_rmse_deg: float  # against rowpilot.sim.truth's edge at the vehicle (in the crop)
    sim_lateral_rmse_m: float
    all_lines: int  # guidance frames with any line, "low" confidence ones too
    all_heading_rmse_deg: float
    all_lateral_rmse_m: float


class Scorer:
    """Runs one estimator over a run's frames and scores it (see the module)."""

    def __init__(self, p: EdgeParams):
        self.p = p
        self.track = EdgeTrack.empty(p)
        self.dh, self.dl, self.de, self.ds = [], [], [], []
        self.sh, self.sl = [], []
        self.dh_all, self.dl_all = [], []  # every line, "low" ones too
        self.frames = self.scored = 0
        self.prev_end = None
        self.end_pass_x = self.end_state_x = None

    def add(self, cloud: np.ndarray, truth: Truth) -> None:
        self.track, edge = step(self.track, cloud, self.p)
        if edge.state == GUIDANCE and truth.heading_rad is not None:
            self.scored += 1
            if edge.line is not None:
                self.dh_all.append(edge.line.heading_rad - truth.heading_rad)
                self.dl_all.append(edge.line.b - truth.lateral_offset_m)
            if edge.line is not None and edge.quality in ("ok", "held"):
                self.dh.append(edge.line.heading_rad - truth.heading_rad)
                self.dl.append(edge.line.b - truth.lateral_offset_m)
                if truth.sim_heading_rad is not None:
                    self.sh.append(edge.line.heading_rad - truth.sim_heading_rad)
                    self.sl.append(edge.line.b - truth.sim_offset_m)
        if truth.crop_end_x_m is not None and edge.extent.end_x is not None:
            self.de.append(edge.extent.end_x - truth.crop_end_x_m)
        if truth.crop_start_x_m is not None and edge.extent.start_x is not None:
            self.ds.append(edge.extent.start_x - truth.crop_start_x_m)
        if self.end_pass_x is None and truth.crop_end_x_m is None and self.prev_end is not None \
                and truth.x_m > 0:
            self.end_pass_x = truth.x_m  # the crop's end just passed the grid's near edge
        if self.end_state_x is None and edge.state == "end":
            self.end_state_x = truth.x_m
        self.prev_end = truth.crop_end_x_m
        self.frames += 1

    def score(self, run: str) -> RunScore:
        def rms(v):
            return float(np.sqrt(np.mean(np.square(v)))) if v else float("nan")

        def mean_abs(v):
            return float(np.mean(np.abs(v))) if v else float("nan")

        lag = (self.end_state_x - self.end_pass_x) if (self.end_state_x is not None and
                                                       self.end_pass_x is not None) else float("nan")
        return RunScore(run, self.frames, self.scored, len(self.dh), math.degrees(rms(self.dh)),
                        rms(self.dl), mean_abs(self.de), len(self.de), mean_abs(self.ds), lag,
                        math.degrees(rms(self.sh)), rms(self.sl), len(self.dh_all),
                        math.degrees(rms(self.dh_all)), rms(self.dl_all))


def score_run(frames, info, p: EdgeParams, run: str) -> RunScore:
    """Score params p on [(depth, Truth)] frames."""
    s = Scorer(p)
    for depth, truth in frames:
        s.add(cloud_from_depth(depth, info, p.pixel_stride), truth)
    return s.score(run)


def pooled(scores: list[RunScore]) -> tuple[float, float, float]:
    """Heading RMSE (deg), lateral RMSE (m) and end error (m) over all runs' frames."""
    w = np.array([s.with_line for s in scores], float)
    hd = math.sqrt(np.sum(w * np.square(np.nan_to_num([s.heading_rmse_deg for s in scores]))) / max(w.sum(), 1))
    lat = math.sqrt(np.sum(w * np.square(np.nan_to_num([s.lateral_rmse_m for s in scores]))) / max(w.sum(), 1))
    we = np.array([s.end_frames for s in scores], float)
    ends = np.nan_to_num([s.end_error_m for s in scores])
    end = float(np.sum(we * ends) / we.sum()) if we.sum() else float("nan")
    return hd, lat, end


def _line(s: RunScore) -> str:
    return (f"{s.frames} frames, {s.scored} scored in guidance ({s.with_line} with a usable line; "
            f"with the {s.all_lines - s.with_line} low-confidence ones too: {s.all_heading_rmse_deg:.3f} deg, "
            f"{s.all_lateral_rmse_m:.3f} m): heading RMSE "
            f"{s.heading_rmse_deg:.3f} deg, lateral RMSE {s.lateral_rmse_m:.3f} m, crop end "
            f"{s.end_error_m:.2f} m mean |error| over {s.end_frames} frames, crop start "
            f"{s.start_error_m:.2f} m, end state {s.end_state_lag_m:.2f} m after the end passed the grid; "
            f"against the simulator's edge at the vehicle: {s.sim_heading_rmse_deg:.3f} deg, "
            f"{s.sim_lateral_rmse_m:.3f} m")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="rowpilot eval edge", description=__doc__.splitlines()[0])
    ap.add_argument("--field", choices=("wheat", "rapeseed"), default="wheat")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--difficulty", choices=("default", "hard"), default="default")
    ap.add_argument("--runs", default=",".join(RUNS), help=f"comma-separated, of {list(RUNS)}")
    ap.add_argument("--speed-kmh", type=float, default=7.0, help="§8: 7 km/h")
    ap.add_argument("--rate-hz", type=float, default=10.0, help="depth frames per second")
    ap.add_argument("--length-m", type=float, default=None,
                    help="end the crop here (field x, m) for a shorter run; the field's own by default")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="override an EdgeParams field, e.g. --set beta=0.3")
    args = ap.parse_args(argv)
    runs = [r for r in args.runs.split(",") if r]
    for r in runs:
        if r not in RUNS:
            print(f"rowpilot eval edge: --runs: unknown run {r!r}; expected some of {list(RUNS)}",
                  file=sys.stderr)
            return 2
    fields = {f.name: f for f in dataclasses.fields(EdgeParams)}
    overrides = {}
    for item in args.set:
        name, _, value = item.partition("=")
        if name not in fields:
            print(f"rowpilot eval edge: --set {item}: unknown parameter {name!r}", file=sys.stderr)
            return 2
        kind = type(fields[name].default)
        if kind is bool:
            overrides[name] = value.lower() in ("1", "true", "yes")
        else:
            try:
                overrides[name] = kind(value)
            except ValueError:
                print(f"rowpilot eval edge: --set {item}: expected {kind.__name__}, found {value!r}",
                      file=sys.stderr)
                return 2
    try:
        p = EdgeParams(**overrides)
    except ConfigError as e:
        print(f"rowpilot eval edge: --set: {e}", file=sys.stderr)
        return 2
    # the paper's pipeline without our departures, scored on the same frames
    paper = dataclasses.replace(p, line_method="faithful", end_margin=0.0, smoothing="ewma",
                                end_sigmas=0.0)
    ewma_variant = dataclasses.replace(p, smoothing="ewma")
    scores, paper_scores, ewma_scores = [], [], []
    for run in runs:
        info, frames = iter_run(args.field, args.seed, difficulty=args.difficulty, run=run,
                                speed_kmh=args.speed_kmh, rate_hz=args.rate_hz, length_m=args.length_m,
                                params=p)
        ours, faithful, with_ewma = Scorer(p), Scorer(paper), Scorer(ewma_variant)
        for depth, truth in frames:
            cloud = cloud_from_depth(depth, info, p.pixel_stride)
            ours.add(cloud, truth)
            faithful.add(cloud, truth)
            with_ewma.add(cloud, truth)
        scores.append(ours.score(run))
        paper_scores.append(faithful.score(run))
        ewma_scores.append(with_ewma.score(run))
        print(f"run {run}: {_line(scores[-1])}")
        print(f"run {run}, the paper's pipeline (line_method=faithful end_margin=0 smoothing=ewma "
              f"end_sigmas=0): "
              f"{_line(paper_scores[-1])}")
        print(f"run {run}, ours with the paper's EWMA (smoothing=ewma): {_line(ewma_scores[-1])}")
        sys.stdout.flush()
    hd0, lat0, end0 = pooled(paper_scores)
    hd1, lat1, end1 = pooled(ewma_scores)
    hd, lat, end = pooled(scores)
    print(f"field {args.field}, seed {args.seed}, difficulty {args.difficulty}, {args.speed_kmh} km/h at "
          f"{args.rate_hz} Hz, runs {','.join(runs)}")
    print(f"the paper's pipeline: heading_rmse_deg={hd0:.3f} lateral_rmse_m={lat0:.3f} end_error_m={end0:.2f}"
          f" (paper §8: 0.94 deg, 0.09 m against RTK)")
    print(f"ours with smoothing=ewma: heading_rmse_deg={hd1:.3f} lateral_rmse_m={lat1:.3f} end_error_m={end1:.2f}")
    print(f"summary: heading_rmse_deg={hd:.3f} lateral_rmse_m={lat:.3f} end_error_m={end:.2f}")
    return 0
