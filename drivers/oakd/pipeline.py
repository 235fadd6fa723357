"""The depthai v3 pipeline: the colour camera plus stereo depth aligned to it on the device.

Needs a device; everything it produces is converted by rowpilot.drivers.oakd.convert.
"""
from __future__ import annotations

import depthai as dai

from rowpilot.drivers.oakd.params import OakdParams
from rowpilot.errors import DeviceError


def list_devices() -> list[dai.DeviceInfo]:
    return list(dai.Device.getAllAvailableDevices())


def open_device(p: OakdParams) -> dai.Device:
    found = list_devices()
    if not found:
        raise DeviceError("no OAK-D camera found: depthai sees no device on USB or the network. Check the cable "
                          "(USB3, powered), then `rowpilot devices` lists what is attached. In a container, pass "
                          "-v /dev/bus/usb:/dev/bus/usb --device-cgroup-rule='c 189:* rmw'.")
    if p.device:
        match = [d for d in found if p.device in (d.getDeviceId(), d.name)]
        if not match:
            ids = ", ".join(f"{d.getDeviceId()} ({d.name})" for d in found)
            raise DeviceError(f"no OAK-D with id or address {p.device!r}; attached: {ids}")
        return dai.Device(match[0])
    return dai.Device(found[0])


def build(pipeline: dai.Pipeline, p: OakdParams):
    """Nodes of the pipeline; returns the output queue of synced (rgb, depth) groups, or of rgb alone."""
    rgb_cam = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
    rgb = rgb_cam.requestOutput((p.width, p.height), dai.ImgFrame.Type.BGR888i, fps=p.fps)
    if not p.depth:
        return rgb.createOutputQueue(maxSize=4, blocking=False)
    left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
    right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
    stereo = pipeline.create(dai.node.StereoDepth)
    stereo.setDefaultProfilePreset(getattr(dai.node.StereoDepth.PresetMode, p.depth_preset))
    stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
    stereo.setOutputSize(p.width, p.height)
    left.requestOutput((p.mono_width, p.mono_height), fps=p.fps).link(stereo.left)
    right.requestOutput((p.mono_width, p.mono_height), fps=p.fps).link(stereo.right)
    sync = pipeline.create(dai.node.Sync)
    rgb.link(sync.inputs["rgb"])
    stereo.depth.link(sync.inputs["depth"])
    return sync.out.createOutputQueue(maxSize=4, blocking=False)
