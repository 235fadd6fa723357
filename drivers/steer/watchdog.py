"""What to write to the steering module, and when: the command at a fixed rate, a stop when it goes stale.

Pure: time comes in as integer nanoseconds, state goes in and comes back, the frame to write comes
out. drivers/steer/link.py calls `step` every few milliseconds over a real port.

Rules (issue 8, "steer driver"):
- PGN 254 goes out every 1/rate_hz seconds (10 Hz, AgOpenGPS's own rate); with
  `send_on_command` a fresh command also goes out at once, so that a command does not wait up to a
  period for its slot (the module accepts any rate; its own watchdog wants one frame per ~100 ms).
- No fresh command for `watchdog_s` (200 ms) → steer off and speed 0, written at once and then at
  the rate, until a fresh command arrives. Before the first command the driver sends stops.
- "Fresh" means received by this driver less than watchdog_s ago, by the driver's clock: at
  watchdog_s exactly the command is stale (on a driven clock that ticks every 10 ms, a strict
  "more than" put every trip on the tick after the deadline: 10 ms late, issue 20). The command's own
  stamp is not compared with our clock: two hosts' clocks may disagree by more than 200 ms.
"""
from __future__ import annotations

from dataclasses import dataclass

from rowpilot.drivers.steer import protocol


@dataclass(frozen=True)
class WatchdogParams:
    rate_hz: float = 10.0  # the issue; AgOpenGPS sends PGN 254 once per GPS update, 10 Hz
    watchdog_s: float = 0.2  # the issue
    send_on_command: bool = True  # ours: lowers frame-to-steer latency by up to one period

    def __post_init__(self):
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, found {self.rate_hz}")
        if not self.watchdog_s > 0:
            raise ValueError(f"watchdog_s must be > 0, found {self.watchdog_s}")


@dataclass(frozen=True)
class Command:
    """The parts of a SteerCmd that go on the wire (vehicle frame, + = left)."""

    steer_angle_rad: float
    speed_mps: float
    steer_on: bool
    xte_m: float | None = None

    def frame(self) -> bytes:
        return protocol.encode_cmd(self.steer_angle_rad, max(0.0, self.speed_mps), self.steer_on, self.xte_m)


@dataclass(frozen=True)
class WatchState:
    cmd: Command | None = None
    cmd_rx_ns: int | None = None  # when the driver received it
    next_due_ns: int | None = None  # when the next periodic frame is due (None: at once)
    tripped: bool = True  # sending stops (no command yet, or the last one went stale)
    trips: int = 0  # times a live command went stale


def step(state: WatchState, now_ns: int, fresh: Command | None,
         params: WatchdogParams) -> tuple[WatchState, bytes | None]:
    """Advance to now_ns, with `fresh` the command received since the last step (or None).

    Returns the new state and the frame to write now (None: nothing is due). Periodic frames keep
    their schedule (due times step by exactly one period), so a late step does not slow the rate;
    a frame sent out of schedule (a trip, a fresh command) restarts it.
    """
    cmd, rx = state.cmd, state.cmd_rx_ns
    if fresh is not None:
        cmd, rx = fresh, now_ns
    stale = rx is None or now_ns - rx >= round(params.watchdog_s * 1e9)
    period_ns = round(1e9 / params.rate_hz)
    trips = state.trips
    if stale and not state.tripped:
        trips += 1
        at_once = True  # the stop goes out now, not at the next slot
    else:
        at_once = not stale and (state.tripped or (fresh is not None and params.send_on_command))
    due = state.next_due_ns is None or now_ns >= state.next_due_ns
    if not (at_once or due):
        return WatchState(cmd, rx, state.next_due_ns, stale, trips), None
    if at_once or state.next_due_ns is None:
        next_due = now_ns + period_ns
    else:
        next_due = state.next_due_ns + period_ns
        if next_due <= now_ns:  # fell more than a period behind: skip, do not burst
            next_due = now_ns + period_ns
    frame = protocol.stop_frame() if stale else cmd.frame()
    return WatchState(cmd, rx, next_due, stale, trips), frame
