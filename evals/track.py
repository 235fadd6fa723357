"""`rowpilot eval track FILE.pos [--seed N]`: a real rover's RTK track through the real fuser.

The track (an RTKLIB / Emlid `.pos` log, read by the gnss driver's pos.py) goes through the fuser's
own step functions (nodes/fuser/fuser.py: on_gnss, at), fix by fix at the receiver's times, as the
fuser node runs them. What is scored:

* Passes and turns, found in the track alone: the row direction is the distance-weighted mode of
  the track's heading (mod pi, over 1 s displacements); a pass is a stretch at least PASS_MIN_M long
  whose heading stays within PASS_MAX_DEG of it (either way); a turn is the stretch between two
  consecutive passes driven in opposite directions. A pass's line is the total-least-squares fit
  of its fixes; the spacing between adjacent passes is the distance between neighbouring distinct
  pass lines across the rows (passes on the same line, within SAME_LINE_M, are one line).
* Gaps: at seeded moments inside passes (a gap and the second before it lie inside one pass, RTK
  fixed at both ends), fixes are withheld for 5, 10 and 20 s; the fuser predicts on (no input: its
  constant speed and yaw-rate model); the error at the end of the gap is the distance from its
  predicted position to the withheld fix. The baseline, in the same run: constant-velocity
  extrapolation from the last second of fixes before the gap. After the gap the fixes come back
  and the fuser must take them: it "diverged" when its estimate is not finite or is more than
  DIVERGED_M from the fixes 5 s after the gap ends.
* Heading noise: on the straight part of each pass (its first and last EDGE_S seconds left out),
  the fuser's yaw about the pass line's direction, pooled over passes: the robust standard
  deviation (1.4826 MAD) in the summary; mean, RMS and the count beyond 5 degrees printed beside it
  (the RMS is the seconds after the filter re-initialised when the rover set off). It includes the
  rover's own steering wobble (the fixes' 1 s chord heading is printed for scale).

Results on the UGA rover's dev track (`../shared/data/uga/track-dev.pos`, 3 605 fixes, 5 passes,
4 turns, pass lines 1.87 m apart; default fuser, 20 gaps each; medians fuser / baseline in m):

| seeds | 5 s | 10 s | 20 s | diverged |
|---|---|---|---|---|
| 0 (dev) | 0.125 / 0.089 | 0.266 / 0.155 | 0.548 / 0.409 | 0 |
| 1, 2 (dev) | 0.158 / 0.111, 0.135 / 0.075 | 0.373 / 0.222, 0.301 / 0.169 | 0.797 / 0.443, 0.693 / 0.382 | 0, 0 |
| 10-14 (fresh) | 0.133-0.198 / 0.071-0.114 | 0.267-0.409 / 0.149-0.185 | 0.558-0.783 / 0.282-0.467 | 1 in each of 10, 11, 14 |

The fuser is worse than constant velocity at every length: without commands its yaw rate carries
the noise its (commanded-mode) process noise allows, 0.02 rad/s even on a made straight track
(tests/evals/test_track.py, strict xfail), and a lower noise makes it refuse the fixes in every
turn. The three "diverged" gaps end just before a headland turn, which the fuser then does not
follow for a few seconds (1.03 m off the fixes 5 s after the gap). Before this evaluation the fuser
did not start on this track at all (every fix refused from the first second, 63 resets; now 9).

Last line: `summary: gaps=N err_m_5s=.. err_m_10s=.. err_m_20s=.. baseline_m_10s=.. heading_noise_deg=..
passes=.. turns=..` (errors: medians over the gaps).
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, replace

import numpy as np

GAPS_S = (5.0, 10.0, 20.0)
LEAD_S = 1.0  # the baseline's velocity comes from this last stretch of fixes before a gap
PASS_MIN_M = 30.0  # a straight stretch at least this long is a pass (the rows are ~130 m)
PASS_MAX_DEG = 15.0  # ... with its heading this close to the row direction
SAME_LINE_M = 0.3  # passes whose lines lie this close across the rows drove the same row
EDGE_S = 3.0  # heading noise: this much of each end of a pass is left out (entering, leaving the turn)
RECOVER_S = 5.0  # after a gap the fixes come back; this long after, the fuser must be back on them
DIVERGED_M = 0.5  # ... within this (RTK fixes are cm; a float spell is dm)


@dataclass
class Track:
    t: np.ndarray  # (n,) receiver time, s since the first fix
    t_ns: np.ndarray  # (n,) receiver time, ns since the Unix epoch
    xy: np.ndarray  # (n, 2) east, north, m (the first fix is the origin)
    quality: list
    fixes: list  # the driver's nmea.Fix of each epoch
    datum: object


def load(path: str) -> Track:
    from rowpilot.drivers.gnss import pos
    from rowpilot.geodesy import Datum

    fixes = [f for batch, _ in pos.file_epochs(path) for f in batch if f.lat_deg is not None and f.time_ns]
    if len(fixes) < 100:
        raise SystemExit(f"rowpilot eval track: {path}: {len(fixes)} epochs with a position; a track needs more")
    datum = Datum(fixes[0].lat_deg, fixes[0].lon_deg, fixes[0].alt_m or 0.0)
    e, n, _ = datum.to_enu(np.array([f.lat_deg for f in fixes]), np.array([f.lon_deg for f in fixes]))
    t_ns = np.array([f.time_ns for f in fixes], dtype=np.int64)
    return Track((t_ns - t_ns[0]) / 1e9, t_ns, np.column_stack([e, n]), [f.quality for f in fixes], fixes, datum)


# -- passes and turns ------------------------------------------------------------------------------
@dataclass
class Pass:
    i0: int
    i1: int  # fixes i0..i1 inclusive
    direction: int  # +1 along the row direction, -1 against it
    origin: np.ndarray  # a point on its TLS line
    yaw: float  # the line's direction as driven (rad, from east counter-clockwise)
    offset_m: float  # where the line lies across the rows (along the row direction's normal)
    length_m: float


def _headings(tr: Track, span_s: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Per fix: the heading of the displacement over the surrounding span_s, and its speed."""
    n = len(tr.t)
    k = max(1, int(round(span_s / np.median(np.diff(tr.t)) / 2)))
    lo, hi = np.clip(np.arange(n) - k, 0, n - 1), np.clip(np.arange(n) + k, 0, n - 1)
    d = tr.xy[hi] - tr.xy[lo]
    dt = np.maximum(tr.t[hi] - tr.t[lo], 1e-9)
    return np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1]) / dt


def row_direction(tr: Track) -> float:
    """The distance-weighted mode of the heading mod pi (1-degree bins), refined by the mean in the mode's bin."""
    yaw, speed = _headings(tr)
    step = np.r_[0.0, np.hypot(*np.diff(tr.xy, axis=0).T)]
    a = np.mod(yaw, math.pi)
    hist, edges = np.histogram(a, bins=180, range=(0, math.pi), weights=step * (speed > 0.2))
    hist = hist + np.roll(hist, 1) + np.roll(hist, -1)  # the mode of 3-degree windows, wrapping at pi
    b = int(np.argmax(hist))
    centre = (edges[b] + edges[b + 1]) / 2
    near = np.abs(np.angle(np.exp(2j * (a - centre)))) / 2 < math.radians(3)
    return float(np.angle(np.sum(np.exp(2j * a[near]) * step[near])) / 2) % math.pi


def find_passes(tr: Track, row_yaw: float) -> list[Pass]:
    yaw, speed = _headings(tr)
    off = np.angle(np.exp(1j * (yaw - row_yaw)))  # (-pi, pi]
    along = np.abs(off) < math.radians(PASS_MAX_DEG)
    back = np.abs(off) > math.pi - math.radians(PASS_MAX_DEG)
    direction = np.where(along, 1, np.where(back, -1, 0)) * (speed > 0.2)
    normal = np.array([-math.sin(row_yaw), math.cos(row_yaw)])
    passes: list[Pass] = []
    i, n = 0, len(direction)
    while i < n:
        j = i
        while j + 1 < n and direction[j + 1] == direction[i]:
            j += 1
        if direction[i] != 0:
            seg = tr.xy[i:j + 1]
            length = float(np.sum(np.hypot(*np.diff(seg, axis=0).T)))
            if length >= PASS_MIN_M:
                c = seg.mean(axis=0)
                _, _, vt = np.linalg.svd(seg - c)
                u = vt[0] if vt[0] @ (seg[-1] - seg[0]) > 0 else -vt[0]
                passes.append(Pass(i, j, int(direction[i]), c, math.atan2(u[1], u[0]), float(c @ normal), length))
        i = j + 1
    return passes


def turns_between(passes: list[Pass]) -> int:
    return sum(1 for a, b in zip(passes, passes[1:]) if a.direction != b.direction)


def pass_lines(passes: list[Pass]) -> list[float]:
    """Distinct pass lines across the rows (passes within SAME_LINE_M drove the same line), sorted."""
    lines: list[list[float]] = []
    for o in sorted(p.offset_m for p in passes):
        if lines and o - lines[-1][-1] < SAME_LINE_M:
            lines[-1].append(o)
        else:
            lines.append([o])
    return [float(np.mean(g)) for g in lines]


# -- the fuser -------------------------------------------------------------------------------------
def gnss_obs(f):
    from rowpilot.nodes.fuser import fuser

    return fuser.GnssObs(int(f.time_ns), f.lat_deg, f.lon_deg, f.quality, f.alt_m, f.lon_sigma_m, f.lat_sigma_m,
                         f.speed_mps, None if f.course_deg is None else math.radians(f.course_deg), None)


def run_fuser(tr: Track, params, upto: int | None = None, start=None, start_i: int = 0):
    """The fuser over fixes start_i..upto-1 from state `start`; returns the state after each fix."""
    from rowpilot.nodes.fuser import fuser

    st = start if start is not None else replace(fuser.empty(params), datum=tr.datum)
    states = []
    for f in tr.fixes[start_i:upto]:
        st, _ = fuser.on_gnss(st, gnss_obs(f), params)
        states.append(st)
    return states


@dataclass
class GapResult:
    t0_s: float
    length_s: float
    fuser_m: float
    baseline_m: float
    sigma_m: float  # the fuser's own 1-sigma of the position at the gap's end
    diverged: bool
    recover_m: float


def choose_gaps(tr: Track, passes: list[Pass], n: int, seed: int) -> list[int]:
    """Indices of the last fix before each gap: inside a pass with LEAD_S before and the longest gap
    after it, all in that pass, RTK fixed where the baseline and the scoring read it."""
    longest = max(GAPS_S)
    fixed = np.array([q == "rtk-fixed" for q in tr.quality])
    ok = []
    for p in passes:
        for i in range(p.i0, p.i1 + 1):
            t = tr.t[i]
            if t - tr.t[p.i0] < LEAD_S + EDGE_S or tr.t[p.i1] - t < longest:
                continue
            j_lead = int(np.searchsorted(tr.t, t - LEAD_S))
            ends = [int(np.searchsorted(tr.t, t + g)) for g in GAPS_S]
            if fixed[i] and fixed[j_lead] and all(e < len(tr.t) and fixed[e] for e in ends):
                ok.append(i)
    if not ok:
        return []
    rng = np.random.default_rng(seed)
    return sorted(int(i) for i in rng.choice(ok, size=min(n, len(ok)), replace=False))


def score_gap(tr: Track, states: list, i: int, gap_s: float, params) -> GapResult:
    from rowpilot.nodes.fuser import fuser

    t_end = tr.t[i] + gap_s
    e = int(np.searchsorted(tr.t, t_end - 1e-6))  # the withheld fix at the gap's end
    st = fuser.at(states[i], int(tr.t_ns[e]), params)
    p = st.est.x[:2]
    err = float(np.hypot(*(p - tr.xy[e])))
    sigma = float(math.sqrt(max(st.est.P[0, 0] + st.est.P[1, 1], 0.0) / 2))
    j = int(np.searchsorted(tr.t, tr.t[i] - LEAD_S))
    v = (tr.xy[i] - tr.xy[j]) / (tr.t[i] - tr.t[j])
    base = tr.xy[i] + v * (tr.t[e] - tr.t[i])
    # the fixes come back from the gap's end on: does the fuser take them again?
    r = int(np.searchsorted(tr.t, t_end + RECOVER_S))
    after = run_fuser(tr, params, upto=r + 1, start=st, start_i=e)
    x = after[-1].est.x if after else st.est.x
    recover = float(np.hypot(*(x[:2] - tr.xy[min(r, len(tr.t) - 1)])))
    diverged = not (np.all(np.isfinite(x)) and recover < DIVERGED_M and math.isfinite(err))
    return GapResult(float(tr.t[i]), gap_s, err, float(np.hypot(*(base - tr.xy[e]))), sigma, diverged, recover)


def heading_errors_deg(tr: Track, passes: list[Pass], states: list) -> np.ndarray:
    """The fuser's yaw minus each pass line's direction, on the straight part of every pass, degrees."""
    res = []
    for p in passes:
        for i in range(p.i0, p.i1 + 1):
            if tr.t[i] - tr.t[p.i0] >= EDGE_S and tr.t[p.i1] - tr.t[i] >= EDGE_S:
                res.append(math.degrees(math.remainder(float(states[i].est.x[2]) - p.yaw, 2 * math.pi)))
    return np.asarray(res)


def heading_noise_deg(errors: np.ndarray) -> float:
    """Robust standard deviation (1.4826 x the median absolute deviation): the noise, not the few
    seconds after the filter re-initialised when the rover set off (printed apart, as RMS)."""
    if not len(errors):
        return float("nan")
    return float(1.4826 * np.median(np.abs(errors - np.median(errors))))


def chord_rms_deg(tr: Track, passes: list[Pass]) -> float:
    """RMS of the fixes' own 1 s chord heading about the pass lines: the rover's wobble, what no
    filter can take out."""
    yaw, _ = _headings(tr)
    e = [math.remainder(yaw[i] - p.yaw, 2 * math.pi) for p in passes for i in range(p.i0, p.i1 + 1)
         if tr.t[i] - tr.t[p.i0] >= EDGE_S and tr.t[p.i1] - tr.t[i] >= EDGE_S]
    return math.degrees(math.sqrt(np.mean(np.square(e)))) if e else float("nan")


def main(argv: list[str] | None = None) -> int:
    from rowpilot.nodes.fuser.params import FuserParams

    ap = argparse.ArgumentParser(prog="rowpilot eval track", description=__doc__.split("\n\n")[0])
    ap.add_argument("file", help="an RTKLIB / Emlid .pos log (LLH)")
    ap.add_argument("--seed", type=int, default=0, help="where the gaps go (default 0)")
    ap.add_argument("--gaps", type=int, default=20, help="how many gap moments (default 20)")
    ap.add_argument("--fuser-set", action="append", default=[], metavar="NAME=VALUE",
                    help="a fuser parameter for this run (repeatable)")
    ap.add_argument("--verbose", action="store_true", help="one line per gap")
    a = ap.parse_args(argv)
    params = FuserParams()
    for item in a.fuser_set:
        name, _, value = item.partition("=")
        if not hasattr(params, name):
            print(f"rowpilot eval track: --fuser-set {item!r}: no fuser parameter {name!r}", file=sys.stderr)
            return 2
        cur = getattr(params, name)
        params = replace(params, **{name: type(cur)(value) if not isinstance(cur, bool) else value == "true"})
    tr = load(a.file)
    row_yaw = row_direction(tr)
    passes = find_passes(tr, row_yaw)
    turns = turns_between(passes)
    lines = pass_lines(passes)
    spacing = np.diff(lines)
    q = {k: tr.quality.count(k) for k in sorted(set(tr.quality))}
    print(f"track: {a.file}: {len(tr.t)} fixes over {tr.t[-1]:.0f} s ({', '.join(f'{k} {v}' for k, v in q.items())}); "
          f"row direction {math.degrees(row_yaw):.1f} deg from east")
    print(f"passes: {len(passes)} (>= {PASS_MIN_M:.0f} m within {PASS_MAX_DEG:.0f} deg), turns: {turns}, "
          f"distinct lines: {len(lines)}")
    for k, p in enumerate(passes):
        print(f"  pass {k}: t {tr.t[p.i0]:6.1f}-{tr.t[p.i1]:6.1f} s, {p.length_m:5.1f} m, "
              f"{'+' if p.direction > 0 else '-'}, across {p.offset_m:7.2f} m")
    if len(spacing):
        print(f"spacing between adjacent pass lines (m): {' '.join(f'{s:.2f}' for s in spacing)}; "
              f"median {np.median(spacing):.3f}")
    states = run_fuser(tr, params)
    bad = [i for i, s in enumerate(states) if s.est is None or not np.all(np.isfinite(s.est.x))]
    res_all = np.hypot(*(np.array([s.est.x[:2] for s in states]) - tr.xy).T)
    print(f"fuser on every fix: position minus fix median {np.median(res_all) * 100:.2f} cm, "
          f"max {res_all.max() * 100:.1f} cm, non-finite {len(bad)}, counters {dict(states[-1].counters)}")
    herr = heading_errors_deg(tr, passes, states)
    noise = heading_noise_deg(herr)
    print(f"heading noise on straight passes (fuser yaw about the pass line): robust sd {noise:.2f} deg, "
          f"mean {np.mean(herr):+.2f}, RMS {math.sqrt(np.mean(herr ** 2)):.2f}, beyond 5 deg {int(np.sum(np.abs(herr) > 5))} "
          f"of {len(herr)} fixes (for scale: the 1 s chord of the fixes, RMS {chord_rms_deg(tr, passes):.2f} deg)")
    gap_at = choose_gaps(tr, passes, a.gaps, a.seed)
    results = {g: [score_gap(tr, states, i, g, params) for i in gap_at] for g in GAPS_S}
    print(f"gaps: {len(gap_at)} moments (seed {a.seed}), each withheld for {', '.join(f'{g:.0f}' for g in GAPS_S)} s")
    print(f"{'gap_s':>6} {'fuser_med_m':>12} {'fuser_p90_m':>12} {'base_med_m':>11} {'base_p90_m':>11} "
          f"{'fuser_better':>12} {'in_2sigma':>9} {'diverged':>8}")
    med = {}
    for g, rs in results.items():
        f = np.array([r.fuser_m for r in rs])
        b = np.array([r.baseline_m for r in rs])
        s = np.array([r.sigma_m for r in rs])
        med[g] = (float(np.median(f)) if len(f) else float("nan"), float(np.median(b)) if len(b) else float("nan"))
        print(f"{g:6.0f} {med[g][0]:12.3f} {np.percentile(f, 90) if len(f) else float('nan'):12.3f} "
              f"{med[g][1]:11.3f} {np.percentile(b, 90) if len(b) else float('nan'):11.3f} "
              f"{int(np.sum(f <= b)):>5}/{len(f):<6} {int(np.sum(f <= 2 * s * math.sqrt(2))):>4}/{len(f):<4} "
              f"{sum(r.diverged for r in rs):8d}")
        if a.verbose:
            for r in rs:
                print(f"    t {r.t0_s:6.1f} s: fuser {r.fuser_m:.3f} m (sigma {r.sigma_m:.3f}), "
                      f"baseline {r.baseline_m:.3f} m, after {RECOVER_S:.0f} s {r.recover_m * 100:.1f} cm")
    diverged = sum(r.diverged for rs in results.values() for r in rs)
    worse = [g for g in GAPS_S if med[g][0] > med[g][1]]
    print(f"targets: never diverges: {'yes' if diverged == 0 and not bad else f'NO ({diverged} gaps)'}; "
          f"no worse than the baseline at every gap length (medians): "
          f"{'yes' if not worse else 'NO at ' + ', '.join(f'{g:.0f} s' for g in worse)}")
    print(f"summary: gaps={len(gap_at)} err_m_5s={med[5.0][0]:.3f} err_m_10s={med[10.0][0]:.3f} "
          f"err_m_20s={med[20.0][0]:.3f} baseline_m_10s={med[10.0][1]:.3f} heading_noise_deg={noise:.2f} "
          f"passes={len(passes)} turns={turns}")
    return 0
