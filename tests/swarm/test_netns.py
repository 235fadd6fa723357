"""The router on another host address: a network namespace and a veth pair made by the test.

The router runs inside the namespace (`ip netns exec`), listening on TLS at 10.<a>.<b>.2; the rovers
and the base station stay on the host side (10.<a>.<b>.1) and reach it over the veth link only.
Needs root and iproute2; skips with the reason otherwise.
"""
from __future__ import annotations

import socket

import pytest

from rowpilot.evals.swarm import run_swarm
from rowpilot.testing import free_port


def test_swarm_with_the_router_in_another_namespace(router_namespace, tmp_path):
    """The end-to-end scenario (2 rovers, router killed for 3 s, base station restarted) across the veth."""
    ns, host_ip, router_ip = router_namespace
    # the router's address is not on the host: nothing listens there before the router starts
    with socket.socket() as s:
        with pytest.raises(OSError):
            s.bind((router_ip, 0))
    res = run_swarm(tmp_path, n=2, secure=True, outage_s=3.0, row_m=4.0, kill_at_m=1.0,
                    router_host=router_ip, router_prefix=["ip", "netns", "exec", ns], router_port=free_port(),
                    say=lambda *_: None)
    log = (tmp_path / "router.log").read_text()
    assert f"listening on tls/{router_ip}:" in log
    assert "rover/1 joined" in log and "rover/2 joined" in log
    for p in res.per_rover:
        assert p["finished"], p
        assert p["base_states"] > 0, p  # the base station got their state across the veth link
        assert p["outage_samples"] > 50, p  # it kept driving while the router was down
        assert p["rejoined"], p
        assert p["new_base_sees"], p
        assert p["leaks"] == 0, p
    assert res.worst_xte_rms_cm < 5.0 and res.router_outage_xte_max_cm < 10.0
