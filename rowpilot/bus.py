"""The Zenoh session of a process, configured from the graph's `bus:` section.

Every process of a graph (the launcher, each node, the CLI tools) opens one peer-mode session.
The launcher listens on the graph's hub endpoint (default tcp/127.0.0.1:7447); every other process
connects to it and listens on a free loopback port of its own, and gossip scouting tells the peers
about each other so that data flows node to node, not through the hub. Multicast scouting is off
unless the graph turns it on: it fails silently in containers and on a rover without Wi-Fi.
"""
from __future__ import annotations

import json
import socket
from dataclasses import dataclass, field

import zenoh

from rowpilot.credentials import session_entries

DEFAULT_HUB = "tcp/127.0.0.1:7447"


@dataclass(frozen=True)
class BusConfig:
    """The graph's `bus:` section."""

    mode: str = "peer"  # "peer" | "client" (a node on a machine that reaches the graph through a router)
    hub: str = DEFAULT_HUB  # the launcher listens here; everyone else connects here
    connect: tuple[str, ...] = ()  # extra endpoints (a router, another machine)
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)  # where a non-hub process listens
    multicast_scouting: bool = False
    shared_memory: bool = True
    zenoh: dict = field(default_factory=dict)  # raw zenoh config entries, "path/to/key": value
    secure: dict = field(default_factory=dict)  # credentials, TLS, access control: see rowpilot.acl
    # A node refuses (and counts, `refused_oversized`) a message bigger than this instead of putting
    # it: Zenoh drops a big put without a word where the publisher does not block (a 50 MB put
    # vanished, issue 20), and blocks a publisher that does for as long as it takes. 1 MiB is 20x
    # the largest message of a default-graph session (a BollsMsg, 46 kB); frames go through
    # rowpilot.frames, not this. A node also refuses (and counts) a bigger one it receives, before
    # copying or decoding it: what Zenoh delivers of another program's big put.
    max_message_bytes: int = 1 << 20

    @property
    def frames_domain(self) -> str:
        """What keeps two graphs on one host apart in shared memory (iceoryx2 services are host-wide,
        named by key, and two graphs may share a namespace): the hub's port, which no two running
        graphs on a host can share. Every process of one graph derives the same."""
        port = self.hub.rpartition(":")[2]
        return f"hub{port}" if port.isdigit() else "".join(c if c.isalnum() else "_" for c in self.hub)

    def to_json(self) -> dict:
        return {"mode": self.mode, "hub": self.hub, "connect": list(self.connect), "listen": list(self.listen),
                "multicast_scouting": self.multicast_scouting, "shared_memory": self.shared_memory,
                "zenoh": dict(self.zenoh), "secure": dict(self.secure), "max_message_bytes": self.max_message_bytes}

    @classmethod
    def from_json(cls, d: dict) -> "BusConfig":
        d = dict(d)
        for k in ("connect", "listen"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


def zenoh_config(bus: BusConfig, *, hub: bool = False, user: str | None = None) -> zenoh.Config:
    """A zenoh.Config for one process of the graph; `hub=True` for the launcher.

    With `bus.secure` the process logs in as `user` (a node: its name) and the hub is a router that
    checks credentials: see rowpilot.credentials."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(bus.mode))
    if hub:
        listen, connect = [bus.hub], list(bus.connect)
    else:
        listen = list(bus.listen) if bus.mode == "peer" else []
        connect = [bus.hub, *bus.connect]
    conf.insert_json5("listen/endpoints", json.dumps(listen))
    conf.insert_json5("connect/endpoints", json.dumps(connect))
    # A node may start before the hub (or outlive a hub restart): keep retrying, never give up.
    conf.insert_json5("connect/timeout_ms", "-1" if not hub else "0")
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/retry", json.dumps({"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}))
    conf.insert_json5("listen/exit_on_failure", "true")
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bus.multicast_scouting))
    conf.insert_json5("scouting/gossip/enabled", "true")
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(bus.shared_memory))
    if bus.secure:
        for path, value in session_entries(bus, user, hub).items():
            conf.insert_json5(path, json.dumps(value))
    for path, value in bus.zenoh.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def open_session(bus: BusConfig, *, hub: bool = False, user: str | None = None) -> zenoh.Session:
    return zenoh.open(zenoh_config(bus, hub=hub, user=user))


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on `host` now, for a private hub (`tcp/127.0.0.1:<port>`): a deterministic
    replay's graph, a test's. Another process may take it before the hub binds it."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]
