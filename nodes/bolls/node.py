"""bolls: the cotton-boll tracker node (seed 000 §2.3-2.4). Reads camera/rgb, camera/depth and
camera/info; publishes `bolls` (rowpilot.messages.bolls.BollsMsg)."""
from __future__ import annotations

import cv2

from rowpilot.nodes.bolls.params import BollsParams as Params
from rowpilot.nodes.bolls.motion import make_orb
from rowpilot.nodes.bolls.track import TrackState, step, to_message

__all__ = ["Params", "main"]

SLOP_NS = 5_000_000  # rgb and depth of one stereo frame carry the same stamp; 5 ms covers a driver's rounding


def main(node) -> None:
    params = node.params(Params)
    cv2.setRNGSeed(params.seed)
    orb = make_orb(params)
    info = node.wait_for("info")
    state = TrackState.empty()
    for rgb, depth in node.synced("rgb", "depth", slop_ns=SLOP_NS):
        info = node.latest("info") or info
        state, res = step(state, rgb.data, depth.data, info, rgb.stamp_ns, params, rgb.encoding, orb)
        if not res.ok:
            node.count(f"bad_frames_{res.bad_reason}")
        if res.reanchored:
            node.count("reanchors")
        node.count("new_bolls", len(res.new_ids))
        node.publish("bolls", to_message(res, params))
