"""Where the job must stop (issue 16): the field boundary (WGS84 polygon, params or GeoJSON) and the
row end when no turn was planned (a camera whose view does not reach the headland)."""
import json
import math

import numpy as np
import pytest

from rowpilot.errors import ConfigError
from rowpilot.nodes.pilot import boundary, pilot
from rowpilot.nodes.pilot.params import PilotParams
from rowpilot.sim import vehicle
from rowpilot.geodesy import enu_to_geodetic, geodetic_to_enu

LAT0, LON0 = 31.4667, -83.5167  # the default graph's field datum


def _latlon(e, n):
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, LAT0, LON0, 0.0)
    return float(lat), float(lon)


def _rect(e0, n0, e1, n1):
    return [list(_latlon(e, n)) for e, n in ((e0, n0), (e1, n0), (e1, n1), (e0, n1))]


def _view(e, n, yaw=0.0, xte=0.0, stamp_ns=0):
    lat, lon = _latlon(e, n)
    return pilot.StateView(stamp_ns, e, n, yaw, 0.83, True, xte, 0.0, 0.02, 0.0, lat, lon)


def test_the_boundary_from_params_and_from_geojson_is_the_same_polygon_in_metres(tmp_path):
    ring = _rect(0.0, -5.0, 50.0, 5.0)
    a = boundary.load(ring)
    path = tmp_path / "field.geojson"
    coords = [[lon, lat] for lat, lon in ring] + [[ring[0][1], ring[0][0]]]  # closed, [lon, lat]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [coords]}}]}))
    b = boundary.load((), str(path))
    assert np.allclose(a.xy, b.xy) and len(b.xy) == 4
    # metres against the simulator's own tangent plane (rowpilot.geodesy.geodetic_to_enu) (the datum is vertex 0 here)
    e, n, _ = geodetic_to_enu(ring[2][0], ring[2][1], 0.0, ring[0][0], ring[0][1], 0.0)
    assert a.xy[2] == pytest.approx([float(e), float(n)], abs=1e-3)
    assert boundary.load((), "") is None


@pytest.mark.parametrize("points, path, words", [
    ([[31.0, -83.0], [31.0, -83.1]], "", "at least 3"),
    ([[310.0, -83.0], [31.0, -83.1], [31.1, -83.1]], "", "WGS84"),
    ((), "/nonexistent/field.geojson", "cannot read"),
])
def test_a_bad_boundary_names_the_parameter(points, path, words):
    with pytest.raises(ConfigError) as e:
        boundary.load(points, path)
    assert words in str(e.value) and ("boundary_file" if path else "boundary") in str(e.value)


def test_a_geojson_without_a_polygon_is_refused(tmp_path):
    path = tmp_path / "points.geojson"
    path.write_text(json.dumps({"type": "Point", "coordinates": [LON0, LAT0]}))
    with pytest.raises(ConfigError, match="boundary_file.*Polygon"):
        boundary.load((), str(path))


def test_the_pilot_stops_before_the_footprint_leaves_the_boundary():
    p = PilotParams()
    fence = boundary.load(_rect(-10.0, -5.0, 50.0, 5.0))
    _, cmd = pilot.step(pilot.Turn(), _view(20.0, 0.0), 0, p, fence=fence)
    assert cmd.reason == "ok" and cmd.speed_mps > 0
    # the front (3.1 m ahead) plus the margin (0.5 m) reaches the east edge at 50 m from e = 46.4
    _, cmd = pilot.step(pilot.Turn(), _view(46.3, 0.0), 0, p, fence=fence)
    assert cmd.reason == "ok"
    _, cmd = pilot.step(pilot.Turn(), _view(46.5, 0.0), 0, p, fence=fence)
    assert (cmd.reason, cmd.speed_mps, cmd.steer_on) == ("boundary", 0.0, False)
    # sideways: a corner 1 m out to the north edge at 5 m
    _, cmd = pilot.step(pilot.Turn(), _view(20.0, 4.1), 0, p, fence=fence)
    assert cmd.reason == "boundary"
    # no WGS84 position in the state: stopped, not guessed
    no_pos = pilot.StateView(0, 20.0, 0.0, 0.0, 0.83, True, 0.0, 0.0, 0.02)
    assert pilot.step(pilot.Turn(), no_pos, 0, p, fence=fence)[1].reason == "boundary"


def test_a_rover_driven_at_the_boundary_by_the_pilot_stops_inside_it():
    """Closed loop on rowpilot.sim's vehicle (0.1 s actuator delay): line along +x, boundary across
    it at x = 30 m; the rover's front never passes it."""
    p = PilotParams()
    fence = boundary.load(_rect(-10.0, -5.0, 30.0, 5.0))
    vp = vehicle.VehicleParams()
    st, turn, dt = vehicle.VehicleState(x_m=0.0, y_m=0.1), pilot.Turn(), 0.1
    front_max, reasons = -1e9, []
    for k in range(600):
        view = pilot.StateView(int(k * dt * 1e9), st.x_m, st.y_m, st.yaw_rad, st.speed_mps, True, st.y_m,
                               st.yaw_rad, 0.02, 0.0, *_latlon(st.x_m, st.y_m))
        turn, cmd = pilot.step(turn, view, view.stamp_ns, p, fence=fence)
        reasons.append(cmd.reason)
        st = vehicle.step(st, cmd.steer_angle_rad if cmd.steer_on else st.target_rad, cmd.speed_mps, dt, vp)
        front_max = max(front_max, st.x_m + p.boundary_front_m)
    assert reasons[-1] == "boundary" and st.speed_mps == 0.0
    assert 29.0 < front_max < 30.0  # stopped within a metre before the boundary, never across it


def test_the_row_end_stops_the_pilot_only_outside_a_turn():
    p = PilotParams()
    view = _view(10.0, 0.0)
    assert pilot.step(pilot.Turn(), view, 0, p, rows_lost_m=0.3)[1].reason == "ok"
    _, cmd = pilot.step(pilot.Turn(), view, 0, p, rows_lost_m=0.6)
    assert (cmd.reason, cmd.speed_mps) == ("row-end", 0.0)
    assert pilot.step(pilot.Turn(), view, 0, p, rows_lost_m=None)[1].reason == "ok"  # no rows input
    # a planned turn is pending: the rows are lost in the headland on the way to it
    xy = np.stack([np.linspace(10, 20, 101), np.r_[np.zeros(50), np.linspace(0, 2, 51)]], axis=1)
    turn = pilot.offer(pilot.Turn(), pilot.Path(xy, 0), view, p)
    assert turn.phase == "pending"
    assert pilot.step(turn, view, 0, p, rows_lost_m=3.0)[1].reason != "row-end"


def test_the_row_end_of_the_last_pass_is_the_end_of_the_job():
    """passes 1 (a harvest strip, a one-pass job): the row end is done, not a stop for help."""
    p = PilotParams(passes=1)
    turn, cmd = pilot.step(pilot.Turn(), _view(10.0, 0.0), 0, p, rows_lost_m=0.6)
    assert (cmd.reason, turn.done) == ("done", True)
    assert pilot.step(pilot.Turn(turns=0), _view(10.0, 0.0), 0, PilotParams(passes=2), rows_lost_m=0.6)[1].reason == "row-end"


def test_the_crop_is_known_to_reach_where_an_edge_line_saw_its_end():
    """Distance past the crop's reach along the heading: 0 while ahead (the harvest edge node's lines
    stop ~6 m before the crop's end; its crop_end_x_m says how far the crop goes on)."""
    here = _view(130.0, 0.0)
    reach = pilot.crop_reach_xy(here, 10.0)
    assert reach == pytest.approx((140.0, 0.0))
    assert pilot.rows_lost_m(reach, _view(138.0, 0.1)) == 0.0
    assert pilot.rows_lost_m(reach, _view(142.5, 0.1)) == pytest.approx(2.5)
    assert pilot.rows_lost_m(pilot.crop_reach_xy(here), _view(130.6, 0.0)) == pytest.approx(0.6)
