"""`rowpilot devices`: the OAK-D cameras depthai can see."""
from __future__ import annotations

import argparse


def devices_main(argv: list[str]) -> int:
    argparse.ArgumentParser(prog="rowpilot devices", description="list attached OAK-D cameras").parse_args(argv)
    from rowpilot.drivers.oakd.pipeline import list_devices

    found = list_devices()
    if not found:
        print("no OAK-D camera found (USB or network). Check the cable and power; in a container pass /dev/bus/usb.")
        return 1
    for d in found:
        print(f"{d.getDeviceId()}  {d.name}  {d.state.name}  {d.protocol.name}  {d.platform.name}")
    return 0
