"""The simulated world never runs ahead of the wall in a burst (issue 20: held for its camera, it
caught up 0.2 s of sim time in a few ms, faster than the pilot could answer, and the steer watchdog,
on that clock, tripped 7 times in 25 s of fault-free driving)."""
import json
import time

from rowpilot.testing import BusProbe, launch_graph

GRAPH = """
namespace: simpace/1
clock: driven
nodes:
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    # the test is its camera: a frame's truth every 0.5 s of wall time, at the clock's newest time
    params: {{kind: beet, seed: 2, link: {tmp}/steer, rate: 1.0, lockstep_first_timeout_s: 5.0,
              lockstep_timeout_s: 5.0}}
    inputs: {{camera_truth: sim/truth}}
    outputs: {{clock: clock, pose: sim/pose}}
"""


def test_held_for_its_camera_the_world_goes_on_at_real_time_not_in_a_burst(tmp_path):
    from rowpilot.messages import encode, encoding_for
    from rowpilot.messages.sim import Truth

    with launch_graph(GRAPH.format(tmp=tmp_path), tmp_path) as g:
        with BusProbe(g.hub, g.namespace, ["clock"], decode=False) as probe:
            arrivals = []
            sub = probe.session.declare_subscriber(
                f"{g.namespace}/clock", lambda s: arrivals.append((time.monotonic(), s.payload.to_bytes())))
            truth = probe.publisher("sim/truth")
            probe.wait("clock", timeout_s=30)
            deadline = time.monotonic() + 10  # the probe's own subscriber may see the first tick before this one
            while not arrivals and time.monotonic() < deadline:
                time.sleep(0.01)
            end = time.monotonic() + 6.0
            k = 0
            while time.monotonic() < end:  # a slow camera: 2 frames a second of wall time
                now = json.loads(arrivals[-1][1])["stamp_ns"]
                k += 1
                truth.put(encode(Truth(stamp_ns=now, seq=k, field_kind="beet", seed=2, difficulty="default",
                                       x_m=0.0, y_m=0.0, yaw_rad=0.0, lat_deg=0.0, lon_deg=0.0, heading_deg=0.0)),
                          encoding=encoding_for(Truth))
                time.sleep(0.5)
            sub.undeclare()
    ticks = [(t, json.loads(b)["stamp_ns"]) for t, b in arrivals]
    assert len(ticks) > 50
    # the most sim time that passed within any 0.1 s of wall time
    worst, j = 0.0, 0
    for i in range(len(ticks)):
        while ticks[i][0] - ticks[j][0] > 0.1:
            j += 1
        worst = max(worst, (ticks[i][1] - ticks[j][1]) / 1e9)
    assert worst <= 0.15, f"{worst:.3f} s of sim time within 0.1 s of wall time"
