"""sim_steer node: the simulated vehicle and the world's clock.

It owns the vehicle state. Each physics tick (10 ms of sim time) it reads what the real `steer`
driver wrote into its pty (AgOpenGPS PGN 254, decoded with rowpilot.drivers.steer.protocol), steps
the kinematic model (rowpilot.sim.vehicle: actuator delay, slew limit, saturation), publishes the
driven clock on `clock` and the true state on `pose`, and answers with PGN 253 (the actual angle)
as a steering module does. It paces sim time against the wall at `rate` × real time (inf: as fast
as it can); with a `camera_truth` input wired it also waits, up to `lockstep_timeout_s` of wall
time, until the camera has rendered the frame that is due, so a fast run stays frame-exact.

The clock source itself must read the wall (time.monotonic) to pace: it is the one place that does.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field as dc_field

from rowpilot.drivers.steer import protocol
from rowpilot.messages.common import Clock
from rowpilot.messages.sim import SimPose
from rowpilot.sim.clock import DEFAULT_START_NS
from rowpilot.sim.vehicle import VehicleParams, VehicleState, step
from rowpilot.sim.world import field_from, open_linked_pty


@dataclass(frozen=True)
class Params:
    kind: str = "cotton"               # field kind: cotton | soybean | beet | harvest
    seed: int = 0
    difficulty: str = "default"        # default | hard
    crop: str = ""                     # harvest only: wheat | rapeseed
    field: dict = dc_field(default_factory=dict)   # FieldParams overrides, e.g. {row_length_m: 15, n_rows: 4}
    model: str = "articulated"         # articulated (seed 000 rover) | front_steer
    start_x_m: float | None = None     # start pose in the field frame; None: the field's start pose
    start_y_m: float | None = None
    start_yaw_rad: float | None = None
    start_offset_m: float = 0.0        # the field's start pose moved this far across the rows (+ = left): another pass
    idle_speed_mps: float = 0.0        # speed before any command arrives (and with steer off: the sent speed)
    link: str = "/tmp/rowpilot-sim/steer"   # the steer driver opens this path (symlink to our pty)
    tick_s: float = 0.01               # physics tick, sim seconds
    rate: float = 1.0                  # sim seconds per wall second; inf = unpaced
    pose_hz: float = 50.0
    status_hz: float = 10.0            # PGN 253 replies
    start_ns: int = DEFAULT_START_NS   # sim epoch (ns since the Unix epoch)
    lockstep_period_s: float = 0.2     # with camera_truth wired: its frame period
    lockstep_periods_s: dict = dc_field(default_factory=dict)  # per lockstep input (camera_truth_front: 0.5), else lockstep_period_s
    lockstep_timeout_s: float = 1.0
    lockstep_first_timeout_s: float = 30.0  # the camera builds its first patch before its first frame
    cache: bool = True                 # the field kept between runs (rowpilot.sim.cache, ~/.cache/rowpilot/sim)


def main(node) -> None:
    p = node.params(Params)
    with node.preparing("making the field") as progress:
        field = field_from(p.kind, p.seed, p.difficulty, p.crop, p.field, disk_cache=p.cache, progress=progress)
    vp = VehicleParams(model=p.model)
    x0, y0, yaw0 = field.start_pose()
    x0, y0 = x0 - p.start_offset_m * math.sin(yaw0), y0 + p.start_offset_m * math.cos(yaw0)
    state = VehicleState(x_m=x0 if p.start_x_m is None else p.start_x_m,
                         y_m=y0 if p.start_y_m is None else p.start_y_m,
                         yaw_rad=yaw0 if p.start_yaw_rad is None else p.start_yaw_rad)
    port = open_linked_pty(p.link)
    node.log.info("sim_steer: %s field seed %d (%s), steer port %s -> %s, rate %s",
                  p.kind, p.seed, p.difficulty, p.link, port.path, p.rate)
    parser = protocol.ParserState()
    cmd_angle, cmd_speed, steer_on = 0.0, p.idle_speed_mps, False
    tick_ns = int(round(p.tick_s * 1e9))
    now_ns = int(p.start_ns)
    pose_every = max(1, int(round(1.0 / (p.pose_hz * p.tick_s))))
    status_every = max(1, int(round(1.0 / (p.status_hz * p.tick_s))))
    lockstep = bool(_lockstep_inputs(node))
    wall0 = time.monotonic()
    k = 0
    try:
        while not node.stopping:
            data = port.read(4096)
            if data:
                parser, frames, counts = protocol.parse(parser, data)
                if counts.bad_checksum:
                    node.count("steer_bad_checksum", counts.bad_checksum)
                for fr in frames:
                    if isinstance(fr, protocol.SteerData):
                        node.count("steer_frames")
                        steer_on = fr.steer_on
                        cmd_speed = fr.speed_mps
                        if steer_on:
                            cmd_angle = fr.steer_angle_rad
            state = step(state, cmd_angle, cmd_speed, p.tick_s, vp)
            now_ns += tick_ns
            k += 1
            node.publish("clock", Clock(stamp_ns=now_ns))
            if k % pose_every == 0:
                pose = SimPose(stamp_ns=now_ns, x_m=state.x_m, y_m=state.y_m, yaw_rad=state.yaw_rad,
                               speed_mps=state.speed_mps, yaw_rate_rad_s=state.yaw_rate_rad_s,
                               steer_rad=state.steer_rad, steer_cmd_rad=cmd_angle, steer_on=steer_on)
                node.publish("pose", pose)
            if k % status_every == 0:
                port.write(protocol.encode_status(state.steer_rad))
            # pace against the wall
            if not math.isinf(p.rate):
                ahead = (k * p.tick_s) / p.rate - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
                elif ahead < -p.tick_s / p.rate:
                    # behind (held for the camera, or starved): go on from here at `rate`, never catch
                    # up in a burst. A burst ran 0.2 s of sim time in a few ms, faster than the pilot
                    # can answer, and the steer watchdog (on this clock) tripped: 7 trips in 25 s
                    wall0 -= ahead
            # (not before the first pose is out: the camera renders at a pose, and waiting for its
            # frame before that held both for lockstep_first_timeout_s, 30 s of every start)
            if lockstep and k >= pose_every:
                _wait_camera(node, now_ns, p, tick_ns * pose_every,
                             lambda: (node.publish("clock", Clock(stamp_ns=now_ns)), node.publish("pose", pose)))
    finally:
        port.close()


RESEND_S = 0.5   # while a camera's first frame is awaited: the clock and pose again, this often


def _wait_camera(node, now_ns: int, p: Params, pose_interval_ns: int, resend) -> None:
    """Hold the clock until every lockstep camera's latest truth is within one frame period of now
    (and, before its first frame, until that comes: unheld, the sim would run minutes ahead while it
    starts). While a first frame is awaited, `resend()` puts the held clock tick and pose again every
    RESEND_S: a camera that subscribed after they went out (it started later) has nothing to render
    at, and the world would wait for it until lockstep_first_timeout_s (the default graph's front
    camera, under load).

    The camera renders at its first pose at or after a tick, so its truth can lag the tick by a pose
    interval; with exactly one period of slack both sides would wait for each other."""
    for name in _lockstep_inputs(node):
        t = node.latest(name)
        deadline = time.monotonic() + (p.lockstep_first_timeout_s if t is None else p.lockstep_timeout_s)
        slack_ns = int(p.lockstep_periods_s.get(name, p.lockstep_period_s) * 1e9) + 2 * pose_interval_ns
        first, next_resend = t is None, time.monotonic() + RESEND_S
        while not node.stopping:
            t = node.latest(name)
            if t is not None and t.stamp_ns >= now_ns - slack_ns:
                break
            now = time.monotonic()
            if now > deadline:
                node.count("lockstep_timeouts")
                break
            if first and now >= next_resend:
                resend()
                next_resend = now + RESEND_S
            time.sleep(0.001)


def _lockstep_inputs(node) -> list[str]:
    """The cameras the world waits for: inputs `camera_truth` and `camera_truth_*`."""
    return [k for k in node.spec.inputs if k == "camera_truth" or k.startswith("camera_truth_")]
