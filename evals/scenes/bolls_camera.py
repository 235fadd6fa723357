"""A camera source for the bolls node without the simulator: the closed-form textured field of
evals/scenes/bolls.py with white discs, drifting at a fixed image speed, a flat depth, and its CameraInfo.

Outputs `rgb` (rgb8), `depth` (16UC1, mm) and `info` (CameraInfo, once a second). For tests and
demos of a bolls graph; the simulator's camera driver is the real source.
"""
from __future__ import annotations

from dataclasses import dataclass

import msgspec
import numpy as np

from rowpilot.evals.scenes import bolls as synthetic
from rowpilot.messages.camera import Frame
from rowpilot.nodes.bolls.geometry import camera_info_from_params
from rowpilot.nodes.bolls.params import BollsParams


@dataclass(frozen=True)
class Params:
    rate_hz: float = 10.0     # frames per second
    width: int = 640          # px
    height: int = 360         # px
    drift_px: float = 8.0     # image motion per frame, px (the field slides right to left)
    depth_mm: int = 1200      # flat depth everywhere, mm
    camera_height_m: float = 1.9
    n_bolls: int = 80
    seed: int = 0


def main(node) -> None:
    p = node.params(Params)
    field = synthetic.make_field(int(p.width * 4), int(p.height * 2), p.n_bolls, seed=p.seed)
    info = camera_info_from_params(p.width, p.height, BollsParams(), camera_height_m=p.camera_height_m)
    depth = np.full((p.height, p.width), p.depth_mm, np.uint16)
    span = field.texture.shape[1] - p.width
    for k, now_ns in enumerate(node.every(1.0 / p.rate_hz)):
        if k % max(1, int(p.rate_hz)) == 0:
            node.publish("info", msgspec.structs.replace(info, stamp_ns=now_ns))
        x = (k * p.drift_px) % span
        rgb = synthetic.render(field, synthetic.translation(-x, -p.height / 2), p.width, p.height)
        node.publish("rgb", Frame(now_ns, k, "rgb8", rgb))
        node.publish("depth", Frame(now_ns, k, "16UC1", depth))
