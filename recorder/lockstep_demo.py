"""Three small real rowpilot nodes that speak the lockstep protocol by hand: what the tests and
bench/record.py run deterministic replay through (`run: rowpilot.recorder.lockstep_demo`).

Until rowpilot.node acks in lockstep mode itself, these shells call recorder.lockstep.Acker
after each input, exactly as the runtime is to do. Each sleeps a random, unseeded 0-15 ms per
input, so that two runs differ in timing: the deterministic replay must not let that show.
    rgbstat:   camera/rgb frame  -> stat   (Log: mean of the pixels)
    depthstat: camera/depth frame -> dstat (Log: median depth of the valid pixels)
    fuse:      stat + dstat      -> fused  (Log: both, with a number from a seeded generator)
"""
from __future__ import annotations

import os
import random
import time
from dataclasses import dataclass

import msgspec
import numpy as np

from rowpilot.bus import full_key
from rowpilot.messages.common import Clock, Log
from rowpilot.recorder.lockstep import Acker, env_lockstep

_jitter = random.Random(os.urandom(8))


@dataclass(frozen=True)
class Params:
    role: str = "rgbstat"
    seed: int = 1
    max_jitter_s: float = 0.015


def _acker(node):
    """The protocol's node side, by hand: clock Acks from a clock subscriber of our own (it advances
    the runtime's DrivenClock itself first, so the Ack never runs ahead of the clock)."""
    if not env_lockstep():
        return None
    acker = Acker(node.session, full_key(node.namespace, f"node/{node.name}/ack"), node.name)
    clock_key = full_key(node.namespace, "clock")

    def on_clock(sample):
        try:
            tick = msgspec.json.decode(sample.payload.to_bytes(), type=Clock)
        except (msgspec.DecodeError, msgspec.ValidationError):
            return
        node.clock.advance(tick.stamp_ns)
        acker.clock_tick(clock_key, tick.seq, tick.stamp_ns)

    node._lockstep_clock_sub = node.session.declare_subscriber(clock_key, on_clock)
    return acker


def _publish(node, acker, output, text):
    node.publish(output, Log(stamp_ns=node.clock.now_ns(), node=node.name, level="info", text=text))
    if acker:
        acker.published()


def main(node) -> None:
    p = node.params(Params)
    acker = _acker(node)
    rng = np.random.default_rng(p.seed)
    names = {"rgbstat": ("rgb",), "depthstat": ("depth",), "fuse": ("stat", "dstat")}[p.role]
    for item in node.inputs(*names):
        name, msg = item if len(names) > 1 else (names[0], item)
        time.sleep(_jitter.uniform(0, p.max_jitter_s))
        if p.role == "rgbstat":
            _publish(node, acker, "stat", f"{float(msg.data.mean()):.6f}")
        elif p.role == "depthstat":
            d = msg.data[msg.data > 0]
            _publish(node, acker, "dstat", f"{float(np.median(d)) if d.size else 0.0:.1f}")
        else:
            _publish(node, acker, "fused", f"{name} {msg.text} {rng.random():.9f} t={node.clock.now_ns()}")
        if acker:
            acker.finished(node.spec.inputs[name].key, msg.seq, node.clock.now_ns())
