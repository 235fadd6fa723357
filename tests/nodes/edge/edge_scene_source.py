"""A depth-camera source for test_edge_node.py: the closed-form step scene at a fixed rate.

Run by the launcher as `run: edge_scene_source` with this folder on PYTHONPATH (not shipped).
"""
from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np

from rowpilot.evals.scenes.edge import StepScene, camera_info, render_depth
from rowpilot.messages.camera import Frame


@dataclass(frozen=True)
class Params:
    b: float = 4.0  # edge offset at the vehicle, m
    heading_deg: float = 2.0
    rate_hz: float = 10.0


def main(node) -> None:
    p = node.params(Params)
    info = camera_info()
    depth = render_depth(StepScene(b=p.b, m=float(np.tan(np.radians(p.heading_deg)))), info,
                         noise_m=0.02, rng=np.random.default_rng(0))
    for now_ns in node.every(1.0 / p.rate_hz):
        node.publish("info", msgspec.structs.replace(info, stamp_ns=now_ns))
        node.publish("depth", Frame(now_ns, 0, "16UC1", depth))
