"""Three small rowpilot nodes that deterministic replay is tested and benchmarked through
(`run: rowpilot.recorder.lockstep_demo`). The runtime (rowpilot.node, ROWPILOT_LOCKSTEP=1) speaks
the lockstep protocol for them; each sleeps a random, unseeded 0-15 ms per input, so that two runs
differ in timing: the deterministic replay must not let that show.
    rgbstat:   camera/rgb frame  -> stat   (Log: mean of the pixels)
    depthstat: camera/depth frame -> dstat (Log: median depth of the valid pixels)
    fuse:      stat + dstat      -> fused  (Log: both, with a number from a seeded generator)
"""
from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass

import numpy as np

from rowpilot.messages.common import Log

_jitter = random.Random(os.urandom(8))


@dataclass(frozen=True)
class Params:
    role: str = "rgbstat"
    seed: int = 1
    max_jitter_s: float = 0.015


def _publish(node, output, text):
    node.publish(output, Log(stamp_ns=node.clock.now_ns(), node=node.name, level="info", text=text))


def main(node) -> None:
    p = node.params(Params)
    rng = np.random.default_rng(p.seed)
    names = {"rgbstat": ("rgb",), "depthstat": ("depth",), "fuse": ("stat", "dstat")}[p.role]
    for item in node.inputs(*names):
        name, msg = item if len(names) > 1 else (names[0], item)
        time.sleep(_jitter.uniform(0, p.max_jitter_s))
        if p.role == "rgbstat":
            _publish(node, "stat", f"{float(msg.data.mean()):.6f}")
        elif p.role == "depthstat":
            d = msg.data[msg.data > 0]
            _publish(node, "dstat", f"{float(np.median(d)) if d.size else 0.0:.1f}")
        else:
            _publish(node, "fused", f"{name} {msg.text} {rng.random():.9f} t={node.clock.now_ns()}")
