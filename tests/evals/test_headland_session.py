"""evals/headland_session.py on a recording written with the project's MCAP writer: a scripted headland turn on
the default graph's cotton field, whose figures are known by construction."""
from __future__ import annotations

import math

import numpy as np
import pytest

from rowpilot.evals.headland_session import report
from rowpilot.messages import encode
from rowpilot.messages.headland import HeadlandMsg
from rowpilot.messages.sim import SimPose
from rowpilot.messages.steer import SteerCmd
from rowpilot.recorder.mcapfile import McapWriter
from rowpilot.sim import make_field

T0 = 1_780_000_000_000_000_000


def test_session_report_of_a_scripted_turn(tmp_path):
    field = make_field("cotton", 0)
    L = field.headland_x_m
    path = str(tmp_path / "run.mcap")
    w = McapWriter(path, deterministic=True)
    ch = {k: w.add_channel(f"rover/1/{k}", "json", 0) for k in ("sim/pose", "headland", "steer/cmd")}
    seq = {k: 0 for k in ch}

    def put(key, msg, t_s):
        ns = T0 + int(round(t_s * 1e9))
        seq[key] += 1
        w.add_message(ch[key], ns, ns, seq[key], encode(msg))

    # on the pass between the middle rows (rows frame y = 0) up to 2.0 m past the row end, then a
    # half circle (radius 0.899 m) into the pass two rows to the right, 3 cm left of its centre
    # (y = -1.828 + 0.03), and back along it
    pts = [(x, 0.0, 0.0) for x in np.arange(40.0, L + 2.0, 0.05)]
    r = (1.828 - 0.03) / 2
    for a in np.linspace(0.0, math.pi, 120):
        pts.append((L + 2.0 + r * math.sin(a), -r + r * math.cos(a), -a))
    pts += [(x, -1.828 + 0.03, math.pi) for x in np.arange(L + 2.0, 40.0, -0.05)]
    for i, (x, y, yaw) in enumerate(pts):
        t = 0.06 * i
        put("sim/pose", SimPose(stamp_ns=T0 + int(round(t * 1e9)), seq=i, x_m=float(x),
                                y_m=float(y + field.row_shift_m(x)), yaw_rad=float(yaw), speed_mps=0.83,
                                yaw_rate_rad_s=0.0, steer_rad=0.0), t)
        mode, turns = ("headland", 0) if L - 2 < x and i < len(pts) // 2 + 60 else ("pure-pursuit", 0)
        if i >= len(pts) // 2 + 60:
            mode, turns = "pure-pursuit", 1
        put("steer/cmd", SteerCmd(stamp_ns=T0 + int(round(t * 1e9)), seq=i, steer_angle_rad=0.0, speed_mps=0.83,
                                  steer_on=True, mode=mode, turns=turns), t)
        if i % 10 == 0 and x < L - 2.0 and yaw == 0.0:
            # the true row end from 8 m ahead; one false end 3 m ahead at x = 45 m
            if L - x < 8.0 or abs(x - 45.0) < 0.26:
                d = 3.0 if abs(x - 45.0) < 0.26 else L - x + 0.1
                put("headland", HeadlandMsg(stamp_ns=T0 + int(round(t * 1e9)), seq=i, detected=True,
                                            distance_m=float(d)), t)
    w.close()
    out = report(path, "cotton", 0)
    assert out["false_ends"] == 1
    assert out["first_detection_m"] == pytest.approx(3.0)
    assert out["turns"] == 1
    # the rover leaves its pass 10 cm off: on the half circle just past x = L + 2
    assert 2.0 <= out["turn_start_past_end_m"] < 2.6
    assert out["landing_cm"] == pytest.approx(3.0, abs=0.5)
