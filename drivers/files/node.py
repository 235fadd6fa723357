"""The files driver: a folder of images (optionally with depth PNGs) or a video, played as a camera
on camera/rgb, camera/depth and camera/info at a chosen rate."""
from __future__ import annotations

import msgspec

from rowpilot.drivers.files.params import FilesParams as Params
from rowpilot.drivers.files.source import camera_info, frames
from rowpilot.geometry import mount_transform


def main(node) -> None:
    p = node.params(Params)
    T = mount_transform(p.mount_x_m, p.mount_y_m, p.mount_z_m, p.mount_pitch_down_deg, p.mount_yaw_deg)

    def on_bad(name: str, why: str) -> None:
        node.count("bad_files")
        node.error(f"{name}: {why}; skipped")

    ticks = node.every(1.0 / p.rate_hz)
    info = None
    while not node.stopping:
        played = 0
        for _, bgr, depth, _name in frames(p, on_bad):
            stamp_ns = next(ticks, None)
            if stamp_ns is None:
                return
            if info is None or (info.width, info.height) != (bgr.shape[1], bgr.shape[0]):
                info = camera_info(p, bgr.shape[1], bgr.shape[0], T)
            node.publish("info", msgspec.structs.replace(info, stamp_ns=stamp_ns))
            node.frame_output("rgb").publish(bgr, "bgr8", stamp_ns)
            if depth is not None and "depth" in node.spec.outputs:
                node.frame_output("depth").publish(depth, "16UC1", stamp_ns)
            played += 1
        node.log.info("played %d frames from %s", played, p.path)
        if not p.loop or played == 0:
            return
