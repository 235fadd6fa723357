"""A base station stops a secure rover through a TLS router: the router lets its base users (and only
them) put `rover/<k>/operator/cmd`, the rover's hub takes it over its TLS uplink, the launcher confirms."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
import yaml
import zenoh

from rowpilot import operator as op
from rowpilot import credentials
from rowpilot.swarm.base import BaseStation, client_config
from rowpilot.swarm.router import router_config
from rowpilot.testing import free_port


def test_a_base_station_stops_a_secure_rover_through_a_tls_router(tmp_path):
    pytest.importorskip("cryptography")
    users_file = tmp_path / "secrets" / "users.txt"
    users = credentials.write_users(users_file, ["launch", "tools", "base", "router", "source", "operator", "rover-1"])
    certs = credentials.make_certificates(tmp_path / "secrets", {"router": ["127.0.0.1"], "rover": ["rover"],
                                                               "base": ["base"]})
    router_ep = f"tls/127.0.0.1:{free_port()}"
    router = zenoh.open(router_config([router_ep], str(users_file), "router", ["1"], ["base"],
                                      {"cert": certs["router"]["cert"], "key": certs["router"]["key"],
                                       "ca": certs["ca"]["cert"]}))
    graph = {"namespace": "rover/1", "bus": {
        "hub": f"tcp/127.0.0.1:{free_port()}", "connect": [router_ep],
        "secure": {"users": str(users_file), "uplink_user": "rover-1",
                   "tls": {"ca": certs["ca"]["cert"], "cert": certs["rover"]["cert"], "key": certs["rover"]["key"]}}},
        "nodes": [{"name": "source", "run": "rowpilot.drivers.demo.source", "outputs": ["count"]}]}
    (tmp_path / "rover.yaml").write_text(yaml.safe_dump(graph))
    log = open(tmp_path / "rover.log", "wb")
    rover = subprocess.Popen([sys.executable, "-m", "rowpilot", "launch", str(tmp_path / "rover.yaml")], stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    tls = {"ca": certs["ca"]["cert"], "cert": certs["base"]["cert"], "key": certs["base"]["key"]}
    sessions = []
    try:
        base_s = zenoh.open(client_config([router_ep], str(users_file), "base", tls, timeout_ms=10000))
        sessions.append(base_s)
        base = BaseStation(base_s)
        deadline = time.monotonic() + 30
        while "rover/1" not in base.snapshot() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert "rover/1" in base.snapshot(), (tmp_path / "rover.log").read_text()[-2000:]
        # a rover's own router user may not stop it (nor any rover) through the router
        other = zenoh.open(client_config([router_ep], str(users_file), "rover-1", tls, timeout_ms=10000))
        sessions.append(other)
        sent = op.send(other, "rover/1", "stop", "eve@rover", "not an operator", via="test", timeout_s=1.5)
        assert not sent.confirmed
        (sent,) = base.command("stop", "rover/1", "ann@base", "fence down", timeout_s=10)
        assert sent.confirmed and sent.state.holder == "launch" and sent.state.mode == "stop", op.report(sent)
        (sent,) = base.command("resume", None, "ann@base", "clear", timeout_s=10)
        assert sent.confirmed and sent.state.mode == "run", op.report(sent)
        base.close()
    finally:
        for s in sessions:
            s.close()
        rover.terminate()
        rover.wait(15)
        log.close()
        router.close()
