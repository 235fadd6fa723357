"""The live view behind a login (issue 19): a real Foxglove client (@foxglove/ws-protocol under Node.js,
tests/live/js/connect.mjs) gets nothing without the token of `rowpilot secrets`, everything with it;
over TLS too; `insecure: true` serves without one and says so.

Installs the npm packages into tests/live/js (npm ci) when node_modules is missing.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from rowpilot import credentials, messages
from rowpilot.bus import BusConfig, open_session
from rowpilot.messages.common import Health
from rowpilot.messages.state import State
from rowpilot.testing import BusProbe, free_port, launch_graph

JS = Path(__file__).resolve().parent / "js"


@pytest.fixture(scope="module")
def connect(npm_packages):
    npm_packages(JS, "@foxglove/ws-protocol")

    def run(url: str, wait_s: float = 1.5, ca: str | None = None, publish: str | None = None) -> tuple[int, dict]:
        r = subprocess.run(["node", str(JS / "connect.mjs"), url, str(wait_s), ca or "", *([publish] if publish else [])],
                           capture_output=True, text=True, timeout=60)
        return r.returncode, json.loads(r.stdout)

    return run


def _graph(port: int, **params) -> str:
    return yaml.safe_dump({"namespace": "rover/1", "nodes": [
        {"name": "live", "run": "rowpilot.drivers.live", "params": {"port": port, **params},
         "inputs": {"state": "state", "fix": "gnss/fix"}, "restart": "never"}]})


class States:
    """The fuser's State at 10 Hz on the graph's hub, for the client to receive."""

    def __init__(self, hub: str):
        self.session = open_session(BusConfig(hub=hub))
        self.stop = threading.Event()
        threading.Thread(target=self.run, daemon=True).start()

    def run(self):
        i = 0
        while not self.stop.wait(0.1):
            i += 1
            st = State(stamp_ns=time.time_ns(), seq=i, datum_lat_deg=31.4, datum_lon_deg=-83.5, datum_alt_m=0.0,
                       x_east_m=0.0, y_north_m=0.0, yaw_rad=0.0, speed_mps=0.83, yaw_rate_radps=0.0, lat_deg=31.4,
                       lon_deg=-83.5, covariance=[0.0] * 25, xte_m=0.01, valid=True)
            self.session.put("rover/1/state", messages.encode(st), encoding=messages.encoding_for(State))

    def close(self):
        self.stop.set()
        self.session.close()


def test_a_client_without_the_token_gets_nothing_and_with_it_everything(tmp_path, connect):
    credentials.write_users(tmp_path / "secrets" / "users.txt", ["launch"])
    token, kept = credentials.write_token(tmp_path / "secrets" / "live-token.txt")
    assert not kept and oct(os.stat(tmp_path / "secrets" / "live-token.txt").st_mode & 0o777) == "0o600"
    port = free_port()
    with launch_graph(_graph(port, token_file=str(tmp_path / "secrets" / "live-token.txt")), tmp_path) as g:
        g.wait_output("Foxglove WebSocket on", timeout_s=30)
        assert "login: ?token=" in g.output()
        states = States(g.hub)
        try:
            for url in (f"ws://127.0.0.1:{port}", f"ws://127.0.0.1:{port}/?token=not-{token}",
                        f"ws://127.0.0.1:{port}/?token="):
                rc, out = connect(url)
                assert rc == 2 and out["status"] == 401, out
                assert out["serverInfo"] is None and out["channels"] == [] and out["messages"] == {}, out
            rc, out = connect(f"ws://127.0.0.1:{port}/?token={token}")
            assert rc == 0 and out["serverInfo"]["name"] == "rowpilot", out
            assert {"topic": "/state", "schemaName": "State"} in out["channels"], out
            assert out["messages"].get("/state", 0) >= 3, out  # 10 Hz for 1.5 s
            with BusProbe(g.hub, "rover/1", ["node/live/health"]) as probe:
                h = probe.wait("node/live/health", timeout_s=5,
                               where=lambda h: isinstance(h, Health) and h.counters.get("refused_clients", 0) >= 3)
                assert h.counters["refused_clients"] == 3, h.counters
        finally:
            states.close()


def test_over_tls_the_token_travels_encrypted_and_a_plain_client_gets_nothing(tmp_path, connect):
    pytest.importorskip("cryptography")
    certs = credentials.make_certificates(tmp_path / "certs", {"live": ["127.0.0.1"]})
    token, _ = credentials.write_token(tmp_path / "token.txt")
    port = free_port()
    graph = _graph(port, token_file=str(tmp_path / "token.txt"), tls_cert=certs["live"]["cert"],
                   tls_key=certs["live"]["key"])
    with launch_graph(graph, tmp_path) as g:
        g.wait_output("Foxglove WebSocket on wss://", timeout_s=30)
        rc, out = connect(f"ws://127.0.0.1:{port}/?token={token}")  # not TLS: no answer at all
        assert rc == 2 and out["serverInfo"] is None, out
        rc, out = connect(f"wss://127.0.0.1:{port}/?token=wrong", ca=certs["ca"]["cert"])
        assert rc == 2 and out["status"] == 401, out
        rc, out = connect(f"wss://127.0.0.1:{port}/?token={token}", ca=certs["ca"]["cert"])
        assert rc == 0 and any(c["topic"] == "/state" for c in out["channels"]), out


def test_without_a_token_the_live_view_starts_only_when_told_it_is_insecure(tmp_path, connect):
    port = free_port()
    missing = tmp_path / "secrets" / "live-token.txt"
    with launch_graph(_graph(port, token_file=str(missing)), tmp_path / ".") as g:
        g.wait_output("live: process", timeout_s=30)  # it ended
        out = g.output()
        assert "cannot read it" in out and "rowpilot secrets graph.yaml" in out and "live.insecure=true" in out, out
    with launch_graph(_graph(port, token_file=str(missing), insecure=True), tmp_path, name="insecure.yaml") as g:
        g.wait_output("Foxglove WebSocket on", timeout_s=30)
        assert "has NO login" in g.output()
        rc, out = connect(f"ws://127.0.0.1:{port}")
        assert rc == 0 and any(c["topic"] == "/state" for c in out["channels"]), out
        assert "clientPublish" not in out["serverInfo"]["capabilities"]  # nobody may stop it from an open server


def test_a_foxglove_client_behind_the_login_stops_the_rover_it_shows(tmp_path, connect):
    token, _ = credentials.write_token(tmp_path / "token.txt")
    port = free_port()
    with launch_graph(_graph(port, token_file=str(tmp_path / "token.txt")), tmp_path) as g, \
            BusProbe(g.hub, "rover/1", ["launch/status"]) as probe:
        g.wait_output("Foxglove WebSocket on", timeout_s=30)
        rc, out = connect(f"ws://127.0.0.1:{port}/?token={token}", 1.5, None,
                          json.dumps({"command": "stop", "reason": "seen in Foxglove", "operator": "ann"}))
        assert rc == 0 and out.get("published") and "clientPublish" in out["serverInfo"]["capabilities"], out
        from rowpilot.messages.common import LaunchStatus

        st = probe.wait("launch/status", timeout_s=10, where=lambda s: isinstance(s, LaunchStatus)
                        and s.operator is not None and s.operator.mode == "stop")
        hold = st.operator.holds[0]
        assert (hold.via, hold.reason) == ("foxglove", "seen in Foxglove") and hold.operator.startswith("ann@foxglove-")
        g.wait_output("live: rover/1: STOPPED", timeout_s=10)  # the node's log of the launcher's confirmation
        rc, out = connect(f"ws://127.0.0.1:{port}/?token={token}", 1.5, None, json.dumps({"command": "resume"}))
        probe.wait("launch/status", timeout_s=10, where=lambda s: isinstance(s, LaunchStatus)
                   and s.operator is not None and s.operator.mode == "run" and s.operator.last.startswith("resume"))


def test_the_base_stations_foxglove_server_has_the_same_login(tmp_path, connect):
    import zenoh

    from rowpilot.swarm.router import router_config

    token, _ = credentials.write_token(tmp_path / "token.txt")
    port, hub = free_port(), f"tcp/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config([hub]))  # what the base station connects to

    def base(*args):
        return subprocess.Popen([sys.executable, "-m", "rowpilot", "base", "--connect", hub,
                                 "--picture", "", "--foxglove", str(port), *args],
                                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    for args, url, ok in (((), None, None),  # no token file: it does not start
                          (("--foxglove-token", str(tmp_path / "token.txt")), f"ws://127.0.0.1:{port}", False),
                          (("--foxglove-token", str(tmp_path / "token.txt")), f"ws://127.0.0.1:{port}/?token={token}", True),
                          (("--insecure",), f"ws://127.0.0.1:{port}", True)):
        p = base(*args, "--foxglove-token", str(tmp_path / "none.txt")) if not args else base(*args)
        try:
            if url is None:
                out, _ = p.communicate(timeout=30)
                assert p.returncode == 2 and "cannot read it" in out and "--insecure" in out, out
                continue
            first = p.stdout.readline()
            if args == ("--insecure",):
                assert "has NO login" in first, first
                first = p.stdout.readline()
            assert "Foxglove WebSocket on ws://127.0.0.1:" in first, first
            rc, got = connect(url, 0.7)
            assert (rc == 0) == ok and (got["serverInfo"] is not None) == ok, got
            assert ok or got["status"] == 401, got
        finally:
            p.terminate()
            p.wait(10)
    router.close()
