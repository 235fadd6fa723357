"""Messages of the steer part (see docs/ARCHITECTURE.md). Owned by that part.

Vehicle frame throughout: a positive steer angle turns left (counter-clockwise seen from above), a
positive cross-track error means the vehicle is left of the line (as `State.xte_m`). The AgOpenGPS
wire protocol counts both the other way (right positive); drivers/steer/protocol.py converts.
"""
from __future__ import annotations

from rowpilot.messages import Message, NonNegative, Offset, register


@register(keys=("steer/cmd",))
class SteerCmd(Message, frozen=True):
    """A steering command, on `steer/cmd` (published by pilot, written out by steer / sim_steer)."""

    steer_angle_rad: float  # front-wheel (or articulation) angle, + = left
    speed_mps: NonNegative  # commanded ground speed
    steer_on: bool  # False: the controller lets go of the wheel
    xte_m: Offset | None = None  # cross-track error shown by the controller, + = left of the line
    curvature_1pm: float | None = None  # the path curvature the angle was computed for, + = left
    mode: str = ""  # the pilot's mode ("pure-pursuit", "stanley", "headland", "stop")
    reason: str = ""  # why it is slowing or stopping ("ok", "stale", ...)
    turns: int = 0  # headland turns the pilot has finished since it started; the fuser moves its line when it goes up


@register(keys=("steer/status",))
class SteerStatus(Message, frozen=True):
    """What the steering controller reports back, on `steer/status` (AgOpenGPS PGN 253 "From AutoSteer").

    stamp_ns: runtime clock when the status frame was read. `link`: "ok" while frames flow both
    ways, "no-status" when we write but the controller reports nothing, "disconnected" while the
    serial port is gone (the driver keeps retrying). Angles in the vehicle frame (+ = left); the
    IMU heading is clockwise from north as the controller sends it; None where the controller
    sends its "no value" code (9999 for heading, 8888 for roll).
    """

    link: str  # "ok" | "no-status" | "disconnected"
    actual_steer_angle_rad: float | None = None
    imu_heading_rad: float | None = None
    imu_roll_rad: float | None = None
    switch_byte: int | None = None  # bit 0 work switch, bit 1 steer switch, as the module sends it
    pwm: int | None = None  # the motor PWM the controller is applying (0-255)
    last_sent_steer_on: bool = False  # what the driver last wrote
    last_sent_speed_mps: float = 0.0
    watchdog_tripped: bool = False  # True while commands are stale and the driver sends steer-off
    frames_sent: int = 0
    status_frames: int = 0
