"""sim_steer node: the simulated vehicle and the world's clock.

It owns the vehicle state. Each physics tick (10 ms of sim time) it reads what the real `steer`
driver wrote into its pty (AgOpenGPS PGN 254, decoded with rowpilot.drivers.steer.protocol), steps
the kinematic model (rowpilot.sim.vehicle: actuator delay, slew limit, saturation), publishes the
driven clock on `clock` and the true state on `pose`, and answers with PGN 253 (the actual angle)
as a steering module does. It paces sim time against the wall at `rate` × real time (inf: as fast
as it can); with a `camera_truth` input wired it also waits, up to `lockstep_timeout_s` of wall
time, until the camera has rendered the frame that is due, so a fast run stays frame-exact.

The clock source itself must read the wall (time.monotonic) to pace: it is the one place that does.

A sim_steer restarted by the launcher (killed, crashed) goes on from the world it left: the time,
the vehicle's state and the last command, kept in `<link>.world` (rewritten at every pose; only a
process of the same launch reads it back). Started from the field's start again,
its clock read hours before the other nodes' driven clocks, which only go forward: the whole graph's
time stood still until the new world caught up with the old (issue 20).
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field as dc_field
from pathlib import Path

from rowpilot.drivers.steer import protocol
from rowpilot.messages.common import Clock
from rowpilot.messages.sim import SimPose
from rowpilot.params import param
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
    track_m: float | None = param(None, gt=0)  # wheel track; None: seed 000's 1.82 m (soybean: 2.2 m, a wheel in each furrow beside the ridges)
    start_x_m: float | None = None     # start pose in the field frame; None: the field's start pose
    start_y_m: float | None = None
    start_yaw_rad: float | None = None
    start_offset_m: float = 0.0        # the field's start pose moved this far across the rows (+ = left): another pass
    idle_speed_mps: float = param(0.0, ge=0)  # speed before any command arrives (and with steer off: the sent speed)
    link: str = param("/tmp/rowpilot-sim/steer", output_path=True)  # the steer driver opens this path (symlink to our pty; its folder made); also <link>.world
    tick_s: float = param(0.01, gt=0)  # physics tick, sim seconds
    rate: float = param(1.0, gt=0)     # sim seconds per wall second; inf = unpaced
    pose_hz: float = param(50.0, gt=0)
    status_hz: float = param(10.0, gt=0)  # PGN 253 replies
    start_ns: int = DEFAULT_START_NS   # sim epoch (ns since the Unix epoch)
    lockstep_period_s: float = param(0.2, gt=0)  # with camera_truth wired: its frame period
    lockstep_periods_s: dict = dc_field(default_factory=dict)  # per lockstep input (camera_truth_front: 0.5), else lockstep_period_s
    lockstep_timeout_s: float = param(1.0, ge=0)
    lockstep_first_timeout_s: float = param(30.0, ge=0)  # the camera builds its first patch before its first frame
    cache: bool = True                 # the field kept between runs (rowpilot.sim.cache, ~/.cache/rowpilot/sim)


def main(node) -> None:
    p = node.params(Params)
    with node.preparing("making the field") as progress:
        field = field_from(p.kind, p.seed, p.difficulty, p.crop, p.field, disk_cache=p.cache, progress=progress)
    vp = VehicleParams(model=p.model) if p.track_m is None else VehicleParams(model=p.model, track_m=p.track_m)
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
    keep = WorldFile(p.link, node.spec.parent_pid)
    left = keep.load()
    known_truth: dict[str, int] = {}
    if left is not None:
        now_ns, state, (cmd_angle, cmd_speed, steer_on), known_truth = left
        node.log.info("sim_steer: going on from the world left at %.2f s of sim time (x %.2f m, y %.2f m)",
                      (now_ns - p.start_ns) / 1e9, state.x_m, state.y_m)
        node.count("world_resumed")
    pose_every = max(1, int(round(1.0 / (p.pose_hz * p.tick_s))))
    status_every = max(1, int(round(1.0 / (p.status_hz * p.tick_s))))
    lockstep_names = _lockstep_inputs(node)
    lockstep = bool(lockstep_names)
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
                               steer_rad=state.steer_rad, steer_cmd_rad=cmd_angle, steer_on=steer_on,
                               track_m=vp.track_m)
                node.publish("pose", pose)
                keep.save(now_ns, state, (cmd_angle, cmd_speed, steer_on),
                          {n: v for n in lockstep_names if (v := _truth_ns(node, n, known_truth)) is not None})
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
                _wait_camera(node, now_ns, p, tick_ns * pose_every, known=known_truth, resend=
                             lambda: (node.publish("clock", Clock(stamp_ns=now_ns)), node.publish("pose", pose)))
    finally:
        port.close()
        if node.stopping:
            keep.remove()  # a clean stop: the next launch starts from the field's start


class WorldFile:
    """The world a restarted sim_steer goes on from: `<link>.world`, JSON.

    It names the launcher (pid and start time) whose process wrote it; a sim_steer of another launch
    (or run by hand, no launcher) starts from the field's start and overwrites it. Rewritten in
    place, one pwrite of a padded record per pose, read only once its writer is gone (a new file and
    a rename per pose cost ~1 ms on a loaded machine's disk, 5 % of a core at 50 Hz)."""

    def __init__(self, link: str, launcher_pid: int | None):
        self.path = Path(f"{link}.world")
        self.owner = _process_id(launcher_pid) if launcher_pid else None
        self.fd: int | None = None
        self.size = 1024
        self.failed = False

    def load(self):
        if self.owner is None:
            return None
        try:
            d = json.loads(self.path.read_text())
            if d.get("launcher") != self.owner:
                return None
            v = d["vehicle"]
            v["pending"] = tuple(tuple(x) for x in v["pending"])
            return int(d["now_ns"]), VehicleState(**v), tuple(d["command"]), {k: int(x) for k, x in d["truth"].items()}
        except (OSError, ValueError, KeyError, TypeError):
            return None

    def save(self, now_ns: int, state: VehicleState, command: tuple, truth: dict[str, int]) -> None:
        """truth: each lockstep camera's newest frame time (see _wait_camera)."""
        if self.owner is None or self.failed:
            return
        data = json.dumps({"launcher": self.owner, "now_ns": now_ns, "vehicle": dataclasses.asdict(state),
                           "command": list(command), "truth": truth}).encode()
        try:
            if self.fd is None:
                self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            if len(data) > self.size:
                self.size = 2 * len(data)
            os.pwrite(self.fd, data.ljust(self.size), 0)  # JSON with trailing blanks still parses
        except OSError:
            self.failed = True  # a restart then starts from the field's start, as before

    def remove(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        try:
            self.path.unlink()
        except OSError:
            pass


def _process_id(pid: int) -> str:
    """'pid:start time' (clock ticks since boot, /proc): a pid the kernel gave again names another process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f"{pid}:{f.read().rsplit(')', 1)[1].split()[19]}"
    except (OSError, IndexError):
        return str(pid)


RESEND_S = 0.5   # while a camera's first frame is awaited: the clock and pose again, this often


def _truth_ns(node, name: str, known: dict[str, int]) -> int | None:
    """The newest frame's time of a lockstep camera: its truth, or the one a world going on from
    `<link>.world` knew (the camera rendered it before this process subscribed)."""
    t = node.latest(name)
    stamps = [v for v in (None if t is None else t.stamp_ns, known.get(name)) if v is not None]
    return max(stamps) if stamps else None


def _wait_camera(node, now_ns: int, p: Params, pose_interval_ns: int, resend, known: dict[str, int]) -> None:
    """Hold the clock until every lockstep camera's latest truth is within one frame period of now
    (and, before its first frame, until that comes: unheld, the sim would run minutes ahead while it
    starts). While a first frame is awaited, `resend()` puts the held clock tick and pose again every
    RESEND_S: a camera that subscribed after they went out (it started later) has nothing to render
    at, and the world would wait for it until lockstep_first_timeout_s (the default graph's front
    camera, under load).

    The camera renders at its first pose at or after a tick, so its truth can lag the tick by a pose
    interval; with exactly one period of slack both sides would wait for each other.

    `known`: the cameras' frame times a restarted world read from `<link>.world`: a running camera
    renders its next frame at its next frame tick, which the world, waiting for a first frame it had
    already had, would never reach (held for lockstep_first_timeout_s)."""
    for name in _lockstep_inputs(node):
        t = _truth_ns(node, name, known)
        deadline = time.monotonic() + (p.lockstep_first_timeout_s if t is None else p.lockstep_timeout_s)
        slack_ns = int(p.lockstep_periods_s.get(name, p.lockstep_period_s) * 1e9) + 2 * pose_interval_ns
        first, next_resend = t is None, time.monotonic() + RESEND_S
        while not node.stopping:
            t = _truth_ns(node, name, known)
            if t is not None and t >= now_ns - slack_ns:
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
