"""The simulator's clock: sim time in integer ns, advanced in fixed ticks, paced against the wall.

`rate` is the target real-time factor (1.0 = real time, 4.0 = four times faster, math.inf = as fast
as the consumers keep up). The sim drivers advance it and publish it on key `clock`
(rowpilot.messages.common.Clock); nodes read the graph's time from it through their runtime clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from rowpilot.errors import ConfigError

# 2026-06-01 10:00:00 UTC: a sunny morning; the default sim epoch
DEFAULT_START_NS = 1_780_308_000_000_000_000


@dataclass(frozen=True)
class SimClock:
    now_ns: int = DEFAULT_START_NS
    tick_ns: int = 10_000_000          # 10 ms physics tick
    rate: float = 1.0
    start_ns: int = DEFAULT_START_NS

    def __post_init__(self):
        if self.tick_ns <= 0:
            raise ConfigError("SimClock", None, "tick_ns", f"expected > 0, found {self.tick_ns}")
        if not (self.rate > 0):
            raise ConfigError("SimClock", None, "rate", f"expected > 0 (inf = unpaced), found {self.rate}")

    def advance(self, n_ticks: int = 1) -> "SimClock":
        return replace(self, now_ns=self.now_ns + n_ticks * self.tick_ns)

    @property
    def elapsed_s(self) -> float:
        return (self.now_ns - self.start_ns) * 1e-9

    def wall_deadline_s(self, wall_start_s: float) -> float:
        """Wall time (same clock as wall_start_s) at which now_ns is due; -inf when unpaced."""
        if math.isinf(self.rate):
            return -math.inf
        return wall_start_s + self.elapsed_s / self.rate

    def due(self, period_ns: int, phase_ns: int = 0) -> bool:
        """True on the tick where a periodic event (a camera frame, a GNSS epoch) falls."""
        k = (self.now_ns - self.start_ns - phase_ns)
        return k >= 0 and (k % period_ns) < self.tick_ns
