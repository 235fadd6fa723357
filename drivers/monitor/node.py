"""The monitor: a live status line (speed, fix quality, cross-track error, what each node sees) and
a picture of the camera view with the detections drawn on it, refreshed in a file you can open.

Every input is optional; wire the ones the graph has. With a second, forward camera wired as `front`,
the headland and its turn path are drawn on that view (their pixels are its), shown to the right of
the main one. The picture is replaced atomically, so a viewer never reads half a file.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from rowpilot import operator as operator_cmd
from rowpilot.drivers.monitor.draw import banner, overlay, status_line
from rowpilot.params import param

OPTIONAL = ("state", "fix", "cmd", "truth", "rows", "bolls", "edge", "headland", "info")
DRAWN = ("info", "truth", "rows", "bolls", "edge", "headland")


@dataclass(frozen=True)
class Params:
    period_s: float = param(1.0, gt=0)  # how often the line is printed and the picture written
    picture: str = param("out/view.png", output_path=True)  # "" = no picture
    max_width_px: int = param(960, gt=0)  # the picture is scaled down to this width


def main(node) -> None:
    p = node.params(Params)
    wired = [n for n in OPTIONAL if n in node.spec.inputs]
    wired_images = [n for n in ("rgb", "front") if n in node.spec.inputs]
    out = Path(p.picture) if p.picture else None
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
    start_ns = None
    written = False
    operator = operator_cmd.for_node(node)  # who stopped the rover, when and why (operator/cmd)
    for now_ns in node.every(p.period_s):
        latest = {n: node.latest(n) for n in wired}
        start_ns = start_ns or now_ns
        held = operator.state()
        node.log.info("%s", status_line(now_ns, start_ns, operator=held,
                                        **{k: v for k, v in latest.items() if k != "info"}))
        rgb = node.latest("rgb") if "rgb" in node.spec.inputs else None
        front = node.latest("front") if "front" in node.spec.inputs else None
        if out is not None and rgb is not None:
            drawn = {k: v for k, v in latest.items() if k in DRAWN and not (k == "headland" and "front" in wired_images)}
            img = overlay(rgb.data, **drawn)
            if front is not None:
                view = overlay(front.data, headland=latest.get("headland"))
                h = img.shape[0]
                view = cv2.resize(view, (int(view.shape[1] * h / view.shape[0]), h), interpolation=cv2.INTER_AREA)
                img = np.hstack([img, view])
            if img.shape[1] > p.max_width_px:
                scale = p.max_width_px / img.shape[1]
                img = cv2.resize(img, (p.max_width_px, int(img.shape[0] * scale)), interpolation=cv2.INTER_AREA)
            img = banner(img, held)
            tmp = out.with_suffix(".tmp.png")
            cv2.imwrite(str(tmp), img)
            os.replace(tmp, out)
            if not written:
                node.log.info("picture of the camera view with detections: %s (refreshed every %g s)",
                              out.resolve(), p.period_s)
                written = True
