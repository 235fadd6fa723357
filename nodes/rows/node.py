"""The rows node: camera frames in, RowsMsg out on `rows`. The algorithm is in the other modules."""
from __future__ import annotations

import numpy as np

from rowpilot.geometry import Camera
from rowpilot.messages.rows import RowLine, RowsMsg
from rowpilot.nodes.rows.detect import detect
from rowpilot.nodes.rows.geometry import RowsResult
from rowpilot.nodes.rows.params import RowsParams as Params


def seen_x_m(result: RowsResult, camera: Camera) -> float | None:
    """The median ground x (vehicle frame) of the rows' overlays: where ahead the rows were seen."""
    uv = [p for r in result.rows for p in r.polyline_px]
    if not uv:
        return None
    xy, ok = camera.pixels_to_ground(np.asarray(uv, np.float64))
    return float(np.median(xy[ok, 0])) if ok.any() else None


def to_message(result: RowsResult, params: Params, stamp_ns: int, elapsed_s: float, width: int, height: int,
               camera: Camera | None = None) -> RowsMsg:
    method = params.method + (f"/{params.pattern_algorithm}" if params.method == "pattern" else "")
    return RowsMsg(
        stamp_ns=stamp_ns, method=method, quality=result.quality, confidence=result.confidence,
        nearest_row_offset_m=result.nearest_row_offset_m, centre_offset_m=result.centre_offset_m,
        centre_heading_rad=result.centre_heading_rad, heading_rad=result.heading_rad,
        row_spacing_m=result.spacing_m, seen_x_m=seen_x_m(result, camera) if camera is not None else None,
        rows=[RowLine(offset_m=r.offset_m, heading_rad=r.heading_rad,
                      polyline_px=[[float(u), float(v)] for u, v in r.polyline_px]) for r in result.rows],
        image_width_px=width, image_height_px=height, elapsed_ms=1000.0 * elapsed_s, reason=result.reason)


def main(node) -> None:
    params = node.params(Params)
    params.validate()
    camera = Camera.from_info(node.wait_for("info"))
    # depth-window and the height feature read depth; the colour methods read rgb
    uses_depth = params.method == "depth-window" or (params.method == "pattern" and params.feature == "depth")
    for frame in node.inputs("depth" if uses_depth else "rgb"):
        if (frame.width, frame.height) != (camera.width, camera.height):
            camera = camera.scaled(frame.width, frame.height)
        result, elapsed = detect(camera, params, bgr=None if uses_depth else frame.data,
                                 depth_mm=frame.data if uses_depth else None)
        node.count(f"quality_{result.quality}")
        node.publish("rows", to_message(result, params, frame.stamp_ns, elapsed, frame.width, frame.height, camera))
