"""One pilot step: the fused state (and a headland path, when one is published) -> a command.

`command(view, now_ns, path, params)` is a pure function; node.py calls it at `rate_hz` with the
latest `state`, and the guidance evaluation calls it in-process.

Safety (#8: "slows and stops when the state is stale or too uncertain"):
  age = now - state stamp:  speed x 1 up to slow_age_s, falling linearly to 0 at stale_s; past
        stale_s (or when no state ever came): speed 0 and steer off.
  cross-track sigma:        speed x 1 up to slow_sigma_m, down to min_speed_fraction at stop_sigma_m;
        beyond it, or when the fuser marks the state invalid: speed 0, steer off.
  no guidance line and no headland path: speed 0, steer off.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rowpilot.nodes.pilot import control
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
    reason: str  # "ok" | "slow:age" | "slow:sigma" | "stale" | "no-state" | "invalid" | "uncertain" | "no-line" | "path-end"
    lookahead_m: float | None = None


def _stop(now_ns, reason, xte=None) -> Command:
    return Command(int(now_ns), 0.0, 0.0, False, 0.0, xte, "stop", reason)


def command(view: StateView | None, now_ns: int, path: Path | None, params: PilotParams) -> Command:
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
    speed = params.speed_mps * max(factor, 0.0)
    v = max(abs(view.speed_mps), 1e-3)
    if path is not None and (now_ns - path.stamp_ns) * 1e-9 <= params.headland_stale_s:
        L = control.lookahead_m(v, 0.0, params)
        goal, remaining, _ = control.goal_on_path(path.xy, (view.x_m, view.y_m, view.yaw_rad), L)
        if remaining <= params.path_end_stop_m and view.xte_m is None:
            return _stop(now_ns, "path-end")
        kappa = control.pure_pursuit_curvature(goal)
        delta = _clip(control.steer_for_curvature(kappa, params), params)
        return Command(int(now_ns), delta, speed, True, control.curvature_for_steer(delta, params),
                       view.xte_m, "headland", reason, L)
    if view.xte_m is None or view.heading_error_rad is None:
        return _stop(now_ns, "no-line")
    if params.method == "pure-pursuit":
        L = control.lookahead_m(v, view.xte_m, params)
        goal = control.goal_on_line(view.xte_m, view.heading_error_rad, L)
        delta = _clip(control.steer_for_curvature(control.pure_pursuit_curvature(goal), params), params)
    else:
        L = None
        delta = _clip(control.stanley_angle(view.xte_m, view.heading_error_rad, v, params), params)
    return Command(int(now_ns), delta, speed, True, control.curvature_for_steer(delta, params),
                   view.xte_m, params.method, reason, L)


def _clip(delta: float, params: PilotParams) -> float:
    return float(min(max(delta, -params.max_steer_rad), params.max_steer_rad))


def distance_along(path: Path) -> float:
    return float(np.sum(np.hypot(*np.diff(path.xy, axis=0).T)))


