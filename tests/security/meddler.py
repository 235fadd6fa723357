"""A node of the test graph that tries to steer although the graph does not let it.

It first asks the runtime to publish an output it did not declare (refused with a ConfigError and
counted as `refused_undeclared_output`), then goes around the runtime and puts garbage on
`steer/cmd` with its own Zenoh session (the hub's access control must drop it).
"""
from __future__ import annotations

from rowpilot.keys import full_key
from rowpilot.errors import ConfigError


def main(node) -> None:
    node.clock.sleep(1.0)
    try:
        node.publish("cmd", {"angle_rad": 0.5})
    except ConfigError as e:
        node.log.info("refused as expected: %s", e)
    key = full_key(node.namespace, "steer/cmd")
    for _ in node.every(0.5):
        node.session.put(key, b"meddler was here", encoding="application/json;SteerCmd")
        node.count("bypass_puts")
