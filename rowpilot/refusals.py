"""What a secure hub refused, counted from Zenoh's own log (the launcher's and the swarm router's).

The launcher reads Zenoh's log of its access-control decisions and handshakes (`RefusalCounter`)
and publishes the counts as the health of node `bus` (`node/bus/health`, counters
`refused_sessions`, `denied_put`, `denied_subscribe`, ...; `denied_operator` for puts on
`operator/cmd` by someone not an operator), which `rowpilot nodes` shows with the others.
"""
from __future__ import annotations

import collections
import os
import re
import threading

from rowpilot.keys import OPERATOR_CMD
from rowpilot.messages.common import Health

# Zenoh's log: what the launcher needs to see of it to count refusals (see RefusalCounter).
LOG_FILTER = ("warn,zenoh::net::routing::interceptor::access_control=trace,"
              "zenoh_transport::unicast::establishment=debug")

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_THREAD = re.compile(r"ThreadId\(\d+\)")
_DECISION = re.compile(r"Username\((?P<user>[^)]*)\).*? is unauthorized to (?P<what>Put|Delete|Declare Subscriber|"
                       r"Declare Liveliness Subscriber|Liveliness Token|Query|Liveliness Query) \(ingress\) on (?P<key>\S+)")
_ANON_DECISION = re.compile(r"is unauthorized to (?P<what>Put|Delete|Declare Subscriber) \(ingress\) on (?P<key>\S+)")
_HANDSHAKE = re.compile(r"UsrPwd extension - (?!From config)(?P<why>[^.]*)")
_COUNTER = {"Put": "denied_put", "Delete": "denied_put", "Declare Subscriber": "denied_subscribe",
            "Declare Liveliness Subscriber": "denied_subscribe", "Liveliness Token": "denied_token",
            "Query": "denied_query", "Liveliness Query": "denied_query"}


class RefusalCounter:
    """Counts what the hub refused, from the Zenoh log lines of this process.

    Zenoh (Rust) writes its log to file descriptor 1. `start()` puts a pipe there, reads it in a
    thread, counts refusals and passes every line that is not one of the access-control or handshake
    debug lines through to the original stdout. Lines that only list the permissions Zenoh caches
    for a new key (the nine after "caching permissions") are not decisions and are not counted.
    """

    def __init__(self):
        self.counts: collections.Counter = collections.Counter()
        self.last: str | None = None  # the latest refusal, in words
        self._lock = threading.Lock()
        self._skip: dict[str, int] = {}
        self._fd_out: int | None = None
        self._thread: threading.Thread | None = None

    def feed(self, line: str) -> bool:
        """Count one log line; True when it is a Zenoh debug line that should not be shown."""
        if "interceptor::access_control" in line and " is authorized to " in line:
            # the common case (every message through the hub logs one): no regex, just the block count
            i = line.find("ThreadId(")
            thread = line[i:line.find(")", i) + 1] if i >= 0 else ""
            if self._skip.get(thread, 0) > 0 and "Using cached result" not in line:
                self._skip[thread] -= 1
            return True
        clean = _ANSI.sub("", line)
        if "zenoh::net::routing::interceptor::access_control" in clean:
            m = _THREAD.search(clean)
            thread = m.group(0) if m else ""
            if "caching permissions" in clean:
                self._skip[thread] = 9
                return True
            if self._skip.get(thread, 0) > 0 and "Using cached result" not in clean:
                self._skip[thread] -= 1
                return True
            m = _DECISION.search(clean) or _ANON_DECISION.search(clean)
            if m:
                user = m.groupdict().get("user") or "?"
                with self._lock:
                    self.counts[_COUNTER.get(m.group("what"), "denied_other")] += 1
                    if m.group("key").endswith("/" + OPERATOR_CMD) and m.group("what") == "Put":
                        self.counts["denied_operator"] += 1  # someone not an operator tried to stop or resume
                    self.last = f"{user}: {m.group('what').lower()} {m.group('key')} denied"
            return " WARN" not in clean and "ERROR" not in clean
        if "routing::hat::broker::pubsub" in clean and "Unknown subscriber" in clean:
            # a client undeclaring a subscriber the access control refused (its refusal is counted):
            # an ERROR line per refused subscription at shutdown, which says nothing new
            return True
        if "zenoh_transport::unicast::establishment" in clean:
            m = _HANDSHAKE.search(clean)
            if m and "accept" in clean:
                with self._lock:
                    self.counts["refused_sessions"] += 1
                    self.last = f"session refused: {m.group('why').strip()}"
            return " WARN" not in clean and "ERROR" not in clean
        return False

    def snapshot(self) -> tuple[dict[str, int], str | None]:
        with self._lock:
            return dict(self.counts), self.last

    def start(self) -> None:
        """Route fd 1 through this counter and turn on Zenoh's log of decisions (once per process)."""
        import sys

        import zenoh

        sys.stdout.flush()
        self._fd_out = os.dup(1)
        r, w = os.pipe()
        os.dup2(w, 1)
        os.close(w)
        out = os.fdopen(self._fd_out, "wb", buffering=0)

        show_all = bool(os.environ.get("ROWPILOT_ZENOH_LOG"))  # debugging: show Zenoh's lines too

        def pump():
            with os.fdopen(r, "rb") as f:
                for raw in f:
                    try:
                        hide = self.feed(raw.decode(errors="replace"))
                    except Exception:  # noqa: BLE001 -- counting must never block the launcher's output
                        hide = False
                    if not hide or show_all:
                        try:
                            out.write(raw)
                        except OSError:
                            pass

        self._thread = threading.Thread(target=pump, name="zenoh-log", daemon=True)
        self._thread.start()
        zenoh.init_log_from_env_or(LOG_FILTER)


def refusal_health(counter: RefusalCounter, namespace: str, pid: int, stamp_ns: int, seq: int):
    """The hub's refusals as the Health of node `bus`."""
    counts, last = counter.snapshot()
    total = sum(counts.values())
    return Health(stamp_ns=stamp_ns, seq=seq, node="bus", state="running", pid=pid, rate_hz=0.0, received=0,
                  processed=0, dropped=total, errors=0, last_error=last,
                  counters={k: counts.get(k, 0) for k in ("refused_sessions", "denied_put", "denied_subscribe",
                                                          "denied_token", "denied_query", "denied_operator")})
