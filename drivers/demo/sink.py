"""A demo sink: prints what arrives on its input, with the latency from the source's stamp."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Params:
    every: int = 10  # print one message in this many


def main(node) -> None:
    p = node.params(Params)
    for i, msg in enumerate(node.inputs("count"), start=1):
        if i % p.every == 0:
            latency_ms = (node.clock.now_ns() - msg.stamp_ns) / 1e6
            node.log.info("received %s (seq %d), %.2f ms after it was stamped", msg.text, msg.seq, latency_ms)
