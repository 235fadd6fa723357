"""A demo source: counts at a fixed rate on key `demo/count`, to show data flowing."""
from __future__ import annotations

from dataclasses import dataclass

from rowpilot.messages.common import Log


@dataclass(frozen=True)
class Params:
    rate_hz: float = 10.0  # messages per second
    crash_after: int = 0  # exit with an error after this many messages (0: never); for supervision demos


def main(node) -> None:
    p = node.params(Params)
    for i, now_ns in enumerate(node.every(1.0 / p.rate_hz), start=1):
        node.publish("count", Log(stamp_ns=now_ns, node=node.name, level="info", text=str(i)))
        if p.crash_after and i >= p.crash_after:
            raise RuntimeError(f"crash_after={p.crash_after} reached (as asked)")
