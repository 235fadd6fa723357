"""Where a replay under Foxglove's control is in the recording: play, pause, seek and speed.

A value passed in and handed back (STYLE.md §1): `pb = play(pb, wall_ns)`. Times are integer
nanoseconds, log times of the recording and wall times of a monotonic clock, both given by the
caller; nothing here reads a clock. The Foxglove WebSocket protocol's playback control
(`playbackControlRequest`: command play | pause, speed, optional seek time; answered with a
`playbackState`) maps onto `request()`.

While playing, the recording's time runs at `speed` times the wall clock from an anchor:

    log_ns(wall) = anchor_log_ns + (wall - anchor_wall_ns) * speed

Pause, seek and a change of speed move the anchor to now, so the time never jumps but on a seek.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

MIN_SPEED = 0.01  # a request below it (or NaN) plays at it: a speed of 0 would never reach a message
MAX_SPEED = 100.0  # ours: faster than that, a replay is limited by the reader, not the clock


@dataclass(frozen=True)
class Playback:
    start_ns: int  # the window's first and last log times
    end_ns: int
    status: str = "paused"  # "playing" | "paused" | "ended"
    anchor_log_ns: int = 0
    anchor_wall_ns: int = 0
    speed: float = 1.0
    seeks: int = 0  # one more on each seek: the reader starts again from anchor_log_ns

    @classmethod
    def at_start(cls, start_ns: int, end_ns: int, speed: float = 1.0) -> "Playback":
        if end_ns < start_ns:
            raise ValueError(f"playback window ends ({end_ns} ns) before it starts ({start_ns} ns)")
        return cls(start_ns, end_ns, anchor_log_ns=start_ns, speed=clamp_speed(speed))


def clamp_speed(speed: float) -> float:
    if math.isnan(speed) or speed < MIN_SPEED:
        return MIN_SPEED
    return min(float(speed), MAX_SPEED)


def now_ns(pb: Playback, wall_ns: int) -> int:
    """The recording's time at wall time wall_ns (held while paused or ended), within the window."""
    if pb.status != "playing":
        return pb.anchor_log_ns
    t = pb.anchor_log_ns + int((wall_ns - pb.anchor_wall_ns) * pb.speed)
    return min(max(t, pb.start_ns), pb.end_ns)


def _rebase(pb: Playback, wall_ns: int, **changes) -> Playback:
    return replace(pb, anchor_log_ns=now_ns(pb, wall_ns), anchor_wall_ns=wall_ns, **changes)


def play(pb: Playback, wall_ns: int) -> Playback:
    """Playing from where it is; from the start again once it has ended."""
    if pb.status == "ended":
        pb = seek(pb, pb.start_ns, wall_ns)
    return _rebase(pb, wall_ns, status="playing")


def pause(pb: Playback, wall_ns: int) -> Playback:
    return _rebase(pb, wall_ns, status="paused" if pb.status != "ended" else "ended")


def set_speed(pb: Playback, speed: float, wall_ns: int) -> Playback:
    return _rebase(pb, wall_ns, speed=clamp_speed(speed))


def seek(pb: Playback, t_ns: int, wall_ns: int) -> Playback:
    """To t_ns (clamped into the window); an ended replay is paused there, a playing one plays on."""
    t = min(max(int(t_ns), pb.start_ns), pb.end_ns)
    status = "paused" if pb.status == "ended" else pb.status
    return replace(pb, status=status, anchor_log_ns=t, anchor_wall_ns=wall_ns, seeks=pb.seeks + 1)


def rebase(pb: Playback, t_ns: int, wall_ns: int) -> Playback:
    """The time is t_ns now, without a seek (a re-run that caught up with a seek forward)."""
    return replace(pb, anchor_log_ns=min(max(int(t_ns), pb.start_ns), pb.end_ns), anchor_wall_ns=wall_ns)


def ended(pb: Playback, wall_ns: int) -> Playback:
    """The reader has passed the last message: the time stays at the window's end."""
    return replace(pb, status="ended", anchor_log_ns=pb.end_ns, anchor_wall_ns=wall_ns)


def request(pb: Playback, wall_ns: int, *, play_: bool, speed: float, seek_ns: int | None) -> Playback:
    """A playbackControlRequest: the seek first (if any), then the speed, then play or pause."""
    if seek_ns is not None:
        pb = seek(pb, seek_ns, wall_ns)
    pb = set_speed(pb, speed, wall_ns)
    return play(pb, wall_ns) if play_ else pause(pb, wall_ns)


def wait_s(pb: Playback, log_ns: int, wall_ns: int) -> float | None:
    """Seconds of wall time until the message at log_ns is due (<= 0: now); None while not playing."""
    if pb.status != "playing":
        return None
    return (log_ns - now_ns(pb, wall_ns)) / pb.speed / 1e9
