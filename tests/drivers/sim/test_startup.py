"""Start-up of the simulated world (issue 24): the world in lockstep with a camera that has to build
its field first.

sim_steer holds its clock until the camera's frame that is due; before the camera's first frame it
waits up to lockstep_first_timeout_s. The camera renders at a pose: a sim_steer that waited before
its first pose was out held both until that timeout (30 s of every start of the default graph).
"""
import time

from rowpilot.testing import BusProbe, launch_graph

FIRST_TIMEOUT_S = 60.0

BUS = {"multicast_scouting": False, "shared_memory": True}


def test_the_world_in_lockstep_lets_the_camera_render_its_first_frame_at_once(tmp_path, graphs):
    graph = graphs.yaml("simstart/1", graphs.sim_steer(f"{tmp_path}/steer", seed=3, lockstep=True, lockstep_period_s=0.5,
                                                       lockstep_first_timeout_s=FIRST_TIMEOUT_S),
                        graphs.sim_camera(96, 54, 2, seed=3), clock="driven", bus=BUS)
    t0 = time.monotonic()
    with launch_graph(graph, tmp_path) as g, \
            BusProbe(g.hub, g.namespace, ["camera/info", "node/sim_steer/health"]) as probe:
        probe.wait("camera/info", timeout_s=FIRST_TIMEOUT_S + 30)
        first_frame_s = time.monotonic() - t0
        # well before the first-frame timeout (it takes a few seconds, more on a loaded machine)
        assert first_frame_s < FIRST_TIMEOUT_S * 2 / 3, g.output()[-3000:]
        probe.wait("camera/info", timeout_s=30, count=3)
        health = probe.wait("node/sim_steer/health", timeout_s=10,
                            where=lambda h: h.stamp_ns >= probe.received["camera/info"][2].stamp_ns)
        assert "lockstep_timeouts" not in health.counters, health.counters


def test_a_camera_that_subscribes_late_still_gets_the_held_pose_and_clock(tmp_path, graphs):
    """The world holds its first pose until the camera's first frame; a camera that subscribes after
    that pose went out (it started later than the world) gets it again within a second."""
    world_only = graphs.yaml("simlate/1", graphs.sim_steer(f"{tmp_path}/steer", seed=3, lockstep=True,
                                                           lockstep_first_timeout_s=FIRST_TIMEOUT_S),
                             clock="driven", bus=BUS)
    with launch_graph(world_only, tmp_path) as g:
        with BusProbe(g.hub, g.namespace, ["sim/pose"]) as early:
            early.wait("sim/pose", timeout_s=60)
        # the world now holds its clock for a camera that has not subscribed yet
        with BusProbe(g.hub, g.namespace, ["sim/pose", "clock"]) as late:
            t0 = time.monotonic()
            pose = late.wait("sim/pose", timeout_s=FIRST_TIMEOUT_S / 2)
            assert time.monotonic() - t0 < 5.0
            late.wait("clock", timeout_s=5, where=lambda c: c.stamp_ns == pose.stamp_ns)
