"""The planned turn on the map: the headland node gives its path in WGS84 too (through the fuser's
pose and datum), and the recorder's `headland/path` channel draws it as a foxglove.GeoJSON line."""
from __future__ import annotations

import json
import math

import foxglove.messages as fg
import numpy as np

from rowpilot.geodesy import Datum
from rowpilot.messages.foxglove import VIEWS, headland_path_geojson
from rowpilot.messages.headland import HeadlandMsg
from rowpilot.messages.state import State
from rowpilot.nodes.headland.node import with_wgs84_path
from rowpilot.recorder.images import parse_protobuf

DATUM = Datum(31.4667, -83.5167, 110.0)


def state_at(x, y, yaw):
    lat, lon, _ = DATUM.to_geodetic(x, y, 0.0)
    return State(stamp_ns=1, datum_lat_deg=DATUM.lat_deg, datum_lon_deg=DATUM.lon_deg, datum_alt_m=DATUM.alt_m,
                 x_east_m=x, y_north_m=y, yaw_rad=yaw, speed_mps=0.8, yaw_rate_radps=0.0,
                 lat_deg=float(lat), lon_deg=float(lon), covariance=[0.0] * 25)


def test_the_path_in_wgs84_lies_where_the_vehicle_frame_path_does_in_the_field():
    """Vehicle at (10, 5) m heading north: the path 3 m ahead and 1 m left in the vehicle frame is
    (9, 8) m east/north; back through the datum each point is within a millimetre."""
    msg = HeadlandMsg(stamp_ns=1, detected=True, path_x_m=[0.0, 3.0], path_y_m=[0.0, 1.0])
    out = with_wgs84_path(msg, state_at(10.0, 5.0, math.pi / 2))
    e, n, _ = DATUM.to_enu(np.array(out.path_lat_deg), np.array(out.path_lon_deg), np.zeros(2))
    assert np.allclose(np.column_stack([e, n]), [[10.0, 5.0], [9.0, 8.0]], atol=1e-3)
    assert with_wgs84_path(msg, None).path_lat_deg == []   # no state: no WGS84 path


def test_the_recorders_path_channel_is_a_geojson_line_of_lon_lat_pairs():
    msg = with_wgs84_path(HeadlandMsg(stamp_ns=1, detected=True, path_x_m=[0.0, 1.0, 2.0], path_y_m=[0.0, 0.0, 0.5]),
                          state_at(0.0, 0.0, 0.0))
    assert ("/path", (fg.GeoJson.get_schema().name, "protobuf", bytes(fg.GeoJson.get_schema().data)),
            headland_path_geojson) in VIEWS["HeadlandMsg"]
    geo = json.loads(bytes(parse_protobuf(memoryview(headland_path_geojson(msg)))[1]))  # field 1: geojson
    assert geo["geometry"]["type"] == "LineString"
    lon, lat = np.array(geo["geometry"]["coordinates"]).T
    assert np.allclose(lat, msg.path_lat_deg, atol=1e-9) and np.allclose(lon, msg.path_lon_deg, atol=1e-9)
    assert headland_path_geojson(HeadlandMsg(stamp_ns=1, detected=False)) is None   # nothing planned, nothing drawn


def test_a_path_off_the_globe_is_refused_as_it_decodes():
    import msgspec
    import pytest

    with pytest.raises(msgspec.ValidationError, match="path_lat_deg"):
        msgspec.json.decode(b'{"stamp_ns":1,"detected":true,"path_lat_deg":[95.0,1.0],"path_lon_deg":[0,0]}',
                            type=HeadlandMsg)
