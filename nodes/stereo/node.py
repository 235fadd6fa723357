"""The stereo node: a left/right pair (a camera without on-device depth, or the simulator's pair
mode) -> depth in mm aligned to the rectified left image, that image, and its calibration."""
from __future__ import annotations

import cv2
import msgspec

from rowpilot.nodes.stereo.params import StereoParams as Params
from rowpilot.nodes.stereo.sgbm import depth_mm, matcher, rectification

INFO_EVERY = 30  # frames between republished calibrations (for late joiners and recorders)


def main(node) -> None:
    p = node.params(Params)
    left_info = node.wait_for("left_info")
    right_info = node.wait_for("right_info") if "right_info" in node.spec.inputs else None
    rect = rectification(left_info, right_info, p.rectify)
    cv2.setNumThreads(p.threads)
    m = matcher(p, rect)
    for n, (left, right) in enumerate(node.synced("left", "right")):
        depth, left_rect = depth_mm(left.data, right.data, rect, m, p.max_depth_m)
        node.frame_output("depth").publish(depth, "16UC1", left.stamp_ns)
        node.frame_output("rgb").publish(left_rect, left.encoding, left.stamp_ns)
        if n % INFO_EVERY == 0:
            node.publish("info", msgspec.structs.replace(rect.info, stamp_ns=left.stamp_ns))
