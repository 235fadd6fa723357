"""The router on another host address: a network namespace and a veth pair made by the test.

The router runs inside the namespace (`ip netns exec`), listening on TLS at 10.<a>.<b>.2; the rovers
and the base station stay on the host side (10.<a>.<b>.1) and reach it over the veth link only.
Needs root and iproute2; skips with the reason otherwise.
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess

import pytest

from rowpilot.swarm.evaluate import run_swarm
from rowpilot.testing import free_port


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = (["ip", "netns", "exec", ns, "ip"] if ns else ["ip"]) + list(args)
    subprocess.run(cmd, check=True, capture_output=True, timeout=10)


@pytest.fixture
def router_namespace():
    if os.geteuid() != 0:
        pytest.skip("needs root to make a network namespace (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2 (the `ip` command)")
    pid = os.getpid() % 250 + 1
    ns, host_if, ns_if = f"rp-router-{pid}", f"rph{pid}", f"rpn{pid}"
    host_ip, router_ip = f"10.213.{pid}.1", f"10.213.{pid}.2"
    try:
        subprocess.run(["ip", "netns", "add", ns], check=True, capture_output=True, timeout=10)
    except subprocess.CalledProcessError as e:
        pytest.skip(f"cannot make a network namespace here: {e.stderr.decode().strip()}")
    try:
        _ip("link", "add", host_if, "type", "veth", "peer", "name", ns_if)
        _ip("link", "set", ns_if, "netns", ns)
        _ip("addr", "add", f"{host_ip}/24", "dev", host_if)
        _ip("link", "set", host_if, "up")
        _ip("addr", "add", f"{router_ip}/24", "dev", ns_if, ns=ns)
        _ip("link", "set", ns_if, "up", ns=ns)
        _ip("link", "set", "lo", "up", ns=ns)
        yield ns, host_ip, router_ip
    finally:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)
        subprocess.run(["ip", "link", "del", host_if], capture_output=True, timeout=10)


def test_router_in_another_namespace_links_the_rover(router_namespace, tmp_path):
    ns, host_ip, router_ip = router_namespace
    # the router's address is not on the host: nothing listens there before the router starts
    with socket.socket() as s:
        with pytest.raises(OSError):
            s.bind((router_ip, 0))
    res = run_swarm(tmp_path, n=1, secure=True, outage_s=2.0, row_m=4.0, kill_at_m=1.0,
                    router_host=router_ip, router_prefix=["ip", "netns", "exec", ns], router_port=free_port(),
                    say=lambda *_: None)
    log = (tmp_path / "router.log").read_text()
    assert f"listening on tls/{router_ip}:" in log
    assert "rover/1 joined" in log
    for p in res.per_rover:
        assert p["finished"], p
        assert p["base_states"] > 0, p  # the base station got their state across the veth link
        assert p["rejoined"], p
