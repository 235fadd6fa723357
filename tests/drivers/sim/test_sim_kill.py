"""A killed simulated driver stops the simulated time for no longer than its restart (issue 20).

sim_steer restarted from the field's start pose and start time: every other node's driven clock (it
only goes forward) stood still until the new world's time passed the old one, minutes into a run,
and the rover jumped back to the start. Here the world goes on where it was (its `<link>.world`);
a killed camera holds the world (lockstep) only until it renders again; the GNSS does not hold it.
"""
from __future__ import annotations

import json
import os
import signal
import threading
import time

from rowpilot.testing import launch_graph



def graph(graphs, tmp) -> str:
    restart = {"restart": {"policy": "always", "backoff_s": 0.2}}
    # no steer driver: the vehicle drives straight on at its idle speed, so a jump back shows
    return graphs.yaml("simkill/1",
                       {**graphs.sim_steer(f"{tmp}/steer", seed=3, lockstep=True, idle_speed_mps=1.0,
                                           lockstep_period_s=0.5), **restart},
                       {**graphs.sim_gnss(f"{tmp}/gnss", 5, seed=3), **restart},
                       {**graphs.sim_camera(96, 54, 2, seed=3, name="camera"), **restart}, clock="driven")


def test_a_killed_sim_driver_stops_the_world_no_longer_than_its_restart(tmp_path, graphs, poll):
    from rowpilot.bus import BusConfig, open_session

    ticks, poses, status = [], [], {}
    lock = threading.Lock()

    def on_clock(s):
        with lock:
            ticks.append((time.monotonic(), json.loads(s.payload.to_bytes())["stamp_ns"]))

    def on_pose(s):
        p = json.loads(s.payload.to_bytes())
        with lock:
            poses.append((time.monotonic(), p["stamp_ns"], p["x_m"], p["y_m"]))

    def on_status(s):
        status.update({n["name"]: n for n in json.loads(s.payload.to_bytes())["nodes"]})

    def wait(pred, timeout_s):
        return poll(pred, timeout_s, every_s=0.05)

    def running(name, not_pid=None):
        n = status.get(name)
        return n is not None and n["state"] == "running" and n["pid"] not in (None, not_pid)

    with launch_graph(graph(graphs, tmp_path), tmp_path) as g:
        session = open_session(BusConfig(hub=g.hub))
        subs = [session.declare_subscriber(f"{g.namespace}/{k}", f)
                for k, f in (("clock", on_clock), ("sim/pose", on_pose), ("launch/status", on_status))]
        try:
            assert wait(lambda: len(ticks) > 100 and all(running(n) for n in ("sim_steer", "sim_gnss", "camera")), 90), \
                g.output()[-3000:]
            results = {}
            for victim in ("sim_gnss", "camera", "sim_steer"):
                time.sleep(1.0)
                with lock:
                    c0, p0 = ticks[-1][1], poses[-1]
                pid = status[victim]["pid"]
                t_kill = time.monotonic()
                os.kill(pid, signal.SIGKILL)
                assert wait(lambda: running(victim, pid), 30), f"{victim} did not come back"
                back_s = time.monotonic() - t_kill
                # the world goes on: 0.5 s of sim time past where it was
                assert wait(lambda: ticks[-1][1] >= c0 + 0.5e9, back_s + 15), \
                    f"kill -9 {victim}: the clock stood at {(ticks[-1][1] - c0) / 1e9:+.2f} s for " \
                    f"{time.monotonic() - t_kill:.1f} s (back after {back_s:.1f} s)"
                with lock:
                    after = [c for t, c in ticks if t > t_kill]
                    moved = [p for p in poses if p[0] > t_kill]
                    t_on = next(t for t, c in ticks if t > t_kill and c >= c0 + 0.5e9)
                results[victim] = (round(back_s, 2), round(t_on - t_kill, 2))
                # never back in time, never a jump across the field
                assert min(after) >= c0 - 0.1e9, f"kill -9 {victim}: the clock went back {(c0 - min(after)) / 1e9:.2f} s"
                first = moved[0]
                assert abs(first[2] - p0[2]) + abs(first[3] - p0[3]) < 0.5, (victim, p0, first)
                # stopped no longer than the restart: 0.5 s of sim time within a few seconds of it
                assert t_on - t_kill <= back_s + 6.0, (victim, results[victim])
            print("kill: (back s, 0.5 s of sim time again after s):", results)
        finally:
            for s in subs:
                s.undeclare()
            session.close()
