"""The runtime clock: the only place nodes get time from.

WallClock reads the system clock. DrivenClock follows the `clock` key published by a simulator or a
replay, so that a node cannot tell simulated or replayed time from the field's, and a replay can run
faster than real time.
"""
from __future__ import annotations

import threading
import time


class Clock:
    """`stop`: when set, every sleep returns False at once (a node asked to stop never sleeps on,
    even on a driven clock whose source has gone away)."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        self.stop = stop

    def now_ns(self) -> int:
        raise NotImplementedError

    def sleep_until(self, t_ns: int, stop: threading.Event | None = None) -> bool:
        """Block until the clock reads t_ns; False if `stop` was set first."""
        raise NotImplementedError

    def sleep(self, seconds: float, stop: threading.Event | None = None) -> bool:
        return self.sleep_until(self.now_ns() + int(seconds * 1e9), stop)

    def _stopped(self, stop: threading.Event | None) -> bool:
        return any(e is not None and e.is_set() for e in (stop, self.stop))


class WallClock(Clock):
    def now_ns(self) -> int:
        return time.time_ns()

    def sleep_until(self, t_ns: int, stop: threading.Event | None = None) -> bool:
        while True:
            if self._stopped(stop):
                return False
            remaining = (t_ns - time.time_ns()) / 1e9
            if remaining <= 0:
                return True
            time.sleep(min(remaining, 0.05))


class DrivenClock(Clock):
    """Time set from outside by `advance(t_ns)`; reads 0 until the first tick arrives."""

    def __init__(self, stop: threading.Event | None = None) -> None:
        super().__init__(stop)
        self._now = 0
        self._cond = threading.Condition()

    def advance(self, t_ns: int) -> None:
        with self._cond:
            if t_ns > self._now:
                self._now = t_ns
                self._cond.notify_all()

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, t_ns: int, stop: threading.Event | None = None) -> bool:
        with self._cond:
            while self._now < t_ns:
                if self._stopped(stop):
                    return False
                self._cond.wait(0.1)
        return True
