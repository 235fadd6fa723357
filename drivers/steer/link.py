"""The steer driver's loop over a serial port: commands out (PGN 254), module status in (PGN 253).

No bus: the node shell passes `latest_cmd` (the newest SteerCmd or None), a clock, and `publish` for
SteerStatus; tests pass the same over a real pty pair.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Callable

from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.drivers.steer import protocol
from rowpilot.drivers.steer.watchdog import Command, WatchdogParams, WatchState, step
from rowpilot.messages.steer import SteerCmd, SteerStatus


OPERATOR_STOP = Command(0.0, 0.0, False)  # what an operator's stop writes: steer off, speed 0 (protocol.stop_frame)


@dataclass(frozen=True)
class LinkParams:
    check_period_s: float = 0.005  # how often the loop looks at the command; bounds watchdog lateness
    status_timeout_s: float = 1.0  # no PGN 253 for this long: link "no-status" (ours)
    status_rate_hz: float = 10.0  # SteerStatus publications per second


class SteerLink:
    """One steering module on `port`. `run` blocks until `stopping()`, then writes a stop and closes."""

    def __init__(self, port: ReconnectingPort, watchdog: WatchdogParams, params: LinkParams = LinkParams()):
        self.port, self.watchdog, self.params = port, watchdog, params
        self.state = WatchState()
        self.parser = protocol.ParserState()
        self.frames_sent = 0
        self.write_failures = 0
        self.status_frames = 0
        self.bad_frames = 0
        self.bad_commands = 0  # commands with a NaN/inf angle or speed, refused
        self.last_status: protocol.FromAutoSteer | None = None
        self.last_status_ns: int | None = None
        self.last_frame: bytes | None = None

    def _status(self, now_ns: int) -> SteerStatus:
        s = self.last_status
        if not self.port.connected:
            link = "disconnected"
        elif self.last_status_ns is None or now_ns - self.last_status_ns > self.params.status_timeout_s * 1e9:
            link = "no-status"
        else:
            link = "ok"
        cmd = self.state.cmd
        sent_on = bool(cmd and cmd.steer_on and not self.state.tripped)
        sent_speed = 0.0 if (cmd is None or self.state.tripped) else max(0.0, cmd.speed_mps)
        return SteerStatus(
            stamp_ns=int(now_ns), link=link,
            actual_steer_angle_rad=s.actual_steer_angle_rad if s else None,
            imu_heading_rad=None if s is None or s.heading_deg is None else s.heading_deg * 0.017453292519943295,
            imu_roll_rad=None if s is None or s.roll_deg is None else s.roll_deg * 0.017453292519943295,
            switch_byte=s.switch_byte if s else None, pwm=s.pwm if s else None,
            last_sent_steer_on=sent_on, last_sent_speed_mps=sent_speed, watchdog_tripped=self.state.tripped,
            frames_sent=self.frames_sent, status_frames=self.status_frames)

    def _write(self, frame: bytes) -> None:
        if self.port.write(frame):
            self.frames_sent += 1
            self.last_frame = frame
        else:
            self.write_failures += 1

    def _read(self, now_ns: int) -> None:
        data = self.port.read_nowait()
        if not data:
            return
        self.parser, frames, counts = protocol.parse(self.parser, data)
        self.bad_frames += counts.bad_checksum
        for f in frames:
            if isinstance(f, protocol.FromAutoSteer):
                self.last_status, self.last_status_ns = f, now_ns
                self.status_frames += 1

    def run(self, latest_cmd: Callable[[], SteerCmd | None], now_ns: Callable[[], int],
            sleep: Callable[[float], None], stopping: Callable[[], bool],
            publish_status: Callable[[SteerStatus], None] | None = None,
            operator_stop: Callable[[], bool] | None = None) -> None:
        """operator_stop: True while an operator's stop is in force (rowpilot.operator): the stop goes
        out at once and every frame is a stop, whatever the pilot commands, until it is False again;
        the pilot's commands still feed the watchdog meanwhile (a dead pilot still trips it)."""
        seen = None
        held = False
        status_period_ns = round(1e9 / self.params.status_rate_hz)
        watchdog_ns = round(self.watchdog.watchdog_s * 1e9)
        next_status = now_ns()
        self.port.open_now()
        try:
            while not stopping():
                now = now_ns()
                msg = latest_cmd()
                fresh = None
                if msg is not None and (msg.stamp_ns, msg.seq) != seen:
                    seen = (msg.stamp_ns, msg.seq)
                    if math.isfinite(msg.steer_angle_rad) and math.isfinite(msg.speed_mps):
                        xte = msg.xte_m if msg.xte_m is not None and math.isfinite(msg.xte_m) else None
                        fresh = Command(msg.steer_angle_rad, msg.speed_mps, msg.steer_on, xte)
                    else:  # refused: it does not refresh the watchdog either
                        self.bad_commands += 1
                if operator_stop is not None:
                    was, held = held, operator_stop()
                    if held and fresh is not None:
                        fresh = OPERATOR_STOP  # the pilot's command keeps the watchdog fed, as a stop
                    if held and not was:
                        # the stop now, not at the next slot; the watchdog's clock runs on
                        self.state = replace(self.state, cmd=OPERATOR_STOP, next_due_ns=None)
                self.state, frame = step(self.state, now, fresh, self.watchdog)
                if frame is not None:
                    self._write(frame)
                self._read(now)
                if publish_status is not None and now >= next_status:
                    publish_status(self._status(now))
                    next_status = now + status_period_ns
                # wake at the watchdog's deadline and at the next frame's due time, not up to a
                # check period after them (a fresh command wakes `sleep` too: the node's sleep
                # returns when one arrives)
                t = now_ns()
                wake = [self.state.next_due_ns]
                if not self.state.tripped and self.state.cmd_rx_ns is not None:
                    wake.append(self.state.cmd_rx_ns + watchdog_ns)
                pause = self.params.check_period_s
                for w in wake:
                    if w is not None:
                        pause = min(pause, max(0.0, (w - t) / 1e9))
                sleep(pause)
        finally:
            # the issue: on shutdown, a stop before the port closes
            if self.port.connected or self.port.open_now():
                self._write(protocol.stop_frame())
            self.port.close()
