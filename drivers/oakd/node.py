"""The oakd driver: an OAK-D camera's colour image and aligned depth on camera/rgb, camera/depth and
its calibration on camera/info (seed 002 used an OAK-D-S2)."""
from __future__ import annotations

import depthai as dai
import msgspec

from rowpilot.drivers.oakd import convert, pipeline
from rowpilot.drivers.oakd.params import OakdParams as Params
from rowpilot.geometry import mount_transform


def main(node) -> None:
    p = node.params(Params)
    device = pipeline.open_device(p)  # DeviceError with what to do when there is none
    T = mount_transform(p.mount_x_m, p.mount_y_m, p.mount_z_m, p.mount_pitch_down_deg, p.mount_yaw_deg, p.mount_roll_deg)
    info = convert.camera_info_from_calibration(device.readCalibration(), p.width, p.height, T)
    node.log.info("OAK-D %s: %dx%d at %g fps, fx %.1f, baseline %s m", device.getDeviceId(), p.width, p.height, p.fps,
                  info.fx, info.baseline_m)
    with dai.Pipeline(device) as pl:
        queue = pipeline.build(pl, p)
        pl.start()
        stamp = convert.StampMapper(node.clock.now_ns())
        last_info_ns = 0
        while pl.isRunning() and not node.stopping:
            msg = queue.tryGet()
            if msg is None:
                node.clock.sleep(0.002)
                continue
            frames = {"rgb": msg} if isinstance(msg, dai.ImgFrame) else {k: msg[k] for k in ("rgb", "depth")}
            stamp_ns = stamp(frames["rgb"])
            for output, img in frames.items():
                encoding, data = convert.image_from_imgframe(img)
                node.frame_output(output).publish(data, encoding, stamp_ns)
            if stamp_ns - last_info_ns >= p.info_period_s * 1e9:
                node.publish("info", msgspec.structs.replace(info, stamp_ns=stamp_ns))
                last_info_ns = stamp_ns

