"""Issue 20: an input decodes by its declared type. A sample labelled or shaped as another type, or
with a field outside its type's range (rowpilot.messages), is refused and counted in health with its
reason, and never reaches main. In-process nodes on a real Zenoh hub; the real edge and bolls mains."""
import threading
import time

import pytest

from rowpilot import messages
from rowpilot.bus import open_session
from rowpilot.messages.camera import CameraInfo
from rowpilot.messages.common import Health
from rowpilot.messages.gnss import Fix
from rowpilot.messages.rows import RowsMsg
from rowpilot.messages.state import State
from rowpilot.messages.steer import SteerCmd
from rowpilot.node import Node
from rowpilot.spec import InputSpec, NodeSpec

KEYS = {"cmd": "steer/cmd", "state": "state", "fix": "gnss/fix", "info": "camera/info"}
HEALTH = Health(stamp_ns=1, node="x", state="running", pid=1, rate_hz=0.0, received=0, processed=0,
                dropped=0, errors=0)
INFO = CameraInfo(stamp_ns=1, width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
VALID = {
    "cmd": SteerCmd(stamp_ns=1, steer_angle_rad=0.01, speed_mps=0.8, steer_on=True),
    "state": State(stamp_ns=1, datum_lat_deg=52.0, datum_lon_deg=5.0, datum_alt_m=0.0, x_east_m=1.0,
                   y_north_m=2.0, yaw_rad=0.0, speed_mps=0.8, yaw_rate_radps=0.0, lat_deg=52.0, lon_deg=5.0,
                   covariance=[0.0] * 25),
    "fix": Fix(stamp_ns=1, quality="rtk-fixed", lat_deg=52.0, lon_deg=5.0),
    "info": INFO,
}


def reader(bus, keys=KEYS, name="reader") -> Node:
    return Node(NodeSpec(name=name, namespace="rover/1", bus=bus,
                         inputs={k: InputSpec(key=f"rover/1/{v}") for k, v in keys.items()}))


def put_until_seen(session, node, name, key, payload: bytes, encoding: str, timeout_s=10.0):
    """Put one sample on `key` until input `name` of `node` received or refused one (routes take a
    moment to form after a subscriber is declared)."""
    inp = node._inputs[name]
    before = inp.received + inp.dropped
    deadline = time.monotonic() + timeout_s
    pub = session.declare_publisher(f"rover/1/{key}")
    try:
        while inp.received + inp.dropped == before:
            assert time.monotonic() < deadline, f"nothing arrived on {key}"
            pub.put(payload, encoding=encoding)
            time.sleep(0.05)
    finally:
        pub.undeclare()


def drain(node, *names) -> list:
    got = []
    for item in node.inputs(*names, timeout_s=0.3):
        if item == (None, None):
            return got
        got.append(item)


def test_a_sample_labelled_health_reaches_no_input_as_a_health(hub):
    """Before: `application/json;Health` overrode the declared type; steer, fuser, pilot, edge and
    bolls got a Health in main and crashed (AttributeError)."""
    node = reader(hub)
    session = open_session(hub)
    try:
        for name, key in KEYS.items():
            put_until_seen(session, node, name, key, messages.encode(HEALTH), messages.encoding_for(Health))
            put_until_seen(session, node, name, key, messages.encode(VALID[name]), messages.encoding_for(type(VALID[name])))
        got = drain(node, *KEYS)
        assert [type(m).__name__ for _, m in got] == [type(VALID[n]).__name__ for n, _ in got]
        assert {n for n, _ in got} == set(KEYS)
        h = node.health()
        assert h.counters.get("refused_wrong_type", 0) >= 4 and h.errors >= 4
        assert "labelled Health, but this input takes" in h.last_error
        assert all(node._inputs[n].dropped >= 1 for n in KEYS)
    finally:
        session.close()
        node.close()


def test_a_sample_shaped_as_another_type_or_out_of_range_is_refused_with_its_field_named(hub):
    """Before: a Fix at latitude 1000 started the fuser, a CameraInfo of width 0 made edge and bolls
    exit, a rows line at 1e308 m locked the fuser's rows out."""
    keys = dict(KEYS, rows="rows")
    node = reader(hub, keys)
    session = open_session(hub)
    bad = [
        ("cmd", messages.encode(HEALTH), "application/json", "SteerCmd: Object missing required field"),
        ("fix", messages.encode(Fix(stamp_ns=1, quality="single", lat_deg=1000.0, lon_deg=5.0)),
         messages.encoding_for(Fix), "at `$.lat_deg`"),
        ("fix", messages.encode(Fix(stamp_ns=1, quality="single", lat_deg=52.0, lon_deg=-181.0)),
         messages.encoding_for(Fix), "at `$.lon_deg`"),
        ("info", messages.encode(CameraInfo(stamp_ns=1, width=0, height=480, fx=500.0, fy=500.0, cx=0.0, cy=0.0)),
         messages.encoding_for(CameraInfo), "at `$.width`"),
        ("rows", messages.encode(RowsMsg(stamp_ns=1, method="pattern", quality="good", confidence=0.9,
                                         centre_offset_m=1e308, centre_heading_rad=0.0)),
         messages.encoding_for(RowsMsg), "at `$.centre_offset_m`"),
        ("rows", b'{"stamp_ns": 1, "method": "pattern", "quality": "good", "confidence": 0.9, "heading_rad": 1e999}',
         messages.encoding_for(RowsMsg), "Number out of range"),  # JSON has no inf: never a non-finite float
    ]
    try:
        for name, payload, encoding, where in bad:
            put_until_seen(session, node, name, keys[name], payload, encoding)
            assert where in node.health().last_error, (name, node.health().last_error)
        put_until_seen(session, node, "state", "state", b'{"stamp_ns": 1, ', messages.encoding_for(State))
        assert drain(node, *keys) == []
        h = node.health()
        assert h.counters.get("refused_invalid", 0) >= len(bad) and h.counters.get("refused_malformed", 0) >= 1
        assert "State: Input data was truncated" in h.last_error and h.errors >= len(bad) + 1
    finally:
        session.close()
        node.close()


@pytest.mark.parametrize("module,inputs", [
    ("rowpilot.nodes.edge.node", {"depth": "camera/depth", "info": "camera/info"}),
    ("rowpilot.nodes.bolls.node", {"rgb": "camera/rgb", "depth": "camera/depth", "info": "camera/info"}),
])
def test_a_camera_info_of_width_0_never_reaches_edge_or_bolls(hub, module, inputs):
    """The real mains: a width-0 calibration is refused; main keeps waiting for a calibration (before,
    it went on with it, and the first depth frame ended the process)."""
    import importlib

    main = importlib.import_module(module).main
    node = reader(hub, inputs, name=module.split(".")[2])
    session = open_session(hub)
    done = threading.Event()
    thread = threading.Thread(target=lambda: (node.run(main), done.set()), daemon=True)
    thread.start()
    try:
        zero = CameraInfo(stamp_ns=1, width=0, height=0, fx=500.0, fy=500.0, cx=0.0, cy=0.0)
        put_until_seen(session, node, "info", "camera/info", messages.encode(zero), messages.encoding_for(CameraInfo))
        time.sleep(0.2)
        h = node.health()
        assert thread.is_alive() and h.waiting_for == ["info"], h
        assert h.counters.get("refused_invalid") == node._inputs["info"].dropped >= 1
    finally:
        node.request_stop()
        thread.join(5)
        session.close()
        node.close()
    assert done.is_set()
