"""Test source: rendered soybean frames (rowpilot.sim, the eval camera) published at rate_hz on
rgb / depth / info through shared-memory frames, like a camera driver, and (with `state`) the
rover's pose on `state` as the fuser publishes it (ENU = the field frame, the same stamps).

The rover stands with the camera camera_distance_m before the headland line for frames_before
frames, then (then_distance_m set) camera then_distance_m before it (negative: past it) for good."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rowpilot.evals.common import headland_rig
from rowpilot.messages.state import State
from rowpilot.sim import make_field, render


@dataclass(frozen=True)
class Params:
    seed: int = 0
    camera_distance_m: float = 5.0
    then_distance_m: float | None = None
    frames_before: int = 20
    rate_hz: float = 5.0
    state: bool = False


def state_msg(pose, now_ns: int) -> State:
    x, y, yaw = (float(v) for v in pose)
    return State(stamp_ns=now_ns, seq=0, datum_lat_deg=48.8714, datum_lon_deg=125.4193, datum_alt_m=180.0,
                 x_east_m=x, y_north_m=y, yaw_rad=yaw, speed_mps=1.0, yaw_rate_radps=0.0, lat_deg=48.8714,
                 lon_deg=125.4193, covariance=[0.0] * 25, valid=True)


def main(node) -> None:
    p = node.params(Params)
    field = make_field("soybean", p.seed)
    rig = headland_rig(37.0)   # the seed002 lens pitched 37 deg: a tenth of the preset's rendering
    scenes = []
    X0 = field.headland_x_m - rig.T()[0, 3] - p.camera_distance_m
    for d in [p.camera_distance_m] + ([] if p.then_distance_m is None else [p.then_distance_m]):
        # straight along x (yaw 0) from the first pose
        X = field.headland_x_m - rig.T()[0, 3] - d
        pose = (X, float(field.row_shift_m(X0)), 0.0)
        scenes.append((pose, *render(field, pose, rig, seed=1)))
    rgb_out, depth_out = node.frame_output("rgb"), node.frame_output("depth")
    for i, now in enumerate(node.every(1.0 / p.rate_hz)):
        pose, bgr, depth = scenes[min(len(scenes) - 1, i // max(1, p.frames_before))]
        a = rgb_out.loan("bgr8", rig.width, rig.height)
        b = depth_out.loan("16UC1", rig.width, rig.height)
        a.data[...] = bgr
        b.data[...] = depth
        if p.state:
            node.publish("state", state_msg(pose, now))
        rgb_out.send(a, now)
        depth_out.send(b, now)
        node.publish("info", rig.info(now))
