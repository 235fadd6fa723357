"""Parameters of the pilot node, one frozen dataclass (README's table is generated from it).

Issue #8 fixes the structure: pure pursuit (as Rains, Faircloth, Thai & Raper 2014 used on the
articulated rover of seed 000) with a look-ahead that grows with speed and shrinks with cross-track
error, or Stanley (Hoffmann, Tomlin, Montemerlo & Thrun 2007); a speed command that slows and stops
when the state is stale or too uncertain. The seeds give no gains; values are marked with their source.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from rowpilot.params import param


@dataclass(frozen=True)
class PilotParams:
    method: Literal["pure-pursuit", "stanley"] = "pure-pursuit"  # the path-following law
    speed_mps: float = param(3.0 / 3.6, ge=0)  # 3 km/h, issue #8's evaluation speed

    # --- pure pursuit look-ahead: L = clip(L0 + k_v v - k_e |xte|, L_min, L_max)
    lookahead_base_m: float = param(3.0, gt=0)  # L0, ours: eval guidance seed 0, outage RMS 2.8 / 2.1 / 1.8 cm at L0 = 2 / 2.5 / 3 m, 1.5 m oscillates
    lookahead_speed_gain_s: float = param(1.0, ge=0)  # k_v, ours
    lookahead_xte_gain: float = param(1.0, ge=0)  # k_e (m per m of cross-track error), ours
    lookahead_min_m: float = param(1.5, gt=0)  # ours: shorter oscillates with the 0.1 s actuator delay
    lookahead_max_m: float = param(6.0, gt=0)  # ours

    # --- Stanley: delta = -heading_error + atan(-k e_front / (k_soft + v))
    stanley_gain: float = param(0.5, ge=0)  # k, 1/s, ours: eval guidance seed 0 (k = 1 oscillates off the row after the outage)
    stanley_softening_mps: float = param(0.3, gt=0)  # k_soft, ours
    stanley_heading_gain: float = 1.0  # weight of the heading term, 1 in Hoffmann et al. eq. (1)

    # --- vehicle geometry: steer angle from path curvature
    vehicle: Literal["articulated", "ackermann"] = "articulated"  # seed 000's rover, or front-wheel steer
    wheelbase_m: float = param(2.70, gt=0)  # ackermann: rear axle to front axle (rowpilot.sim's front_steer), ours
    # articulated, seed 000 §2.1: bodies 145 and 195 cm long; the paper gives no axle positions, so
    # these are rowpilot.sim.vehicle's reading (tyre radius 30.48 cm in from each body end)
    front_m: float = param(1.10, gt=0)  # joint to front axle
    rear_m: float = param(1.60, gt=0)  # rear axle to joint
    max_steer_rad: float = param(0.6109, gt=0)  # 35 deg, rowpilot.sim.vehicle's actuator limit

    # --- safety
    stale_s: float = param(0.5, gt=0)  # state older than this: stop, ours (steer's watchdog is 200 ms on commands)
    slow_age_s: float = param(0.25, ge=0)  # state older than this: speed falls linearly to 0 at stale_s, ours
    slow_sigma_m: float = param(0.10, gt=0)  # cross-track sigma above which the pilot slows down, ours
    stop_sigma_m: float = param(0.30, gt=0)  # ... and at which it stops (well inside half a 76 cm row), ours
    min_speed_fraction: float = param(0.3, ge=0, le=1)  # slowest fraction of speed_mps while still moving, ours
    pause_decel_mps2: float = param(0.5, gt=0)  # an operator's pause slows the rover at this rate (3 km/h to 0 in 1.7 s), ours
    headland_stale_s: float = 2.0  # a pending headland path older than this is dropped (a turn under way is held), ours
    path_end_stop_m: float = 0.3  # stop this close to the end of a headland path (no line, or no line after the turn), ours
    headland_hold_m: float = 8.0  # ... except within this of the turn's start (the row end is out of view by then), ours
    headland_depart_m: float = 0.10  # the turn starts where the path leaves the followed line by this much, ours
    turn_end_m: float = 1.0  # the turn is done this far before its path's end (the last entry_m run in the next row), ours
    turn_extend_m: float = 10.0  # the path is extended along its last heading until the fuser has moved its line, ours
    # --- where the job must stop (issue 16): the row end without a turn, and the field boundary
    rows_lost_stop_m: float = 0.5  # with a `rows` input: stop when no rows line came for this far driven outside a turn (the row end, seen from a camera whose view does not reach the headland), ours
    boundary: tuple[tuple[float, float], ...] = ()  # the field boundary, [[lat_deg, lon_deg], ...] (WGS84); () = none
    boundary_file: str = ""  # ... or a GeoJSON file with a Polygon ([lon, lat], RFC 7946)
    boundary_front_m: float = 3.1  # the vehicle's front ahead of its reference point: seed 000's 340 cm rover, rear axle 0.30 m from its back, ours
    boundary_rear_m: float = 0.3  # its back behind the reference point, ours
    boundary_half_width_m: float = 1.0  # half its width: track 1.82 m plus the tyres, ours
    boundary_margin_m: float = 0.5  # stop while the footprint this much further on is still inside (stopping distance at 3 km/h with the 0.1 s actuator delay and a 200 ms command period, plus RTK), ours
    passes: int = param(0, ge=0)  # passes in the field job: on the last (after passes - 1 turns) the rover stops where the turn would start, reason "done"; 0: no end, ours
    rate_hz: float = param(10.0, gt=0)  # least command rate; the AgOpenGPS module expects 10 Hz (#8)
    react_to_state: bool = True  # also command at once on each new state (bench/guidance.py: -60 ms p50)
    poll_hz: float = param(100.0, gt=0)  # how often the node looks for a new state when react_to_state
