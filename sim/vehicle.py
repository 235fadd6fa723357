"""Kinematic vehicle models with a steering actuator (dead time + rate limit + saturation).

Vehicle frame origin: ground under the rear axle centre (the rear body's, for the articulated rover).

Articulated rover of seed 000 §2.1 (West Texas Lee Corp.): 340 cm long, front and rear bodies 145 and
195 cm, tyres 91 cm from the centre line (track 1.82 m). The paper gives no axle positions; ours:
the front axle 1.10 m ahead of the joint, the rear axle 1.60 m behind it (tyre radius 30.48 cm from
each body end). With articulation angle γ (front body left of the rear body positive), rear-axle
speed v and no tyre slip:

    θ' = (v sin γ − l_f γ') / (l_r cos γ + l_f)          (rear body yaw rate)

so a constant γ drives the rear axle centre on a circle of radius R = (l_r cos γ + l_f) / sin γ.
Front-steer variant (bicycle model, wheelbase L): θ' = v tan δ / L, R = L / tan δ.

The actuator applies a command after `delay_s`, moves towards it at most `rate_rad_s` and saturates at
`max_angle_rad`. All state is a frozen value: `state = step(state, steer_angle_rad, speed_mps, dt)`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from rowpilot.errors import ConfigError


@dataclass(frozen=True)
class VehicleParams:
    model: str = "articulated"        # "articulated" | "front_steer"
    lf_m: float = 1.10                # joint -> front axle (articulated), ours (see module doc)
    lr_m: float = 1.60                # rear axle -> joint (articulated), ours
    wheelbase_m: float = 2.70         # front_steer
    track_m: float = 1.82             # seed 000 §2.1: tyres 91 cm from the centre line
    length_m: float = 3.40            # seed 000 §2.1
    max_angle_rad: float = math.radians(35.0)
    rate_rad_s: float = math.radians(20.0)    # actuator slew limit, ours
    delay_s: float = 0.10                     # actuator dead time, ours
    max_speed_mps: float = 2.0
    antenna_xyz_m: tuple[float, float, float] = (0.0, 0.0, 1.60)   # GNSS antenna, vehicle frame (ours)

    def __post_init__(self):
        if self.model not in ("articulated", "front_steer"):
            raise ConfigError("VehicleParams", None, "model", f"expected 'articulated' or 'front_steer', found {self.model!r}")


@dataclass(frozen=True)
class VehicleState:
    """Pose of the vehicle frame in the field frame, the actual steering angle and pending commands."""

    t_s: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    steer_rad: float = 0.0            # actual articulation / front-wheel angle
    speed_mps: float = 0.0
    yaw_rate_rad_s: float = 0.0
    pending: tuple[tuple[float, float], ...] = ()   # (apply_at_s, command_rad), oldest first
    target_rad: float = 0.0           # the command in force (after the delay)


def turning_radius_m(steer_rad: float, params: VehicleParams = VehicleParams()) -> float:
    """Closed-form radius of the rear axle centre's circle at a constant steering angle (inf if 0)."""
    if abs(steer_rad) < 1e-12:
        return math.inf
    if params.model == "articulated":
        return (params.lr_m * math.cos(steer_rad) + params.lf_m) / math.sin(steer_rad)
    return params.wheelbase_m / math.tan(steer_rad)


def _yaw_rate(v, g, gdot, p: VehicleParams):
    if p.model == "articulated":
        return (v * math.sin(g) - p.lf_m * gdot) / (p.lr_m * math.cos(g) + p.lf_m)
    return v * math.tan(g) / p.wheelbase_m


def step(state: VehicleState, steer_angle_rad: float, speed_mps: float, dt: float,
         params: VehicleParams = VehicleParams(), max_substep_s: float = 0.01) -> VehicleState:
    """Advance the vehicle by dt seconds under a steering command and a speed (m/s, at the rear axle).

    The command enters the actuator's delay line now and takes effect delay_s later."""
    if dt < 0:
        raise ConfigError("vehicle.step", None, "dt", f"expected dt >= 0, found {dt}")
    p = params
    cmd = max(-p.max_angle_rad, min(p.max_angle_rad, float(steer_angle_rad)))
    v = max(-p.max_speed_mps, min(p.max_speed_mps, float(speed_mps)))
    pending = state.pending + ((state.t_s + p.delay_s, cmd),)
    t, x, y, th, g, target = state.t_s, state.x_m, state.y_m, state.yaw_rad, state.steer_rad, state.target_rad
    n = max(1, int(math.ceil(dt / max_substep_s - 1e-9)))
    h = dt / n
    wr = state.yaw_rate_rad_s
    for _ in range(n):
        t_next = t + h
        while pending and pending[0][0] <= t + 1e-9:
            target = pending[0][1]
            pending = pending[1:]
        dg = max(-p.rate_rad_s * h, min(p.rate_rad_s * h, target - g))
        gdot = dg / h
        gm = g + dg / 2
        # midpoint integration of the pose
        wr = _yaw_rate(v, gm, gdot, p)
        thm = th + wr * h / 2
        x += v * math.cos(thm) * h
        y += v * math.sin(thm) * h
        th += wr * h
        g += dg
        t = t_next
    th = (th + math.pi) % (2 * math.pi) - math.pi
    return dataclasses.replace(state, t_s=t, x_m=x, y_m=y, yaw_rad=th, steer_rad=g, speed_mps=v,
                               yaw_rate_rad_s=wr, pending=pending, target_rad=target)


def antenna_position(state: VehicleState, params: VehicleParams = VehicleParams()) -> tuple[float, float, float]:
    """Field-frame (x, y, z) of the GNSS antenna."""
    ax, ay, az = params.antenna_xyz_m
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    return state.x_m + c * ax - s * ay, state.y_m + s * ax + c * ay, az


def antenna_velocity(state: VehicleState, params: VehicleParams = VehicleParams()) -> tuple[float, float]:
    """Field-frame (vx, vy) of the antenna (rear-axle velocity + yaw rate × lever arm)."""
    ax, ay, _ = params.antenna_xyz_m
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    w = state.yaw_rate_rad_s
    vx = state.speed_mps * c + w * (-(s * ax + c * ay))
    vy = state.speed_mps * s + w * (c * ax - s * ay)
    return vx, vy
