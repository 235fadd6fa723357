"""Zenoh publishers declared once per (key, encoding): what replay and the lockstep driver publish with."""
from __future__ import annotations

import zenoh


class Publishers:
    """A cache of reliable, blocking publishers (a replay waits for a slow subscriber, it drops nothing)."""

    def __init__(self, session: zenoh.Session):
        self.session = session
        self._pubs: dict[tuple[str, str], zenoh.Publisher] = {}

    def get(self, key: str, encoding: str) -> zenoh.Publisher:
        pub = self._pubs.get((key, encoding))
        if pub is None:
            pub = self.session.declare_publisher(key, encoding=zenoh.Encoding(encoding),
                                                 congestion_control=zenoh.CongestionControl.BLOCK)
            self._pubs[(key, encoding)] = pub
        return pub

    def close(self) -> None:
        for p in self._pubs.values():
            p.undeclare()
        self._pubs.clear()
