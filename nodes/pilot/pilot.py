"""One pilot step: the fused state (and a headland path, when one is published) -> a command.

`command(view, now_ns, path, params)` is a pure function. `step(turn, view, now_ns, params)` is
the same with the headland turn's state handed in and back (`offer(turn, path, view, params)` hands
it a newly published path); node.py calls those at `rate_hz` with the latest `state`, and the
evaluations call them in-process.

Headland turns (issue 9), `step`:
  pending   a published path is held (ENU, extended `turn_extend_m` along its last heading) while
            the rover follows its row; the turn starts where the path first leaves the followed
            line by more than `headland_depart_m`, and the pilot switches to the path when that
            point is within the look-ahead. Each step the held path is moved rigidly from the line
            it was offered on to the line followed now (`realign`): where the rows curve, the
            fuser's line turns with them, and a path left on the old line would be taken metres
            early and re-enter the next pass off its centre (a hard field: 25 cm). A pending path
            older than `headland_stale_s` is dropped (the headland is no longer seen) unless its
            turn starts within `headland_hold_m`: the camera loses a row end that near (the seed002
            rig within ~1.5 m) well before a bulb turn starts (lead_m past it). A new path replaces
            the pending one (node.py: a held one, the same plan re-published, does not).
  active    the path is followed to its end whatever its age (the row end has left the camera's
            view long before the turn ends, and a headland node without `state` then publishes
            nothing); paths published meanwhile are ignored (the camera sweeps over row ends).
  ending    `turn_end_m` before the path's end the turn is done: `turns` goes up by one (it rides on
            every command, SteerCmd.turns), the fuser moves its line to the row the rover is in and
            turns it round; the pilot keeps to the (extended) path until a state says the line is
            ahead again (|heading error| < 90 deg), then follows the row. Without that state it
            stops at the end of the extension ("path-end") and stays stopped.
  Without a turn path (none planned: a camera whose view does not reach the headland), a pilot
  with a `rows` input stops at the row end: no rows line for `rows_lost_stop_m` driven ("row-end").
  A field boundary (boundary.py) stops it before its footprint would leave the field ("boundary").
  done      with `passes` set, on the last pass (after passes - 1 turns) the path is not taken: the
            rover follows its row to where the turn would start and stops there for good, reason
            "done" (the field job is finished; `rowpilot eval mission` waits for it).
  A path whose turn already lies behind the rover (a held path re-published after the turn) is
  not taken. With no guidance line at all (xte None) a path is followed at once and the rover
  stops at its end, as before.

Safety (#8: "slows and stops when the state is stale or too uncertain"):
  age = now - state stamp:  speed x 1 up to slow_age_s, falling linearly to 0 at stale_s; past
        stale_s (or when no state ever came): speed 0 and steer off.
  cross-track sigma:        speed x 1 up to slow_sigma_m, down to min_speed_fraction at stop_sigma_m;
        beyond it, or when the fuser marks the state invalid: speed 0, steer off.
  no guidance line and no headland path: speed 0, steer off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from rowpilot.nodes.pilot import boundary, control
from rowpilot.nodes.pilot.params import PilotParams


@dataclass(frozen=True)
class StateView:
    """What the pilot needs from a `state` message (SI units, ENU, yaw from east counter-clockwise)."""

    stamp_ns: int
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    valid: bool
    xte_m: float | None = None
    heading_error_rad: float | None = None
    xte_sigma_m: float | None = None
    line_curvature_1pm: float | None = None  # of the followed line, as driven (+ = left); None = straight
    lat_deg: float | None = None  # WGS84, for the field boundary
    lon_deg: float | None = None


@dataclass(frozen=True)
class Path:
    """A headland turn path, (N, 2) ENU metres in driving order, and when it was published."""

    xy: np.ndarray
    stamp_ns: int


@dataclass(frozen=True)
class Command:
    stamp_ns: int
    steer_angle_rad: float  # + = left
    speed_mps: float
    steer_on: bool
    curvature_1pm: float
    xte_m: float | None  # for the steering module's display byte
    mode: str  # "pure-pursuit" | "stanley" | "headland" | "stop"
    reason: str  # "ok" | "done" | "slow:age" | "slow:sigma" | "stale" | "no-state" | "invalid" | "uncertain" | "no-line" | "path-end" | "row-end" | "boundary"
    lookahead_m: float | None = None
    turns: int = 0  # headland turns finished (step() counts them)


@dataclass(frozen=True)
class Turn:
    """The headland turn between pilot steps (see the module docstring). path: ENU, extended along
    its last heading; start_m / end_m: arc lengths on it where it leaves the followed line and where
    the published path ended; turns: turns finished so far."""

    path: Path | None = None
    start_m: float = 0.0
    end_m: float = 0.0
    active: bool = False
    ending: bool = False
    turns: int = 0
    done: bool = False  # the last pass (params.passes) has reached its row end: stopped for good
    line: tuple[float, float, float] | None = None  # pending: the followed line the path lies on (a point, its yaw)

    @property
    def phase(self) -> str:
        if self.done:
            return "done"
        return "none" if self.path is None else ("ending" if self.ending else ("active" if self.active else "pending"))


def _stop(now_ns, reason, xte=None) -> Command:
    return Command(int(now_ns), 0.0, 0.0, False, 0.0, xte, "stop", reason)


def _safety(view: StateView | None, now_ns: int, params: PilotParams):
    """A stop Command, or (speed m/s, reason) to drive at."""
    if params.method not in ("pure-pursuit", "stanley"):
        raise ValueError(f"pilot method: expected 'pure-pursuit' or 'stanley', found {params.method!r}")
    if view is None:
        return _stop(now_ns, "no-state")
    age = (now_ns - view.stamp_ns) * 1e-9
    if age > params.stale_s:
        return _stop(now_ns, "stale", view.xte_m)
    if not view.valid:
        return _stop(now_ns, "invalid", view.xte_m)
    sigma = view.xte_sigma_m if view.xte_sigma_m is not None else 0.0
    if sigma > params.stop_sigma_m:
        return _stop(now_ns, "uncertain", view.xte_m)
    reason = "ok"
    factor = 1.0
    if age > params.slow_age_s:
        factor = min(factor, (params.stale_s - age) / (params.stale_s - params.slow_age_s))
        reason = "slow:age"
    if sigma > params.slow_sigma_m:
        f = 1.0 - (1.0 - params.min_speed_fraction) * (sigma - params.slow_sigma_m) / (
            params.stop_sigma_m - params.slow_sigma_m)
        if f < factor:
            factor, reason = f, "slow:sigma"
    return params.speed_mps * max(factor, 0.0), reason


def _has_line(view: StateView) -> bool:
    return view.xte_m is not None and view.heading_error_rad is not None


def _on_path(view: StateView, now_ns: int, xy: np.ndarray, speed: float, reason: str, params: PilotParams):
    """Pure pursuit on a path: (Command, distance left to the path's end, m)."""
    v = max(abs(view.speed_mps), 1e-3)
    L = control.lookahead_m(v, 0.0, params)
    goal, remaining, _ = control.goal_on_path(xy, (view.x_m, view.y_m, view.yaw_rad), L)
    kappa = control.pure_pursuit_curvature(goal)
    delta = _clip(control.steer_for_curvature(kappa, params), params)
    return Command(int(now_ns), delta, speed, True, control.curvature_for_steer(delta, params),
                   view.xte_m, "headland", reason, L), remaining


def _on_line(view: StateView, now_ns: int, speed: float, reason: str, params: PilotParams) -> Command:
    if not _has_line(view):
        return _stop(now_ns, "no-line")
    v = max(abs(view.speed_mps), 1e-3)
    if params.method == "pure-pursuit":
        L = control.lookahead_m(v, view.xte_m, params)
        goal = control.goal_on_arc(view.xte_m, view.heading_error_rad, view.line_curvature_1pm or 0.0, L)
        delta = _clip(control.steer_for_curvature(control.pure_pursuit_curvature(goal), params), params)
    else:
        L = None
        delta = _clip(control.stanley_angle(view.xte_m, view.heading_error_rad, v, params), params)
    return Command(int(now_ns), delta, speed, True, control.curvature_for_steer(delta, params),
                   view.xte_m, params.method, reason, L)


JOIN_OFF_M = 0.5  # departure_m: a path's start this near its line is the join onto it, not a turn (hard seed 6: 15-25 cm)
TURN_OFF_M = 0.3  # departure_m: a turn takes the path this far off the line; less is its run-up (hard seed 10: 12 cm)


def arc_lengths(xy: np.ndarray) -> np.ndarray:
    """Cumulative arc length (N,) of a polyline (N, 2)."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])


def departure_m(xy: np.ndarray, view: StateView, depart_m: float) -> float:
    """Arc length along the path (N, 2, ENU) where the turn leaves the line the state is followed
    along (rebuilt from its pose, xte and heading error): the last point within depart_m of the
    line before the path goes more than TURN_OFF_M off it. Before that the path is the run-up: it
    starts at the vehicle, which may be off its line by up to JOIN_OFF_M (joining the line is no
    turn), and runs along the vehicle's heading, a few degrees off the line's (hard seed 10: 12 cm
    off 2.5 m on, which started the last pass's stop 5 m before the row end). A path that starts
    further off (the old row of a turn already driven) leaves at 0; 0 without a line, the path's
    length when it never leaves it."""
    s = arc_lengths(xy)
    if not _has_line(view):
        return 0.0
    yl = view.yaw_rad - view.heading_error_rad
    n = np.array([-math.sin(yl), math.cos(yl)])
    p0 = np.array([view.x_m, view.y_m]) - view.xte_m * n
    off = np.abs((xy - p0) @ n)
    on = np.nonzero(off <= depart_m)[0]
    if not on.size or np.max(off[:on[0]], initial=0.0) >= JOIN_OFF_M:
        return 0.0
    away = np.nonzero(off > TURN_OFF_M)[0]
    away = away[away > on[0]]
    if not away.size:
        return float(s[-1])
    last_on = int(on[on < away[0]][-1])
    return float(s[min(last_on + 1, s.size - 1)])


def _progress_m(xy: np.ndarray, view: StateView) -> float:
    """Arc length of the path point nearest to the vehicle (its foot on the nearest segment)."""
    p = np.array([view.x_m, view.y_m])
    a, ab = xy[:-1], np.diff(xy, axis=0)
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / L2, 0.0, 1.0)
    foot = a + t[:, None] * ab
    i = int(np.argmin(np.einsum("ij,ij->i", foot - p, foot - p)))
    return float(arc_lengths(xy)[i] + t[i] * math.sqrt(L2[i]))


def command(view: StateView | None, now_ns: int, path: Path | None, params: PilotParams) -> Command:
    """One command from the latest state and a headland path (or None), no memory: a path fresher
    than headland_stale_s is followed from where it leaves the followed line (within the
    look-ahead; at once when there is no line), and with no line the rover stops at its end.
    The node and the turn evaluation use `step`, which also holds the path through the turn."""
    safe = _safety(view, now_ns, params)
    if isinstance(safe, Command):
        return safe
    speed, reason = safe
    if path is not None and (now_ns - path.stamp_ns) * 1e-9 <= params.headland_stale_s:
        start = departure_m(path.xy, view, params.headland_depart_m)
        L = control.lookahead_m(max(abs(view.speed_mps), 1e-3), 0.0, params)
        if not _has_line(view) or _progress_m(path.xy, view) + L >= start:
            cmd, remaining = _on_path(view, now_ns, path.xy, speed, reason, params)
            if remaining <= params.path_end_stop_m and not _has_line(view):
                return _stop(now_ns, "path-end")
            return cmd
    return _on_line(view, now_ns, speed, reason, params)


def offer(turn: Turn, path: Path | None, view: StateView | None, params: PilotParams) -> Turn:
    """A newly published headland path: held as the pending turn (replacing an older pending one),
    unless a turn is under way or this one's turn lies behind the vehicle already."""
    if path is None or turn.active or turn.ending or len(path.xy) < 2:
        return turn
    xy = np.asarray(path.xy, float)
    d = xy[-1] - xy[-2]
    d = d / max(float(np.hypot(*d)), 1e-9)
    ext = np.vstack([xy, xy[-1] + params.turn_extend_m * d])
    end = float(arc_lengths(xy)[-1])
    start = 0.0 if view is None else departure_m(xy, view, params.headland_depart_m)
    if view is not None and _has_line(view) and _progress_m(xy, view) > start:
        return turn  # a held path re-published after its turn: the turn is behind us
    return Turn(Path(ext, path.stamp_ns), start, end, False, False, turn.turns,
                line=followed_line(view) if view is not None else None)


def followed_line(view: StateView) -> tuple[float, float, float] | None:
    """The line the state is followed along: the rover's foot on it (ENU) and its yaw; None without one."""
    if not _has_line(view):
        return None
    yl = view.yaw_rad - view.heading_error_rad
    return (view.x_m + view.xte_m * math.sin(yl), view.y_m - view.xte_m * math.cos(yl), yl)


def realign(xy: np.ndarray, old: tuple[float, float, float], new: tuple[float, float, float]) -> np.ndarray:
    """A path (N, 2) moved rigidly from line `old` to line `new` (a point on each and its yaw): its
    distance along and across the line kept, measured from old's point and its foot on new."""
    ox, oy, oa = old
    nx, ny, na = new
    u0, n0 = np.array([math.cos(oa), math.sin(oa)]), np.array([-math.sin(oa), math.cos(oa)])
    u1, n1 = np.array([math.cos(na), math.sin(na)]), np.array([-math.sin(na), math.cos(na)])
    q = np.asarray(xy, float) - (ox, oy)
    foot = np.array([nx, ny]) + ((ox - nx) * u1[0] + (oy - ny) * u1[1]) * u1
    return foot + np.outer(q @ u0, u1) + np.outer(q @ n0, n1)


def crop_reach_xy(view: StateView, ahead_m: float = 0.0) -> tuple[float, float]:
    """Where the crop is known to go on to (ENU) when a line is seen: the vehicle's position, or
    ahead_m further along its heading (an edge line that sees the crop's end, EdgeMsg.crop_end_x_m)."""
    return (view.x_m + ahead_m * math.cos(view.yaw_rad), view.y_m + ahead_m * math.sin(view.yaw_rad))


def rows_lost_m(reach_xy: tuple[float, float], view: StateView) -> float:
    """Distance driven past reach_xy along the heading (0 while it is still ahead): step's rows_lost_m."""
    d = (view.x_m - reach_xy[0]) * math.cos(view.yaw_rad) + (view.y_m - reach_xy[1]) * math.sin(view.yaw_rad)
    return max(0.0, float(d))


def outside_boundary(view: StateView, fence, params: PilotParams) -> bool:
    """The vehicle's footprint, boundary_margin_m further on, leaves the field boundary (boundary.py);
    a state without a WGS84 position counts as outside."""
    if view.lat_deg is None or view.lon_deg is None:
        return True
    return boundary.outside(fence, view.lat_deg, view.lon_deg, view.yaw_rad, params.boundary_front_m,
                            params.boundary_rear_m, params.boundary_half_width_m, params.boundary_margin_m)


def step(turn: Turn, view: StateView | None, now_ns: int, params: PilotParams,
         rows_lost_m: float | None = None, fence=None) -> tuple[Turn, Command]:
    """One command with the headland turn's state handed in and back (module docstring).

    rows_lost_m: distance driven since the rows were last seen (None: no rows input); beyond
    rows_lost_stop_m, outside a headland turn, the row has ended and no turn was planned: stop
    ("row-end"). fence: the field boundary (boundary.Fence) or None: stop ("boundary") before the
    footprint leaves it."""
    if turn.done:
        return turn, replace(_stop(now_ns, "done", view.xte_m if view is not None else None), turns=turn.turns)
    safe = _safety(view, now_ns, params)
    if isinstance(safe, Command):
        return turn, replace(safe, turns=turn.turns)
    speed, reason = safe
    if fence is not None and outside_boundary(view, fence, params):
        return turn, replace(_stop(now_ns, "boundary", view.xte_m), turns=turn.turns)
    if rows_lost_m is not None and rows_lost_m > params.rows_lost_stop_m and turn.path is None:
        if 0 < params.passes <= turn.turns + 1:  # the last pass's row end: the field is done
            turn = Turn(turns=turn.turns, done=True)
            return turn, replace(_stop(now_ns, "done", view.xte_m), turns=turn.turns)
        return turn, replace(_stop(now_ns, "row-end", view.xte_m), turns=turn.turns)
    if turn.path is not None and not (turn.active or turn.ending):
        line = followed_line(view)
        if turn.line is not None and line is not None and abs(math.remainder(line[2] - turn.line[2], math.tau)) < 0.5:
            turn = replace(turn, path=Path(realign(turn.path.xy, turn.line, line), turn.path.stamp_ns), line=line)
        ahead = turn.start_m - _progress_m(turn.path.xy, view)
        if (now_ns - turn.path.stamp_ns) * 1e-9 > params.headland_stale_s and ahead > params.headland_hold_m:
            turn = Turn(turns=turn.turns)  # the headland went out of sight while still far ahead
        else:
            L = control.lookahead_m(max(abs(view.speed_mps), 1e-3), 0.0, params)
            if 0 < params.passes <= turn.turns + 1:
                if ahead <= 0.0:  # the last pass's row end: the field is done, no turn
                    turn = Turn(turns=turn.turns, done=True)
                    return turn, replace(_stop(now_ns, "done", view.xte_m), turns=turn.turns)
            elif not _has_line(view) or ahead <= L:
                turn = replace(turn, active=True)
    if turn.path is None or not (turn.active or turn.ending):
        return turn, replace(_on_line(view, now_ns, speed, reason, params), turns=turn.turns)
    if turn.ending and _has_line(view) and abs(view.heading_error_rad) < 0.5 * math.pi:
        # the fuser has moved its line to the row the rover is in: follow it
        turn = Turn(turns=turn.turns)
        return turn, replace(_on_line(view, now_ns, speed, reason, params), turns=turn.turns)
    cmd, remaining = _on_path(view, now_ns, turn.path.xy, speed, reason, params)
    done_at = params.path_end_stop_m if not _has_line(view) else params.turn_end_m
    left_of_own = remaining - params.turn_extend_m  # distance to the published path's end
    if not turn.ending and left_of_own <= done_at:
        turn = replace(turn, active=False, ending=True, turns=turn.turns + 1)
    if (turn.ending and not _has_line(view)) or remaining <= params.path_end_stop_m:
        # held (ending): it stays stopped until a state shows the line ahead again
        return replace(turn, active=False, ending=True), replace(_stop(now_ns, "path-end", view.xte_m), turns=turn.turns)
    return turn, replace(cmd, turns=turn.turns)


def _clip(delta: float, params: PilotParams) -> float:
    return float(min(max(delta, -params.max_steer_rad), params.max_steer_rad))


def distance_along(path: Path) -> float:
    return float(np.sum(np.hypot(*np.diff(path.xy, axis=0).T)))


