"""Test source: one rendered soybean frame (rowpilot.sim, the eval camera), published at rate_hz
on rgb / depth / info through shared-memory frames, like a camera driver."""
from __future__ import annotations

from dataclasses import dataclass

from rowpilot.nodes.headland.evaluate import eval_rig
from rowpilot.sim import make_field, render


@dataclass(frozen=True)
class Params:
    seed: int = 0
    camera_distance_m: float = 5.0
    rate_hz: float = 5.0


def main(node) -> None:
    p = node.params(Params)
    field = make_field("soybean", p.seed)
    rig = eval_rig()
    X = field.headland_x_m - rig.T()[0, 3] - p.camera_distance_m
    bgr, depth = render(field, (X, float(field.row_shift_m(X)), 0.0), rig, seed=1)
    rgb_out, depth_out = node.frame_output("rgb"), node.frame_output("depth")
    for now in node.every(1.0 / p.rate_hz):
        a = rgb_out.loan("bgr8", rig.width, rig.height)
        b = depth_out.loan("16UC1", rig.width, rig.height)
        a.data[...] = bgr
        b.data[...] = depth
        rgb_out.send(a, now)
        depth_out.send(b, now)
        node.publish("info", rig.info(now))
