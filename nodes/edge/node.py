"""The edge node's shell: depth + calibration in, EdgeMsg on `edge` out (seed 003).

Subscribes, decodes, calls `track.step`, publishes. Nothing else: see README.md.
"""
from __future__ import annotations

from rowpilot.geometry import cloud_from_depth
from rowpilot.nodes.edge.params import EdgeParams as Params
from rowpilot.nodes.edge.track import EdgeTrack, step

__all__ = ["Params", "main"]


def main(node) -> None:
    params = node.params(Params)  # graph.yaml params + --set, validated once
    info = node.wait_for("info")  # health says "waiting" until the calibration arrives
    if info is None:  # stopped while waiting
        return
    track = EdgeTrack.empty(params)
    for frame in node.inputs("depth"):  # latest-only: a slow frame drops the ones behind it
        latest = node.latest("info")
        info = latest if latest is not None else info
        cloud = cloud_from_depth(frame.data, info, params.pixel_stride)
        track, edge = step(track, cloud, params)
        node.count("filled_cells", edge.filled_cells)  # §5 repairs the grid: shown in health
        node.publish("edge", edge.to_message(stamp_ns=frame.stamp_ns))
