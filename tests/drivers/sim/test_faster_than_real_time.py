"""Faster than real time (issue 3): sim_steer unpaced (`rate: .inf`) in lockstep with the camera.

sim_steer holds its clock until the camera's truth for the frame that is due has arrived, so the
sim runs as fast as the slowest of them: here the sim clock must advance faster than the wall
clock while the camera still delivers every frame of its rate on the sim clock (none skipped).

lockstep_period_s is the camera's period (sim_steer adds the slack of a pose interval itself: a
frame carries the stamp of the pose the camera rendered, which may lag its tick).
"""
import math
import time

import pytest

from rowpilot.testing import BusProbe, launch_graph

PERIOD_S = 0.5


@pytest.mark.slow
def test_unpaced_sim_runs_faster_than_the_wall_and_the_camera_keeps_every_frame(tmp_path, graphs):
    yaml_text = graphs.yaml("simfast/1",
                            graphs.sim_steer(f"{tmp_path}/steer", seed=3, lockstep=True, rate=float("inf"),
                                             idle_speed_mps=1.0, lockstep_period_s=PERIOD_S, lockstep_timeout_s=30.0),
                            {**graphs.sim_camera(96, 54, 1.0 / PERIOD_S, seed=3), "hang_timeout_s": 30},
                            clock="driven", bus={"multicast_scouting": False, "shared_memory": True})
    with launch_graph(yaml_text, tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["camera/info", "sim/truth"]) as probe:
        # until the camera's first truth arrives sim_steer runs unpaced: measure from the 4th frame
        probe.wait("camera/info", timeout_s=90, count=4)
        n = 24                                          # 12 s of sim time, the rover driving at 1 m/s
        wall0 = time.monotonic()
        first = len(probe.received["camera/info"])
        probe.wait("camera/info", timeout_s=60, count=first + n)
        wall = time.monotonic() - wall0
        infos = probe.received["camera/info"][first - 1:first + n]
        stamps = [m.stamp_ns * 1e-9 for m in infos]
        sim = stamps[-1] - stamps[0]
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        out = g.output()[-3000:]
        # every frame: one per period of sim time, none skipped (a skipped frame is a gap of 2 periods)
        # (each frame shows the first pose at or after its tick: poses come every 20 ms)
        assert min(gaps) > PERIOD_S - 0.021 and max(gaps) < PERIOD_S + 0.021, f"frames missing or late: gaps {gaps}\n{out}"
        assert sim == pytest.approx(n * PERIOD_S, abs=0.021), (sim, gaps)
        assert "ticks_skipped" not in out and "lockstep_timeouts" not in out
        # each frame's truth went out with it (that is what sim_steer waits for)
        probe.wait("sim/truth", timeout_s=30, where=lambda m: m.stamp_ns >= infos[-1].stamp_ns)
        truths = {m.stamp_ns for m in probe.received["sim/truth"]}
        assert {m.stamp_ns for m in infos} <= truths
        # faster than real time
        speedup = sim / wall
        print(f"sim {sim:.1f} s in {wall:.1f} s wall: {speedup:.1f}x real time, frame gaps "
              f"{min(gaps):.2f}-{max(gaps):.2f} s sim")
        assert speedup > 1.5, f"the sim ran at only {speedup:.2f}x real time\n{out}"
        assert math.isfinite(speedup)
