"""The swarm: a real Zenoh router with its generated ACL, the base station, and the whole scenario."""
from __future__ import annotations

import json
import time

import msgspec
import numpy as np
import pytest
import zenoh

from rowpilot import credentials
from rowpilot.evals.swarm import run_swarm
from rowpilot.messages.state import State
from rowpilot.swarm.base import BaseStation, Rover, client_config, draw
from rowpilot.swarm.router import router_config
from rowpilot.testing import Inbox, free_port


def _state(lat: float, lon: float, xte: float = 0.01) -> bytes:
    return msgspec.json.encode(State(stamp_ns=1, seq=1, datum_lat_deg=lat, datum_lon_deg=lon, datum_alt_m=0.0,
                                     x_east_m=0.0, y_north_m=0.0, yaw_rad=0.0, speed_mps=0.8, yaw_rate_radps=0.0,
                                     lat_deg=lat, lon_deg=lon, covariance=[0.0] * 25, guidance="ab", xte_m=xte,
                                     gnss_quality="rtk-fixed", valid=True))


@pytest.fixture
def router(tmp_path):
    users = credentials.write_users(tmp_path / "users.txt", ["router", "base", "rover-1", "rover-2"])
    ep = f"tcp/127.0.0.1:{free_port()}"
    r = zenoh.open(router_config([ep], str(tmp_path / "users.txt"), "router", ["1", "2"], ["base"]))
    sessions = []

    def client(user):
        s = zenoh.open(client_config([ep], str(tmp_path / "users.txt"), user, timeout_ms=5000))
        sessions.append(s)
        return s

    yield ep, users, client
    for s in sessions:
        s.close()
    r.close()


def test_router_keeps_each_rover_in_its_namespace(router):
    ep, users, client = router
    base, r1, r2 = client("base"), client("rover-1"), client("rover-2")
    at_base, at_r1 = Inbox(), Inbox()
    base.declare_subscriber("rover/1/**", at_base)
    base.declare_subscriber("rover/1/steer/cmd", at_base)
    r1.declare_subscriber("rover/2/**", at_r1)  # a rover may not listen to another through the router
    time.sleep(0.5)
    r2.put("rover/1/state", b"rover 2 pretending")  # another rover's namespace: refused
    r2.put("rover/2/state", b"its own")  # fine, but nobody of rover 1 may see it
    r1.put("rover/1/steer/cmd", b"never crosses the router")
    r1.put("rover/1/state", b"real")
    assert at_base.wait(1)
    time.sleep(0.5)
    assert at_base.got == [("rover/1/state", b"real")]
    assert at_r1.got == []
    with pytest.raises(zenoh.ZError):  # and a stranger gets no session at all
        zenoh.open(client_config([ep], None, timeout_ms=1500))


def test_base_station_discovers_rovers_by_liveliness_and_keeps_tracks(router):
    ep, users, client = router
    base_s, r1 = client("base"), client("rover-1")
    base = BaseStation(base_s)
    token = r1.liveliness().declare_token("rover/1/alive")
    deadline = time.monotonic() + 5
    while "rover/1" not in base.snapshot() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert base.snapshot()["rover/1"].alive
    time.sleep(0.3)  # its state subscription reaches the rover
    for i in range(5):
        r1.put("rover/1/state", _state(31.4667, -83.5167 + i * 1e-5, xte=0.02))
    deadline = time.monotonic() + 5
    while base.snapshot()["rover/1"].states < 5 and time.monotonic() < deadline:
        time.sleep(0.05)
    r = base.snapshot()["rover/1"]
    assert r.states == 5 and len(r.track) == 5
    assert any("rover/1: valid fix=rtk-fixed speed=0.80 m/s xte=+2.0 cm" in line for line in base.lines())
    token.undeclare()
    deadline = time.monotonic() + 5
    while base.snapshot()["rover/1"].alive and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not base.snapshot()["rover/1"].alive
    base.close()


def test_picture_draws_each_track_where_it_is(tmp_path):
    # two tracks 2 m apart north-south, 10 m long east-west
    k_lat = 1 / 111_320.0
    a = Rover("rover/1", track=[(31.0, -83.0 + i * 1e-5) for i in range(11)])
    b = Rover("rover/2", track=[(31.0 + 2 * k_lat, -83.0 + i * 1e-5) for i in range(11)])
    img = draw({"rover/1": a, "rover/2": b}, tmp_path / "b.png", size_px=400)
    assert (tmp_path / "b.png").stat().st_size > 1000
    col1 = np.all(img == (66, 135, 245), axis=2)
    col2 = np.all(img == (40, 180, 60), axis=2)
    y1, y2 = np.nonzero(col1)[0].mean(), np.nonzero(col2)[0].mean()
    # 2 m apart on a picture whose span is max(5 m, 1.15 x 9.5 m): rover 2 (north) is higher up
    span = max(5.0, 1.15 * 10 * 1e-5 * 111_320.0 * np.cos(np.radians(31.0)))
    assert y1 - y2 == pytest.approx(2.0 * (400 - 80) / span, abs=4)


def test_swarm_scenario_end_to_end_with_router_outage(tmp_path, netns_missing):
    """Two rovers, each its own launched graph, through a TLS router that is killed for 3 s (loopback)."""
    if netns_missing is None:
        pytest.skip("runs across network namespaces instead: test_netns.py (the same scenario, 2 CPU cores)")
    res = run_swarm(tmp_path, n=2, secure=True, outage_s=3.0, row_m=4.0, kill_at_m=1.0, say=lambda *_: None)
    assert res.rovers == 2
    for p in res.per_rover:
        assert p["finished"], p
        assert p["outage_samples"] > 50, p  # it kept driving (and we kept seeing it) while the router was down
        assert p["rejoined"], p
        assert p["new_base_sees"], p  # the base station went away and came back
        assert p["leaks"] == 0, p
    assert res.worst_xte_rms_cm < 5.0
    assert res.router_outage_xte_max_cm < 10.0
    assert "rover/1 joined" in (tmp_path / "router.log").read_text()


def test_base_station_serves_every_rover_to_foxglove(router):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "live"))
    from wsclient import FoxgloveClient

    from rowpilot.swarm.base import foxglove_view

    ep, users, client = router
    port = free_port()
    base = BaseStation(client("base"), on_state=foxglove_view(port))
    r1 = client("rover-1")
    token = r1.liveliness().declare_token("rover/1/alive")
    fox = FoxgloveClient("127.0.0.1", port)
    try:
        deadline = time.monotonic() + 5
        both = lambda c: c.topic("/rover/1/fix") is not None and c.topic("/rover/1/state") is not None  # noqa: E731
        while not both(fox) and time.monotonic() < deadline:
            r1.put("rover/1/state", _state(31.4667, -83.5167))
            fox.pump(both, timeout_s=0.2)
        assert fox.topic("/rover/1/fix")["schemaName"] == "foxglove.LocationFix"
        assert fox.topic("/rover/1/state") is not None
        fox.subscribe_all()
        ok = False
        for _ in range(20):
            r1.put("rover/1/state", _state(31.4667, -83.5167))
            if fox.pump(lambda c: len(c.received("/rover/1/state")) > 0, timeout_s=0.2):
                ok = True
                break
        assert ok
        assert json.loads(fox.received("/rover/1/state")[-1][1])["gnss_quality"] == "rtk-fixed"
    finally:
        fox.close()
        token.undeclare()
        base.close()


def test_tls_router_refuses_a_client_that_does_not_trust_its_certificate(tmp_path):
    certs = credentials.make_certificates(tmp_path / "farm", {"router": ["127.0.0.1"], "base": ["base"]})
    other = credentials.make_certificates(tmp_path / "other", {"router": ["127.0.0.1"]})  # another CA
    credentials.write_users(tmp_path / "users.txt", ["router", "base"])
    ep = f"tls/127.0.0.1:{free_port()}"
    tls = {"ca": certs["ca"]["cert"], "cert": certs["router"]["cert"], "key": certs["router"]["key"]}
    r = zenoh.open(router_config([ep], str(tmp_path / "users.txt"), "router", [], ["base"], tls=tls))
    try:
        with pytest.raises(zenoh.ZError):  # right password, but it cannot verify the router: no link
            zenoh.open(client_config([ep], str(tmp_path / "users.txt"), "base", {"ca": other["ca"]["cert"]},
                                     timeout_ms=700))
        with pytest.raises(zenoh.ZError):  # plain tcp to a TLS port: no link
            zenoh.open(client_config([ep.replace("tls/", "tcp/")], str(tmp_path / "users.txt"), "base", timeout_ms=700))
        ok = zenoh.open(client_config([ep], str(tmp_path / "users.txt"), "base", {"ca": certs["ca"]["cert"]},
                                      timeout_ms=3000))
        ok.close()
    finally:
        r.close()


def test_only_the_base_station_may_stop_a_rover_through_the_router(router):
    ep, users, client = router
    base, r1, r2 = client("base"), client("rover-1"), client("rover-2")
    at_r1 = Inbox()
    r1.declare_subscriber("rover/1/operator/cmd", at_r1)
    r1.declare_queryable("rover/1/operator/state", lambda q: q.reply("rover/1/operator/state", b"held"))
    time.sleep(0.5)
    r2.put("rover/1/operator/cmd", b"rover 2 stopping rover 1")  # refused
    base.put("rover/1/operator/cmd", b"stop")
    assert at_r1.wait(1)
    answers = [r.ok.payload.to_bytes() for r in base.get("rover/1/operator/state", timeout=3) if r.ok is not None]
    assert answers == [b"held"]  # the rover's launcher answers the base
    assert [r for r in r2.get("rover/1/operator/state", timeout=1) if r.ok is not None] == []
    time.sleep(0.3)
    assert at_r1.got == [("rover/1/operator/cmd", b"stop")]
