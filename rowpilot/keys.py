"""Keys: where things live on the bus, relative to a graph's namespace (`rover/1` by default).

The keys every part of a graph shares are named here once; the data keys with their message types
(`camera/rgb`, `rows`, `state`, ...) are rowpilot.messages.KEY_TYPES. Pure strings: no Zenoh.
"""
from __future__ import annotations

CLOCK = "clock"  # the graph's time when it is driven (a simulator or a replay publishes it)
OPERATOR_CMD = "operator/cmd"  # stop / pause / resume from a person (rowpilot.operator)
OPERATOR_STATE = "operator/state"  # the launcher's latch, a queryable every node and operator may ask
LAUNCH_STATUS = "launch/status"  # the launcher's processes (LaunchStatus)


def full_key(namespace: str, key: str) -> str:
    """`camera/rgb` under `rover/1` -> `rover/1/camera/rgb`; a key starting with '/' is absolute."""
    if key.startswith("/"):
        return key.lstrip("/")
    return f"{namespace.strip('/')}/{key}" if namespace else key


def relative_key(namespace: str, key: str) -> str:
    """`rover/1/camera/rgb` under `rover/1` -> `camera/rgb`; a key outside the namespace as it is."""
    prefix = namespace.strip("/") + "/"
    return key[len(prefix):] if key.startswith(prefix) else key


def node_key(name: str, what: str) -> str:
    """A node's own keys: `node/<name>/health`, `.../log`, `.../ack` (name may be `*`)."""
    return f"node/{name}/{what}"
