"""The live node in a launched graph: a WebSocket client sees the advertised channels and the messages.

The test publishes real messages on the graph's keys (a frame through shared memory, a fix, the state,
a steering command, tracked bolls) and reads them back as Foxglove would, over the WebSocket protocol.
"""
from __future__ import annotations

import json
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from rowpilot import messages
from rowpilot.bus import BusConfig, open_session
from rowpilot.frames import FramePublisher
from rowpilot.messages.bolls import BollsMsg, TrackedBoll
from rowpilot.messages.gnss import Fix
from rowpilot.messages.state import State
from rowpilot.messages.steer import SteerCmd
from rowpilot.testing import BusProbe, free_port, launch_graph

sys.path.insert(0, str(Path(__file__).resolve().parent))
from wsclient import FoxgloveClient  # noqa: E402

LAT, LON = 31.4667123, -83.5167456


def _graph(port: int) -> str:
    return yaml.safe_dump({
        "namespace": "rover/1",
        "nodes": [{"name": "live", "run": "rowpilot.drivers.live",
                   "params": {"port": port, "max_width_px": 80, "insecure": True},
                   "inputs": {"rgb": "camera/rgb", "bolls": "bolls", "fix": "gnss/fix", "state": "state",
                              "cmd": "steer/cmd"}}],
    })


def _put(session, key: str, msg) -> None:
    session.put(key, messages.encode(msg), encoding=messages.encoding_for(type(msg)))


def test_foxglove_client_gets_channels_and_messages(tmp_path):
    port = free_port()
    with launch_graph(_graph(port), tmp_path) as g:
        g.wait_output("Foxglove WebSocket on", timeout_s=30)
        session = open_session(BusConfig(hub=g.hub))
        frames = FramePublisher(session, "rover/1/camera/rgb")
        stop = threading.Event()

        def publish():
            img = np.zeros((120, 160, 3), np.uint8)
            img[:, :80] = (0, 0, 255)
            i = 0
            while not stop.is_set():
                i += 1
                now = time.time_ns()
                boll = TrackedBoll(id=7, u_px=40.0, v_px=60.0, x_m=1.0, y_m=0.1, z_m=0.5, height_above_ground_m=0.5,
                                   height_count=1, observations=3, observed=True, last_seen_ns=now)
                _put(session, "rover/1/bolls", BollsMsg(stamp_ns=now, seq=i, bolls=[boll], homography=None, matches=0,
                                                        detections=1, frame_ok=True, reference_stamp_ns=now))
                frames.publish(img, "bgr8", now)
                _put(session, "rover/1/gnss/fix", Fix(stamp_ns=now, seq=i, quality="rtk-fixed", lat_deg=LAT,
                                                      lon_deg=LON, alt_m=110.0, lat_sigma_m=0.01, lon_sigma_m=0.01))
                _put(session, "rover/1/state", State(stamp_ns=now, seq=i, datum_lat_deg=LAT, datum_lon_deg=LON,
                                                     datum_alt_m=0.0, x_east_m=0.0, y_north_m=0.0, yaw_rad=0.0,
                                                     speed_mps=0.83, yaw_rate_radps=0.0, lat_deg=LAT, lon_deg=LON,
                                                     covariance=[0.0] * 25, xte_m=0.0123, valid=True))
                _put(session, "rover/1/steer/cmd", SteerCmd(stamp_ns=now, seq=i, steer_angle_rad=-0.05,
                                                            speed_mps=0.83, steer_on=True))
                time.sleep(0.1)

        t = threading.Thread(target=publish, daemon=True)
        client = None
        try:
            client = FoxgloveClient("127.0.0.1", port)
            wanted = ["/camera/image", "/camera/annotations", "/gnss/fix", "/state", "/steer/cmd"]
            assert client.pump(lambda c: all(c.topic(w) for w in wanted), timeout_s=10), client.channels
            assert client.server_info is not None
            assert client.topic("/camera/image")["schemaName"] == "foxglove.CompressedImage"
            assert client.topic("/camera/annotations")["schemaName"] == "foxglove.ImageAnnotations"
            assert client.topic("/gnss/fix")["schemaName"] == "foxglove.LocationFix"
            state_ch = client.topic("/state")
            assert state_ch["encoding"] == "json" and state_ch["schemaEncoding"] == "jsonschema"
            assert "xte_m" in json.loads(state_ch["schema"])["properties"]
            client.subscribe_all()
            t.start()
            assert client.pump(lambda c: all(len(c.received(w)) >= 2 for w in wanted), timeout_s=20), \
                {w: len(client.received(w)) for w in wanted}
        finally:
            stop.set()
            if client:
                client.close()
            frames.close()
            session.close()
    state = json.loads(client.received("/state")[-1][1])
    assert state["xte_m"] == pytest.approx(0.0123) and state["speed_mps"] == pytest.approx(0.83)
    cmd = json.loads(client.received("/steer/cmd")[-1][1])
    assert cmd["steer_angle_rad"] == pytest.approx(-0.05)
    image = client.received("/camera/image")[-1][1]
    assert b"\xff\xd8\xff" in image and b"jpeg" in image  # a JPEG inside the protobuf, format "jpeg"
    fix = client.received("/gnss/fix")[-1][1]
    assert struct.pack("<d", LAT) in fix and struct.pack("<d", LON) in fix
    ann = client.received("/camera/annotations")[-1][1]
    # the boll at (40, 60) px, downscaled to 80 px wide (x 0.5): a circle at (20, 30) with its id "7"
    assert struct.pack("<d", 20.0) in ann and struct.pack("<d", 30.0) in ann and b"7" in ann


def test_the_live_view_and_the_recorder_send_the_same_location_fix_at_the_ellipsoidal_height(tmp_path):
    """One Fix, published once, reaches a Foxglove client of the live view and the recorder's MCAP:
    both carry the same foxglove.LocationFix bytes, whose altitude is above the WGS 84 ellipsoid
    (alt_m above mean sea level + geoid_sep_m), as LocationFix means it (after ROS NavSatFix). Before
    issue 22 the recorder wrote alt_m, the live view alt_m + geoid_sep_m."""
    from rowpilot.recorder.reader import McapReader
    from rowpilot.recorder.images import parse_protobuf

    port, out = free_port(), tmp_path / "fix.mcap"
    graph = yaml.safe_dump({
        "namespace": "rover/1",
        "nodes": [{"name": "live", "run": "rowpilot.drivers.live", "params": {"port": port, "insecure": True},
                   "inputs": {"fix": "gnss/fix"}},  # one input: node.inputs yields bare messages (the live view crashed on them)
                  {"name": "recorder", "run": "rowpilot.recorder",
                   "params": {"output": str(out), "keys": ["rover/1/gnss/**"]}}],
    })
    alt_m, geoid_sep_m = 110.25, -29.75
    with launch_graph(graph, tmp_path) as g:
        g.wait_output("Foxglove WebSocket on", timeout_s=30)
        session = open_session(BusConfig(hub=g.hub))
        stop = threading.Event()

        def publish():
            i = 0
            while not stop.is_set():
                i += 1  # without the vertical sigma: the covariance's up term is where they also differed
                _put(session, "rover/1/gnss/fix", Fix(stamp_ns=time.time_ns(), seq=i, quality="rtk-fixed", lat_deg=LAT,
                                                      lon_deg=LON, alt_m=alt_m, geoid_sep_m=geoid_sep_m,
                                                      lat_sigma_m=0.01, lon_sigma_m=0.02))
                time.sleep(0.1)

        t = threading.Thread(target=publish, daemon=True)
        client = None
        try:
            with BusProbe(g.hub, g.namespace, ["node/recorder/health"]) as probe:  # subscribed before the first fix
                probe.wait("node/recorder/health", timeout_s=30, where=lambda h: h.state == "running")
            client = FoxgloveClient("127.0.0.1", port)
            assert client.pump(lambda c: c.topic("/gnss/fix"), timeout_s=10), client.channels
            client.subscribe_all()
            t.start()
            assert client.pump(lambda c: len(c.received("/gnss/fix")) >= 3, timeout_s=20), g.output()[-3000:]
        finally:
            stop.set()
            t.join(timeout=2)
            if client:
                client.close()
            session.close()
        time.sleep(0.5)  # the recorder's flush of the last fixes
        assert g.stop() == 0, g.output()[-3000:]
    live = [bytes(p) for _, p in client.received("/gnss/fix")]
    with McapReader(out) as rd:
        recorded = {bytes(m.data) for m in rd.messages(topics={"rover/1/gnss/fix/foxglove"})}
    assert live and all(p in recorded for p in live), (len(live), len(recorded))
    as_double = lambda u: struct.unpack("<d", struct.pack("<Q", u))[0]  # noqa: E731
    fields = parse_protobuf(memoryview(live[0]))  # foxglove LocationFix.proto: latitude 1, longitude 2, altitude 3
    assert as_double(fields[1]) == LAT and as_double(fields[3]) == alt_m + geoid_sep_m
