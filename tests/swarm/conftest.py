"""Shared by the swarm tests: a network namespace with a veth pair, for the router."""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest


def netns_problem() -> str | None:
    """Why a network namespace cannot be made here, or None when it can."""
    if os.geteuid() != 0:
        return "needs root to make a network namespace (ip netns add)"
    if shutil.which("ip") is None:
        return "needs iproute2 (the `ip` command)"
    probe = f"rp-probe-{os.getpid()}"
    r = subprocess.run(["ip", "netns", "add", probe], capture_output=True, timeout=10)
    if r.returncode != 0:
        return f"cannot make a network namespace here: {r.stderr.decode().strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True, timeout=10)
    return None


def _ip(*args: str, ns: str | None = None) -> None:
    cmd = (["ip", "netns", "exec", ns, "ip"] if ns else ["ip"]) + list(args)
    subprocess.run(cmd, check=True, capture_output=True, timeout=10)


@pytest.fixture
def router_namespace():
    problem = netns_problem()
    if problem:
        pytest.skip(problem)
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




@pytest.fixture(scope="session")
def netns_missing() -> str | None:
    """The reason no network namespace can be made here, or None."""
    return netns_problem()
