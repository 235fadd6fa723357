"""The steer driver over a real pty pair, in real time: rate, watchdog, status, unplug, shutdown.

Times are measured where the controller would see them: arrival of the bytes on the pty master.
The machine is shared, so tolerances allow ~100 ms of scheduling delay (medians are ~204 ms).
"""
from __future__ import annotations

import math
import os
import select
import statistics
import threading
import time

from rowpilot.drivers.gnss.port import ReconnectingPort
from rowpilot.drivers.steer import protocol
from rowpilot.drivers.steer.link import LinkParams, SteerLink
from rowpilot.drivers.steer.watchdog import WatchdogParams
from rowpilot.messages.steer import SteerCmd


class Controller:
    """The module's side of the line: collects the frames the driver writes, with arrival times."""

    def __init__(self, pty):
        self.pty, self.frames, self.stop = pty, [], False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        state = protocol.ParserState()
        while not self.stop:
            fd = self.pty.master
            if fd is None:
                time.sleep(0.005)
                continue
            try:
                r, _, _ = select.select([fd], [], [], 0.01)
                if not r:
                    continue
                data = os.read(fd, 4096)
            except OSError:
                time.sleep(0.005)  # unplugged under us
                continue
            t = time.monotonic()
            state, frames, _ = protocol.parse(state, data)
            self.frames += [(t, f) for f in frames]

    def close(self):
        self.stop = True
        self.thread.join(2)


class Driver:
    """SteerLink.run in a thread with the real clock; `send` publishes a command as the pilot would."""

    def __init__(self, path, watchdog=WatchdogParams()):
        self.port = ReconnectingPort(path, 38400, read_timeout_s=0.0, backoff_min_s=0.05, backoff_max_s=0.2)
        self.link = SteerLink(self.port, watchdog, LinkParams(status_timeout_s=0.5))
        self.cmd, self.seq, self.statuses, self.stopping = None, 0, [], False
        self.thread = threading.Thread(target=self.link.run, daemon=True, kwargs=dict(
            latest_cmd=lambda: self.cmd, now_ns=time.monotonic_ns, sleep=time.sleep,
            stopping=lambda: self.stopping, publish_status=self.statuses.append))
        self.thread.start()

    def send(self, angle_rad=math.radians(3.0), speed_mps=1.0, on=True, xte_m=0.02):
        self.seq += 1
        self.cmd = SteerCmd(stamp_ns=time.monotonic_ns(), seq=self.seq, steer_angle_rad=angle_rad,
                            speed_mps=speed_mps, steer_on=on, xte_m=xte_m)
        return time.monotonic()

    def close(self):
        self.stopping = True
        self.thread.join(2)


def test_watchdog_stops_within_200ms_and_stops_repeat_at_10hz(linked_pty, wait):
    ctl, drv = Controller(linked_pty), Driver(linked_pty.path)
    try:
        wait(lambda: drv.port.connected, 2.0, "the port to open")
        last = None
        for _ in range(10):  # 20 Hz commands for half a second
            last = drv.send()
            time.sleep(0.05)
        wait(lambda: any(not f.steer_on and t > last for t, f in ctl.frames), 1.0, "the watchdog's stop")
        time.sleep(0.55)
    finally:
        drv.close()
        ctl.close()
    after = [(t, f) for t, f in ctl.frames if t > last]
    on_after = [t for t, f in after if f.steer_on]
    first_stop = next(t for t, f in after if not f.steer_on)
    # the last command goes out at once (send_on_command); nothing but stops follow it
    assert all(t < first_stop for t in on_after)
    delay = first_stop - last
    assert 0.195 <= delay <= 0.30, f"stop came {delay * 1000:.0f} ms after the last command"
    stop_frame = next(f for t, f in after if not f.steer_on)
    assert stop_frame.speed_kmh == 0.0 and stop_frame.xte_cm is None
    stops = [t for t, f in after if not f.steer_on]
    gaps = [b - a for a, b in zip(stops, stops[1:])]
    assert len(gaps) >= 4 and abs(statistics.median(gaps) - 0.100) < 0.015, gaps
    # while commands were fresh, every one went out, decoded to the wire's convention (+ = right)
    on = [f for _, f in ctl.frames if f.steer_on]
    assert len(on) >= 10 and on[0].steer_angle_deg == -3.0 and on[0].speed_kmh == 3.6 and on[0].xte_cm == -2.0
    # shutdown: the very last frame on the line is a stop
    assert not ctl.frames[-1][1].steer_on and ctl.frames[-1][1].speed_kmh == 0.0


def test_fixed_rate_is_10hz_with_commands_arriving_faster(linked_pty, wait):
    ctl = Controller(linked_pty)
    drv = Driver(linked_pty.path, WatchdogParams(send_on_command=False))
    try:
        wait(lambda: drv.port.connected, 2.0, "the port to open")
        t0 = drv.send()
        end = t0 + 1.05
        while time.monotonic() < end:
            drv.send()
            time.sleep(0.03)
    finally:
        drv.close()
        ctl.close()
    on = [t for t, f in ctl.frames if f.steer_on and t >= t0]
    gaps = [b - a for a, b in zip(on, on[1:])]
    assert 9 <= len(on) <= 12 and abs(statistics.median(gaps) - 0.100) < 0.015, gaps


def test_status_from_the_controller_and_reconnect_after_unplug(linked_pty, wait):
    ctl, drv = Controller(linked_pty), Driver(linked_pty.path)
    try:
        wait(lambda: drv.port.connected, 2.0, "the port to open")
        # the module reports 4.5 deg right, heading 90.0, no roll, steer switch on, PWM 120
        payload = ((450).to_bytes(2, "little", signed=True) + (900).to_bytes(2, "little", signed=True)
                   + (8888).to_bytes(2, "little", signed=True) + bytes((0b10, 120)))
        linked_pty.write(b"\x00\xffgarbage" + protocol.frame(protocol.PGN_FROM_AUTOSTEER, payload))
        wait(lambda: drv.statuses and drv.statuses[-1].link == "ok", 2.0, "an ok status")
        st = drv.statuses[-1]
        assert math.isclose(st.actual_steer_angle_rad, -math.radians(4.5), abs_tol=1e-12)
        assert math.isclose(st.imu_heading_rad, math.radians(90.0)) and st.imu_roll_rad is None
        assert (st.switch_byte, st.pwm, st.status_frames) == (2, 120, 1)
        # no more status: the link says so after status_timeout_s
        wait(lambda: drv.statuses[-1].link == "no-status", 2.0, "no-status")

        linked_pty.unplug()
        wait(lambda: drv.port.losses == 1, 2.0, "the write failure to be noticed")
        wait(lambda: drv.statuses[-1].link == "disconnected", 2.0, "a disconnected status")
        linked_pty.plug()
        wait(lambda: drv.port.opens == 2, 2.0, "the reconnect")
        n = len(ctl.frames)
        t = drv.send()
        wait(lambda: any(f.steer_on and at >= t for at, f in ctl.frames[n:]), 1.0, "a command on the new port")
    finally:
        drv.close()
        ctl.close()


def test_a_nan_command_is_refused_and_does_not_feed_the_watchdog(linked_pty, wait):
    ctl, drv = Controller(linked_pty), Driver(linked_pty.path)
    try:
        wait(lambda: drv.port.connected, 2.0, "the port to open")
        last = drv.send()
        wait(lambda: any(f.steer_on for _, f in ctl.frames), 1.0, "the command on the line")
        on_at = next(t for t, f in ctl.frames if f.steer_on)
        drv.send(angle_rad=float("nan"))
        wait(lambda: drv.link.bad_commands == 1, 1.0, "the NaN command to be refused")
        wait(lambda: any(not f.steer_on and t > on_at for t, f in ctl.frames), 1.0, "the watchdog's stop")
        stop = next(t for t, f in ctl.frames if t > on_at and not f.steer_on)
    finally:
        drv.close()
        ctl.close()
    assert drv.link.bad_commands == 1 and drv.thread.is_alive() is False
    assert 0.195 <= stop - last <= 0.30  # timed from the last good command
