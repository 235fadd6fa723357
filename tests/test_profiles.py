"""Every crop's profile of graph.yaml launches and drives in the simulator (issue 16), and the one-camera
`vehicle-sim` mirror of the rover stops at a row end it cannot turn at, and before the field boundary.

Launched with the real launcher (each node its own process, the bus, the ptys); slow on a loaded
2-core machine (the cameras' first patches, then real time), hence marked slow."""
import math
from pathlib import Path

import pytest

from rowpilot.messages.sim import SimPose
from rowpilot.messages.state import State
from rowpilot.messages.steer import SteerCmd
from rowpilot.sim import make_field
from rowpilot.testing import BusProbe, launch_graph

REPO = Path(__file__).resolve().parents[1]
GRAPH = (REPO / "graph.yaml").read_text()


def _args(tmp_path, profile, *sets):
    sets = [f"sim_steer.link={tmp_path}/steer", f"steer.port={tmp_path}/steer",
            f"sim_gnss.link={tmp_path}/gnss", f"gnss.port={tmp_path}/gnss", f"monitor.picture={tmp_path}/view.png",
            f"recorder.output={tmp_path}/session.mcap", *sets]
    return ["--profile", profile, *[a for s in sets for a in ("--set", s)]]


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["soybean", "beet", "harvest", "vehicle-sim"])
def test_each_crop_profile_launches_and_drives_in_the_simulator(tmp_path, profile):
    with launch_graph(GRAPH, tmp_path, *_args(tmp_path, profile)) as g, \
            BusProbe(g.hub, g.namespace, ["state", "sim/pose", "steer/cmd"]) as probe:
        first = probe.wait("sim/pose", timeout_s=240, where=lambda p: isinstance(p, SimPose) and p.speed_mps > 0.5)
        # a few seconds of simulated driving on its line, under way with a valid RTK state
        later = probe.wait("sim/pose", timeout_s=180,
                           where=lambda p: isinstance(p, SimPose) and p.stamp_ns > first.stamp_ns + 5e9)
        assert math.hypot(later.x_m - first.x_m, later.y_m - first.y_m) > 2.5, g.output()[-3000:]
        state = probe.received["state"][-1]
        assert isinstance(state, State) and state.valid and abs(state.xte_m) < 0.3, g.output()[-3000:]
        assert [c for c in probe.received["steer/cmd"] if isinstance(c, SteerCmd) and c.mode == "pure-pursuit"]


@pytest.mark.slow
def test_the_vehicle_mirror_stops_at_the_row_end_it_cannot_see_to_turn(tmp_path):
    """vehicle-sim (one camera, 60° down: the view ends ~3 m ahead, no turn can be planned) set off
    8 m before the cotton rows end: the pilot stops with reason row-end, within 1 m past the end."""
    end = make_field("cotton", seed=0).headland_x_m
    with launch_graph(GRAPH, tmp_path, *_args(tmp_path, "vehicle-sim", f"sim_steer.start_x_m={end - 8.0}",
                                               "sim_steer.start_y_m=0.0")) as g, \
            BusProbe(g.hub, g.namespace, ["sim/pose", "steer/cmd"]) as probe:
        probe.wait("steer/cmd", timeout_s=300, where=lambda c: isinstance(c, SteerCmd) and c.reason == "row-end")
        stop = probe.wait("sim/pose", timeout_s=60, count=len(probe.received["sim/pose"]) + 20)
        poses = [p for p in probe.received["sim/pose"] if isinstance(p, SimPose)]
        assert stop.speed_mps == 0.0
        assert max(p.x_m for p in poses) < end + 1.0, (max(p.x_m for p in poses), end)
        assert max(p.x_m for p in poses) > end - 4.0  # it drove to the row end, it did not stop at once
        assert "the row ended" in g.output()


@pytest.mark.slow
def test_the_vehicle_mirror_stops_before_the_field_boundary(tmp_path):
    """vehicle-sim with a boundary (WGS84, from --set) across the rows 6 m before their end: the rover
    set off 14 m before the end stops (reason boundary) with its front inside, never across."""
    from rowpilot.geodesy import enu_to_geodetic

    fld = make_field("cotton", seed=0)
    end, p = fld.headland_x_m, fld.params
    east = end - 6.0
    ring = [[round(float(v), 9) for v in enu_to_geodetic(e, n, 0.0, p.lat0_deg, p.lon0_deg, p.alt0_m)[:2]]
            for e, n in ((-20.0, -10.0), (east, -10.0), (east, 10.0), (-20.0, 10.0))]
    with launch_graph(GRAPH, tmp_path, *_args(tmp_path, "vehicle-sim", f"sim_steer.start_x_m={end - 14.0}",
                                               "sim_steer.start_y_m=0.0", f"pilot.boundary={ring}")) as g, \
            BusProbe(g.hub, g.namespace, ["sim/pose", "steer/cmd"]) as probe:
        probe.wait("steer/cmd", timeout_s=300, where=lambda c: isinstance(c, SteerCmd) and c.reason == "boundary")
        stop = probe.wait("sim/pose", timeout_s=60, count=len(probe.received["sim/pose"]) + 20)
        poses = [q for q in probe.received["sim/pose"] if isinstance(q, SimPose)]
        front = max(q.x_m for q in poses) + 3.1  # the pilot's boundary_front_m: seed 000's rover
        assert stop.speed_mps == 0.0
        assert east - 1.5 < front < east, (front, east)
        assert "the field boundary is ahead" in g.output()
