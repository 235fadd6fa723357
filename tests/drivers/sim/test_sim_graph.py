"""The three sim drivers in a real graph with the real gnss and steer drivers over ptys.

sim_steer owns the vehicle and the driven clock; the real `steer` driver writes AgOpenGPS frames into
sim_steer's pty, the real `gnss` driver reads sim_gnss's NMEA from another pty; sim_camera renders
frames into shared memory. We command a left turn on steer/cmd and watch the simulated rover obey.
"""
import math

import pytest

from rowpilot.messages.steer import SteerCmd
from rowpilot.geodesy import geodetic_to_enu
from rowpilot.sim.world import field_from
from rowpilot.testing import BusProbe, launch_graph


@pytest.mark.slow
def test_sim_drivers_close_the_loop_through_the_real_serial_drivers(tmp_path, graphs):
    tmp = tmp_path
    yaml_text = graphs.yaml("simtest/1", graphs.sim_steer(f"{tmp}/steer", rate=1.0), graphs.sim_gnss(f"{tmp}/gnss", 10),
                            {**graphs.sim_camera(320, 240, 2), "hang_timeout_s": 15},
                            graphs.gnss(port=f"{tmp}/gnss", baud=115200), graphs.steer(f"{tmp}/steer", baud=38400),
                            clock="driven", bus={"multicast_scouting": False, "shared_memory": True})
    with launch_graph(yaml_text, tmp_path) as g:
        with BusProbe(g.hub, g.namespace, ["gnss/fix", "sim/pose", "sim/truth", "camera/info", "steer/status"]) as probe:
            fix = probe.wait("gnss/fix", timeout_s=60, where=lambda m: getattr(m, "quality", None) == "rtk-fixed")
            pose = probe.wait("sim/pose", timeout_s=10)
            f = field_from("beet", 2, "default")
            e, n, _ = geodetic_to_enu(fix.lat_deg, fix.lon_deg, 0.0, f.params.lat0_deg, f.params.lon0_deg, f.params.alt0_m)
            # RTK fixed: within a few cm of the antenna (above the rear axle), the vehicle stands still
            assert math.hypot(e - pose.x_m, n - pose.y_m) < 0.08
            info = probe.wait("camera/info", timeout_s=60)
            truth = probe.wait("sim/truth", timeout_s=10)
            assert info.width == 320 and truth.field_kind == "beet" and truth.row_spacing_m == pytest.approx(f.row_spacing_m)
            # steer left at 1 m/s: the real steer driver sends PGN 254, the rover turns left
            pub = probe.publisher("steer/cmd")
            import rowpilot.messages as m
            from rowpilot.sim.vehicle import turning_radius_m
            settled_at = None
            moved = None
            for i in range(80):
                now = probe.received["sim/pose"][-1].stamp_ns
                cmd = SteerCmd(stamp_ns=now, seq=i + 1, steer_angle_rad=math.radians(10), speed_mps=1.0, steer_on=True)
                pub.put(m.encode(cmd), encoding=m.encoding_for(SteerCmd))
                try:
                    p = probe.wait("sim/pose", timeout_s=0.15, where=lambda p: p.stamp_ns > now)
                except TimeoutError:
                    continue
                if abs(p.steer_rad - math.radians(10)) < 1e-6 and p.speed_mps > 0.9:
                    settled_at = settled_at or p.stamp_ns
                    if p.stamp_ns > settled_at + 100_000_000:
                        moved = p
                        break
            assert moved is not None, f"the rover never turned: last pose {probe.received['sim/pose'][-1]}\n{g.output()[-3000:]}"
            # settled articulation: the rear axle turns left on the closed-form circle
            assert moved.yaw_rate_rad_s == pytest.approx(1.0 / turning_radius_m(math.radians(10)), rel=1e-3)
            status = probe.wait("steer/status", timeout_s=10)
            assert status is not None
