"""Start-up of the simulated world (issue 24): the world in lockstep with a camera that has to build
its field first.

sim_steer holds its clock until the camera's frame that is due; before the camera's first frame it
waits up to lockstep_first_timeout_s. The camera renders at a pose: a sim_steer that waited before
its first pose was out held both until that timeout (30 s of every start of the default graph).
"""
import time

from rowpilot.testing import BusProbe, launch_graph

FIRST_TIMEOUT_S = 60.0

GRAPH = """
namespace: simstart/1
clock: driven
bus: {{multicast_scouting: false, shared_memory: true}}
nodes:
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    params: {{kind: beet, seed: 3, link: {tmp}/steer, lockstep_period_s: 0.5,
             lockstep_first_timeout_s: {first}}}
    inputs: {{camera_truth: sim/truth}}
    outputs: {{clock: clock, pose: sim/pose}}
  - name: sim_camera
    run: rowpilot.drivers.sim_camera
    params: {{kind: beet, seed: 3, width: 96, height: 54, rate_hz: 2}}
    inputs: {{pose: sim/pose}}
    outputs: {{rgb: camera/rgb, depth: camera/depth, info: camera/info, truth: sim/truth}}
"""


def test_the_world_in_lockstep_lets_the_camera_render_its_first_frame_at_once(tmp_path):
    t0 = time.monotonic()
    with launch_graph(GRAPH.format(tmp=tmp_path, first=FIRST_TIMEOUT_S), tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["camera/info", "node/sim_steer/health"]) as probe:
        probe.wait("camera/info", timeout_s=FIRST_TIMEOUT_S + 30)
        first_frame_s = time.monotonic() - t0
        # well before the first-frame timeout (it takes a few seconds, more on a loaded machine)
        assert first_frame_s < FIRST_TIMEOUT_S * 2 / 3, g.output()[-3000:]
        probe.wait("camera/info", timeout_s=30, count=3)
        health = probe.wait("node/sim_steer/health", timeout_s=10,
                            where=lambda h: h.stamp_ns >= probe.received["camera/info"][2].stamp_ns)
        assert "lockstep_timeouts" not in health.counters, health.counters


WORLD_ONLY = """
namespace: simlate/1
clock: driven
bus: {{multicast_scouting: false, shared_memory: true}}
nodes:
  - name: sim_steer
    run: rowpilot.drivers.sim_steer
    params: {{kind: beet, seed: 3, link: {tmp}/steer, lockstep_first_timeout_s: {first}}}
    inputs: {{camera_truth: sim/truth}}
    outputs: {{clock: clock, pose: sim/pose}}
"""


def test_a_camera_that_subscribes_late_still_gets_the_held_pose_and_clock(tmp_path):
    """The world holds its first pose until the camera's first frame; a camera that subscribes after
    that pose went out (it started later than the world) gets it again within a second."""
    with launch_graph(WORLD_ONLY.format(tmp=tmp_path, first=FIRST_TIMEOUT_S), tmp_path) as g:
        with BusProbe(g.hub, g.namespace, ["sim/pose"]) as early:
            early.wait("sim/pose", timeout_s=60)
        # the world now holds its clock for a camera that has not subscribed yet
        with BusProbe(g.hub, g.namespace, ["sim/pose", "clock"]) as late:
            t0 = time.monotonic()
            pose = late.wait("sim/pose", timeout_s=FIRST_TIMEOUT_S / 2)
            assert time.monotonic() - t0 < 5.0
            late.wait("clock", timeout_s=5, where=lambda c: c.stamp_ns == pose.stamp_ns)
