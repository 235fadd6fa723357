"""Headland node costs per frame: detect (geometric), the §2.5 turn path and its projection.

CPU time (time.process_time) per call, median over repeats, on rowpilot.sim soybean frames 6 m
before the row end; the machine may be shared, so CPU time rather than wall time.
Last line: summary: detect_ms_640x480=<x> detect_ms_1280x960=<x> path_ms=<x> project_ms=<x>
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from rowpilot.evals.common import headland_rig
from rowpilot.nodes.headland.detect import Calib, detect
from rowpilot.nodes.headland.params import HeadlandParams
from rowpilot.nodes.headland.path import project_path, resample, turn_path
from rowpilot.sim import make_field, render


def cpu_ms(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        ts.append((time.process_time() - t0) * 1e3)
    return statistics.median(ts)


def main() -> None:
    field = make_field("soybean", 0)
    p = HeadlandParams()
    out = {}
    for w, h in ((640, 480), (1280, 960)):
        rig = headland_rig()
        rig = rig.resized(w, h) if (w, h) != (rig.width, rig.height) else rig
        calib = Calib.from_info(rig.info(0))
        X = field.headland_x_m - 6.5
        bgr, depth = render(field, (X, float(field.row_shift_m(X)), 0.0), rig, seed=1)
        det = detect(bgr, depth, calib, p)
        out[f"detect_ms_{w}x{h}"] = cpu_ms(lambda: detect(bgr, depth, calib, p), 9)
        print(f"detect {w}x{h}: {out[f'detect_ms_{w}x{h}']:.1f} ms CPU (median of 9), detected {det.detected}, "
              f"distance {det.distance_m}")
    tp = turn_path((6.0, 0.05), 0.01, 0.02, p)
    out["path_ms"] = cpu_ms(lambda: turn_path((6.0, 0.05), 0.01, 0.02, p), 21)
    fine = resample(tp.points, p.project_step_m)
    pts = np.c_[fine, np.zeros(len(fine))]
    info = headland_rig().info(0)
    out["project_ms"] = cpu_ms(lambda: project_path(pts, info.K(), info.dist(), info.T(), 640, 480), 21)
    print(f"turn path ({len(tp.points)} points, {tp.pattern}): {out['path_ms']:.2f} ms; projection of "
          f"{len(pts)} points: {out['project_ms']:.2f} ms")
    print("summary: " + " ".join(f"{k}={v:.2f}" for k, v in out.items()))


if __name__ == "__main__":
    main()
