"""A demo source: counts at a fixed rate on its output `count`, to show data flowing."""
from __future__ import annotations

from dataclasses import dataclass

from rowpilot.messages.common import Log


@dataclass(frozen=True)
class Params:
    rate_hz: float = 10.0  # messages per second
    crash_after: int = 0  # exit with an error after this many messages (0: never); for supervision demos
    hang_after: int = 0  # stop coming back to the runtime after this many messages (0: never); for health demos


def main(node) -> None:
    p = node.params(Params)
    for i, now_ns in enumerate(node.every(1.0 / p.rate_hz), start=1):
        node.publish("count", Log(stamp_ns=now_ns, node=node.name, level="info", text=str(i)))
        if p.crash_after and i >= p.crash_after:
            raise RuntimeError(f"crash_after={p.crash_after} reached (as asked)")
        if p.hang_after and i >= p.hang_after:
            node.log.warning("hang_after=%d reached: hanging (as asked)", p.hang_after)
            while True:  # a busy loop that never returns to the runtime, as a stuck algorithm would
                sum(range(10000))
