"""sim_camera node: renders the simulated field from the vehicle's true pose, like a camera driver.

At `rate_hz` on the graph's clock it takes the newest `pose` (from sim_steer), renders colour
(bgr8) and depth (16UC1, mm) straight into loaned shared-memory frames on `rgb` and `depth`
(no copy on publish), and publishes the calibration on `info` and the ground truth for that pose
(rows, edge, headland, the bolls this camera sees) on `truth`, all with the pose's stamp.

Pair mode, for host stereo (rowpilot.nodes.stereo): wire outputs `left` and `right` (and
`left_info`, `right_info`) instead of `rgb`; the right image is rendered from the rig's right
camera (`rig.right()`, baseline_m along the camera's x). `depth` stays available as the truth.
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field as dc_field

import msgspec

from rowpilot.params import param
from rowpilot.sim.camera import rig_preset
from rowpilot.sim.render import Pose, renderer_for
from rowpilot.sim.truth import truth
from rowpilot.sim.world import field_from


@dataclass(frozen=True)
class Params:
    kind: str = "cotton"          # field kind: cotton | soybean | beet | harvest
    seed: int = 0
    difficulty: str = "default"
    crop: str = ""
    field: dict = dc_field(default_factory=dict)   # FieldParams overrides, e.g. {row_length_m: 15, n_rows: 4}
    rig: str = ""                 # camera preset (seed000 ... bonirob); "" = the kind's own
    width: int = param(1280, gt=0)
    height: int = param(720, gt=0)
    rate_hz: float = param(5.0, gt=0)  # seed 000's ZED ran at 5 frames/s
    frame_id: str = "camera"
    pose_wait_s: float = param(1.0, ge=0)  # longest wall wait at a frame's tick for the pose of that tick
    truth_bolls: bool = True      # the truth lists the bolls this camera sees (False: cheaper, for a lockstep-only truth)
    cache: bool = True            # the field and its first patches kept between runs (rowpilot.sim.cache, ~/.cache/rowpilot/sim)


def main(node) -> None:
    p = node.params(Params)
    with node.preparing("making the field") as progress:
        field = field_from(p.kind, p.seed, p.difficulty, p.crop, p.field, disk_cache=p.cache, progress=progress)
    rig = rig_preset(p.rig or p.kind, p.width, p.height)
    # the renderer truth() uses too (it finds the visible bolls in the same patch), building patches
    # ahead of the vehicle in a background thread
    renderer = renderer_for(field, rig, prefetch=True, disk_cache=p.cache)
    pair = "right" in node.spec.outputs
    right_rig = rig.right()
    right_renderer = renderer_for(field, right_rig, prefetch=True, disk_cache=p.cache) if pair else None
    rgb_out = node.frame_output("left" if pair else "rgb")
    depth_out = node.frame_output("depth") if "depth" in node.spec.outputs else None
    # the first frame's patches take seconds to rasterise (from the cache a few hundredths): build
    # them before the frame loop starts, at the pose the world starts from
    first = node.wait_for("pose")
    with node.preparing("building the field's first patches") as progress:
        for r, share in ((renderer, (0.0, 0.5 if pair else 1.0)), (right_renderer, (0.5, 1.0))):
            if r is not None:
                r.prepare(Pose(first.x_m, first.y_m, first.yaw_rad),
                          lambda q, a=share[0], b=share[1]: progress(a + (b - a) * q))
    k = 0
    poses: collections.deque = collections.deque(maxlen=4096)
    last = None
    for now_ns in node.every(1.0 / p.rate_hz):
        # the first pose at or after this tick (the newest could be later: in lockstep with an
        # unpaced sim_steer the sim runs on to its hold point while a frame renders)
        pose_msg = None
        deadline = time.monotonic() + p.pose_wait_s
        while not node.stopping:
            for m in node.inputs("pose", timeout_s=0.0):
                if m is None:
                    break
                poses.append(m)
            while poses and poses[0].stamp_ns < now_ns:
                last = poses.popleft()
            if poses:
                pose_msg = poses[0]
                break
            if time.monotonic() >= deadline:
                break
            time.sleep(0.0005)
        if pose_msg is None:
            pose_msg = last if last is not None else node.latest("pose")
        stamp = pose_msg.stamp_ns
        pose = Pose(pose_msg.x_m, pose_msg.y_m, pose_msg.yaw_rad)
        rgb = rgb_out.loan("bgr8", rig.width, rig.height)
        depth = depth_out.loan("16UC1", rig.width, rig.height) if depth_out is not None else None
        renderer.render(pose, seed=k, out_rgb=rgb.data, out_depth=depth.data if depth is not None else None)
        rgb_out.send(rgb, stamp)
        if depth is not None:
            depth_out.send(depth, stamp)
        if pair:
            right = node.frame_output("right").loan("bgr8", rig.width, rig.height)
            right_renderer.render(pose, seed=k + 1_000_003, out_rgb=right.data)
            node.frame_output("right").send(right, stamp)
            node.publish("left_info", rig.info(stamp, p.frame_id + "_left"))
            node.publish("right_info", right_rig.info(stamp, p.frame_id + "_right"))
        else:
            node.publish("info", rig.info(stamp, p.frame_id))
        if "truth" in node.spec.outputs:
            t = truth(field, pose, rig if p.truth_bolls else None, stamp, pose_msg.speed_mps, pose_msg.steer_rad)
            node.publish("truth", msgspec.structs.replace(t, crop=p.crop, field_overrides=dict(p.field)))
        k += 1
